/* G-buffer pass: tangent, major axis, per-lobe shift and width scales, absorption override and IOR,
 * world position (for the view and the opacity-map lookups); the scattering scales ride in the w
 * channels: 1 + d_b on the tangent (> 0 marks hair), glint on the axis, caustic width on the shifts,
 * eccentricity on the widths, d_f on the position (the layout: GBUFFER in addon/renderer.py). */
void main()
{
  o_tangent = vec4(normalize(v_tan), 1.0 + v_scatter.w);
  o_normal = vec4(v_nrm, v_scatter.x);
  o_shift = vec4(v_shift, v_scatter.y);
  o_sigma = vec4((v_sigma.a > 0.5) ? v_sigma.rgb : vec3(-1.0), v_optics.x);
  o_width = vec4(v_width, v_optics.y);
  o_position = vec4(v_pos, v_scatter.z);
}
