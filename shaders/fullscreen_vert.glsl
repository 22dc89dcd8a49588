/* One triangle covering the viewport. */
void main()
{
  gl_Position = vec4(a_corner, 0.0, 1.0);
}
