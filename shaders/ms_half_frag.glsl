/* Half-rate multiple scattering (docs/algorithm.md §7.6: the global and local terms vary slowly): one
 * evaluation per 2x2 block, at its first hair pixel; alpha 1 marks blocks that hold hair. */
void main()
{
  ivec2 block = 2 * ivec2(gl_FragCoord.xy);
  ivec2 p = block;
  bool found = false;
  for (int k = 3; k >= 0; k--) {        /* the first hair pixel in (0,0), (1,0), (0,1), (1,1) order */
    ivec2 q = block + ivec2(k & 1, k >> 1);
    if (texelFetch(gb_tangent, q, 0).w > 0.0) {
      p = q;
      found = true;
    }
  }
  vec3 u, v, wo, pos;
  HairParams prm;
  if (!found || !hair_pixel(p, u, v, wo, pos, prm)) {
    o_ms_half = vec4(0.0);
    return;
  }
  vec3 r, tt, trt, ms;
  shade(prm, u, v, wo, pos, visible_hair(p, pos), SHADE_FLAGS, r, tt, trt, ms);
  o_ms_half = vec4(ms, 1.0);
}
