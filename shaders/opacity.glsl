/* Per-light deep opacity maps: tile layout, light-space coordinates, layer interpolation and the lookup
 * of (optical depth, hair count) at a point (mirrors precompute/opacity.py, ALGORITHM.md §6).  All maps
 * share one atlas; light j's square tile of shadow.grid.y texels sits at column j % grid.x, row j / grid.x. */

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

/* (tau_j, n_j) at p: bilinear over the four nearest texels of their layer values at p's depth */
vec2 opacity_lookup(int j, vec3 p)
{
  vec3 q = light_space(j, p);
  int size = shadow.grid.y;
  vec2 s = (q.xy * 0.5 + 0.5) * float(size) - 0.5;
  vec2 i0 = floor(s);
  vec2 f = s - i0;
  ivec2 origin = tile_origin(j);
  float z = q.z - shadow.params.x;
  vec2 acc = vec2(0.0);
  for (int k = 0; k < 4; k++) {
    ivec2 o = ivec2(k & 1, k >> 1);
    ivec2 texel = origin + clamp(ivec2(i0) + o, ivec2(0), ivec2(size - 1));
    float w = ((o.x == 1) ? f.x : 1.0 - f.x) * ((o.y == 1) ? f.y : 1.0 - f.y);
    float dz = z - texelFetch(om_depth, texel, 0).r;
    acc += w * vec2(layer_value(dz, texelFetch(om_tau, texel, 0)), layer_value(dz, texelFetch(om_count, texel, 0)));
  }
  return acc;
}
