/* Coverage pass: optical depth -ln(1 - coverage) of every strand in front of the occluders, summed
 * with additive blending; the shading pass turns it into alpha = 1 - exp(-sum).  z sums the optical
 * depth times the strand's view depth (z / x: the pixel's mean hair depth) and w the coverage odds
 * a / (1 - a), from which the transmittance behind the visible strands follows (docs/shadows.md: the
 * visible strands of a pixel).  A batch of every k-th strand (thin far hair) counts each k times
 * (u_pixel.y = k). */
void main()
{
  float alpha_s = min(v_coverage, 0.9999);
  float tau = -log(1.0 - alpha_s) * u_pixel.y;
  o_tau = vec4(tau, 0.0, tau * view_depth(v_pos), alpha_s / (1.0 - alpha_s) * u_pixel.y);
}
