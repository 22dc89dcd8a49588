/* Coverage pass: optical depth -ln(1 - coverage) of every strand in front of the occluders, summed
 * with additive blending; the shading pass turns it into alpha = 1 - exp(-sum).  A batch of every k-th
 * strand (thin far hair) counts each k times (u_pixel.y = k). */
void main()
{
  o_tau = vec4(-log(1.0 - min(v_coverage, 0.9999)) * u_pixel.y, 0.0, 0.0, 1.0);
}
