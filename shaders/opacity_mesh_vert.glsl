/* Opacity-map mesh pass: occluder triangles orthographic into light u_light's tile; depth from the
 * light-side plane, clamped to the map's near plane so that a mesh nearer the light than the groom's
 * bounding sphere still shadows it. */
void main()
{
  float radius = shadow.frame.w;
  vec3 d = a_pos - shadow.frame.xyz;
  v_depth = max(radius - dot(d, shadow.light_z[u_light].xyz), 0.0);
  gl_Position = vec4(dot(d, shadow.light_x[u_light].xyz) / radius, dot(d, shadow.light_y[u_light].xyz) / radius,
                     v_depth / radius - 1.0, 1.0);
}
