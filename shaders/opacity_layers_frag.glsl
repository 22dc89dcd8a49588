/* Opacity-map pass 2 (additive): every fragment adds its optical depth -ln(1 - alpha_s) and its coverage
 * alpha_s (the expected number of strands a ray meets) to each layer end D_k it lies in front of; the
 * last layer takes everything, so the four channels are the cumulative values c_1..c_4.  A fragment
 * behind the nearest mesh of its texel is in the mesh's shadow: it would shadow only what the mesh
 * already hides, and blurred into the penumbra it would count twice what the mesh blocks
 * (docs/shadows.md), so it is left out. */
void main()
{
  ivec2 texel = ivec2(gl_FragCoord.xy);
  vec2 mesh = texelFetch(om_mesh, texel, 0).xy;
  if (mesh.x > 0.5 && v_depth > mesh.y) {
    discard;
  }
  float dz = v_depth - texelFetch(om_depth, texel, 0).r;
  vec4 mask = vec4(lessThan(vec4(dz), shadow.ends));
  mask.w = 1.0;
  float alpha_s = min(v_coverage, 0.9999);
  o_tau = -log(1.0 - alpha_s) * mask;
  o_count = alpha_s * mask;
}
