/* G-buffer pass: tangent (w = 1 marks hair), major axis, direction to the viewer, per-strand absorption
 * and lobe modifiers, world position (for the opacity-map lookups). */
void main()
{
  vec3 wo = (u_eye.w > 0.5) ? u_eye.xyz - v_pos : u_eye.xyz;
  o_tangent = vec4(normalize(v_tan), 1.0);
  o_normal = vec4(v_nrm, 1.0);
  o_view = vec4(normalize(wo), 1.0);
  o_sigma = v_sigma;
  o_lobe = v_lobe;
  o_position = vec4(v_pos, 1.0);
}
