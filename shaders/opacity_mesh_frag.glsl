/* Opacity-map mesh pass: coverage 1 and the depth of the nearest occluder per texel (depth-tested),
 * filtered later with the hair layers (docs/shadows.md: mesh shadows). */
void main()
{
  o_mesh = vec4(1.0, v_depth, 0.0, 0.0);
}
