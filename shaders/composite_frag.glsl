/* Viewport composite: the enabled outputs' premultiplied radiance (R, TT, TRT, MS times the gains
 * u_lobes) over the scene (ALPHA_PREMULT blend). */
void main()
{
  ivec2 p = ivec2(gl_FragCoord.xy);
  vec4 r = texelFetch(u_r, p, 0);
  vec4 tt = texelFetch(u_tt, p, 0);
  vec4 trt = texelFetch(u_trt, p, 0);
  vec4 ms = texelFetch(u_ms, p, 0);
  o_color = vec4(r.rgb * u_lobes.x + tt.rgb * u_lobes.y + trt.rgb * u_lobes.z + ms.rgb * u_lobes.w, r.a);
}
