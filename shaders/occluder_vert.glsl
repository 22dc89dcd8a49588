/* Occluder meshes (the head): depth plus a mesh mark, drawn before the hair. */
void main()
{
  gl_Position = u_view_proj * vec4(a_pos, 1.0);
}
