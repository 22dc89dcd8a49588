/* Opacity-map pass 1: the depth z0 of the first strand per texel (depth-tested). */
void main()
{
  o_depth = v_depth;
}
