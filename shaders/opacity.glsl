/* Per-light deep opacity maps: tile layout, light-space coordinates, layer interpolation and the lookup
 * of (optical depth, hair count) at a point (mirrors precompute/opacity.py, docs/algorithm.md §6).  All maps
 * share one atlas; light j's square tile of shadow.grid.y texels sits at column j % grid.x, row j / grid.x. */

#define PIXEL_TAU_SMALL 1.0e-3
#define PIXEL_SHARE_MAX 0.999
#define PIXEL_NODE_LOW 0.2113249      /* (1 -+ 1 / sqrt 3) / 2 */
#define PIXEL_NODE_HIGH 0.7886751
#define MESH_STEP 4.0               /* width of the mesh shadow's depth step, in texels */
#define MESH_COVERAGE_MIN 1.0e-6

/* texel origin of light j's tile */
ivec2 tile_origin(int j)
{
  return ivec2(j % shadow.grid.x, j / shadow.grid.x) * shadow.grid.y;
}

/* (x, y) in [-1, 1] and depth z in [0, 2R] of p in light j's map */
vec3 light_space(int j, vec3 p)
{
  vec3 d = p - shadow.frame.xyz;
  float radius = shadow.frame.w;
  return vec3(dot(d, shadow.light_x[j].xyz) / radius, dot(d, shadow.light_y[j].xyz) / radius,
              radius - dot(d, shadow.light_z[j].xyz));
}

/* piecewise-linear cumulative value dz behind z0: 0 in front, c_k at D_k, c_4 beyond D_4 */
float layer_value(float dz, vec4 cumulative)
{
  vec4 d = shadow.ends;
  vec4 d_prev = vec4(0.0, d.xyz);
  vec4 c_prev = vec4(0.0, cumulative.xyz);
  vec4 t = clamp((vec4(dz) - d_prev) / (d - d_prev), 0.0, 1.0);
  return (dz <= 0.0) ? 0.0 : dot(cumulative - c_prev, t);
}

/* the meshes' visibility at depth z from the filtered mesh coverage c and coverage-weighted depth c z_m
 * around p: the covered fraction shadows where p lies behind the mean mesh depth, with a soft step
 * MESH_STEP texels wide (docs/shadows.md: mesh shadows) */
float mesh_visibility(vec2 coverage_depth, float z)
{
  float mean_depth = coverage_depth.y / max(coverage_depth.x, MESH_COVERAGE_MIN);
  float behind = clamp((z - mean_depth) / (MESH_STEP * shadow.params.y) + 0.5, 0.0, 1.0);
  return 1.0 - min(coverage_depth.x, 1.0) * behind;
}

/* (tau_j, n_j, mesh visibility) at p: bilinear over the four nearest texels of their layer values at p's
 * depth and of the mesh coverage and coverage-weighted depth */
vec3 opacity_lookup(int j, vec3 p)
{
  vec3 q = light_space(j, p);
  int size = shadow.grid.y;
  vec2 s = (q.xy * 0.5 + 0.5) * float(size) - 0.5;
  vec2 i0 = floor(s);
  vec2 f = s - i0;
  ivec2 origin = tile_origin(j);
  float z = q.z - shadow.params.x;
  vec2 acc = vec2(0.0);
  vec2 mesh = vec2(0.0);
  for (int k = 0; k < 4; k++) {
    ivec2 o = ivec2(k & 1, k >> 1);
    ivec2 texel = origin + clamp(ivec2(i0) + o, ivec2(0), ivec2(size - 1));
    float w = ((o.x == 1) ? f.x : 1.0 - f.x) * ((o.y == 1) ? f.y : 1.0 - f.y);
    float dz = z - texelFetch(om_depth, texel, 0).r;
    acc += w * vec2(layer_value(dz, texelFetch(om_tau, texel, 0)), layer_value(dz, texelFetch(om_count, texel, 0)));
    mesh += w * texelFetch(om_mesh, texel, 0).xy;
  }
  return vec3(acc, mesh_visibility(mesh, z));
}

/* the depths behind a pixel's nearest strand at which its visible strands lie, for the pixel's optical
 * depth tau spread behind it with the density exp(-s / mean) (mean: its tau-weighted mean depth behind
 * the nearest strand): the two Gauss-Legendre nodes q of the first hit's distribution, whose optical
 * depth in front is -ln(1 - q (1 - exp(-tau))) (docs/shadows.md) */
vec2 pixel_depths(float tau, float mean)
{
  vec2 q = vec2(PIXEL_NODE_LOW, PIXEL_NODE_HIGH);
  vec2 share = (tau < PIXEL_TAU_SMALL) ? q : -log(1.0 - q * (1.0 - exp(-tau))) / tau;
  return -mean * log(1.0 - min(share, vec2(PIXEL_SHARE_MAX)));
}

/* the view ray's transmittance behind a pixel's visible strand, averaged over which strand is visible:
 * with coverages a_i, sum_i a_i prod_(j != i) (1 - a_j) / (1 - prod_j (1 - a_j)), from the summed optical
 * depth tau and coverage odds sum_i a_i / (1 - a_i); 1 for a single strand, and where nothing is */
float pixel_behind_transmittance(float tau, float odds)
{
  float transmitted = exp(-tau);
  return (tau < PIXEL_TAU_SMALL) ? 1.0 : clamp(transmitted * odds / (1.0 - transmitted), 0.0, 1.0);
}

/* (V_j of the hair and meshes, n_j, V_j of the hair alone, V_j of the meshes) of light j averaged over the
 * pixel's visible strands: at p and the depths behind it along the unit view ray ``into`` */
vec4 pixel_visibility(int j, vec3 p, vec3 into, vec2 depths)
{
  vec4 acc = vec4(0.0);
  for (int k = 0; k < 2; k++) {
    vec3 l = opacity_lookup(j, p + into * depths[k]);
    float hair_v = exp(-l.x);
    acc += vec4(hair_v * l.z, l.y, hair_v, l.z);
  }
  return 0.5 * acc;
}
