/* G-buffer pass: tangent, major axis, direction to the viewer, per-strand absorption and lobe modifiers,
 * world position (for the opacity-map lookups); the scattering scales ride in the w channels: glint on
 * the axis, caustic width on the view, d_f on the position, 1 + d_b on the tangent (> 0 marks hair). */
void main()
{
  vec3 wo = (u_eye.w > 0.5) ? u_eye.xyz - v_pos : u_eye.xyz;
  o_tangent = vec4(normalize(v_tan), 1.0 + v_scatter.w);
  o_normal = vec4(v_nrm, v_scatter.x);
  o_view = vec4(normalize(wo), v_scatter.y);
  o_sigma = v_sigma;
  o_lobe = v_lobe;
  o_position = vec4(v_pos, v_scatter.z);
}
