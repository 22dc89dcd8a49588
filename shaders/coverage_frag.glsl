/* Coverage pass: optical depth -ln(1 - coverage) of every strand in front of the occluders, summed
 * with additive blending; the shading pass turns it into alpha = 1 - exp(-sum).  z sums the optical
 * depth times the strand's view depth (z / x: the pixel's mean hair depth) and w the coverage odds
 * a / (1 - a), from which the transmittance behind the visible strands follows (docs/shadows.md: the
 * visible strands of a pixel).  A batch of every k-th strand (thin far hair) counts each k times
 * (u_pixel.y = k). */
/* the share of the pixel's box a strand covers, across it: the overlap of [-1/2, 1/2] with the strand's
 * band [d - r, d + r] (d its centre line's distance from the pixel centre, r its radius, in pixels), so
 * edges are antialiased and a thin strand covers 2 r per pixel of length (docs/shadows.md) */
float strand_coverage(vec2 footprint)
{
  float d = footprint.x;
  float r = footprint.y;
  return clamp(d + r, -0.5, 0.5) - clamp(d - r, -0.5, 0.5);
}

void main()
{
  float alpha_s = min(strand_coverage(v_footprint), 0.9999);
  float tau = -log(1.0 - alpha_s) * u_pixel.y;
  o_tau = vec4(tau, 0.0, tau * view_depth(v_pos), alpha_s / (1.0 - alpha_s) * u_pixel.y);
}
