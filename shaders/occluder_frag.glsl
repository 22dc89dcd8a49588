/* Occluder: marks the pixel as held out (coverage target g = 1) and writes depth. */
void main()
{
  o_tau = vec4(0.0, 1.0, 0.0, 0.0);
}
