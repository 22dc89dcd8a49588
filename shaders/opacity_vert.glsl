/* Opacity-map passes: the strand ribbons facing light u_light, orthographic into its tile; depth z of
 * the strand's centre from the light-side plane and the coverage of one strand in a texel. */
void main()
{
  vec3 xi = shadow.light_z[u_light].xyz;
  vec3 side = cross(a_tan, xi);
  float len_side = length(side);
  side = (len_side > 1.0e-12) ? side / len_side : vec3(0.0);
  float radius = shadow.frame.w;
  float half_width = max(a_radius, 0.5 * shadow.params.y);
  v_coverage = a_radius / max(half_width, 1.0e-30);
  v_depth = radius - dot(a_pos - shadow.frame.xyz, xi);
  vec3 d = a_pos + side * (a_side * half_width) - shadow.frame.xyz;
  gl_Position = vec4(dot(d, shadow.light_x[u_light].xyz) / radius, dot(d, shadow.light_y[u_light].xyz) / radius,
                     v_depth / radius - 1.0, 1.0);
}
