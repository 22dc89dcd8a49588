/* Opacity-map pass 2 (additive): every fragment adds its optical depth -ln(1 - alpha_s) and its coverage
 * alpha_s (the expected number of strands a ray meets) to each layer end D_k it lies in front of; the
 * last layer takes everything, so the four channels are the cumulative values c_1..c_4. */
void main()
{
  float dz = v_depth - texelFetch(om_depth, ivec2(gl_FragCoord.xy), 0).r;
  vec4 mask = vec4(lessThan(vec4(dz), shadow.ends));
  mask.w = 1.0;
  float alpha_s = min(v_coverage, 0.9999);
  o_tau = -log(1.0 - alpha_s) * mask;
  o_count = alpha_s * mask;
}
