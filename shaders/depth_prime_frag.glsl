/* Starts the hair depth buffer from the viewport's scene depth, so scene geometry hides the hair. */
void main()
{
  gl_FragDepth = texelFetch(u_scene_depth, ivec2(gl_FragCoord.xy), 0).r;
  o_tau = vec4(0.0);
}
