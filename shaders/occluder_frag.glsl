/* Occluder: marks the pixel as a mesh's (coverage target g = 1: TT's transmittance behind the hair,
 * gbuffer_read.glsl) and writes depth; the frame holds it out (alpha 0, shade_frag.glsl). */
void main()
{
  o_tau = vec4(0.0, 1.0, 0.0, 0.0);
}
