/* Opacity-map pass 3: separable Gaussian blur of a tile, per layer end its own std. dev. u_sigma (texels,
 * r(D_k) = D_k tan(lam / sqrt 2) of docs/shadows.md), clamped to the tile; u_step is the tap spacing.
 * The mesh coverage and depth take their own, u_mesh_sigma.x. */
void main()
{
  ivec2 p = ivec2(gl_FragCoord.xy) - ivec2(u_dst.xy);
  int size = int(u_dst.z);
  ivec2 dir = ivec2(u_dir.xy);
  int taps = int(u_dir.z);
  float step_px = u_dir.w;
  vec4 inv = 1.0 / (2.0 * max(u_sigma * u_sigma, vec4(1.0e-6)));
  float inv_mesh = 1.0 / (2.0 * max(u_mesh_sigma.x * u_mesh_sigma.x, 1.0e-6));
  vec4 sum_tau = vec4(0.0);
  vec4 sum_count = vec4(0.0);
  vec4 sum_mesh = vec4(0.0);
  vec4 sum_w = vec4(0.0);
  float sum_w_mesh = 0.0;
  for (int t = -taps; t <= taps; t++) {
    float x = float(t) * step_px;
    vec4 w = exp(-x * x * inv);
    ivec2 q = clamp(p + dir * int(x), ivec2(0), ivec2(size - 1)) + ivec2(u_src.xy);
    sum_tau += w * texelFetch(u_tau, q, 0);
    sum_count += w * texelFetch(u_count, q, 0);
    float w_mesh = exp(-x * x * inv_mesh);
    sum_mesh += w_mesh * texelFetch(u_mesh, q, 0);
    sum_w_mesh += w_mesh;
    sum_w += w;
  }
  o_tau = sum_tau / sum_w;
  o_count = sum_count / sum_w;
  o_mesh = sum_mesh / sum_w_mesh;
}
