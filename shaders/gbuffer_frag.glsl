/* G-buffer pass: tangent, major axis, per-lobe shift and width scales, absorption override and IOR,
 * world position (for the view and the opacity-map lookups); the scattering scales ride in the w
 * channels: 1 + d_b on the tangent (> 0 marks hair), glint on the axis, caustic width on the shifts,
 * eccentricity on the widths, d_f on the position (the layout: GBUFFER in addon/render/gbuffer.py).  A groom
 * without per-strand parameters writes the values that change nothing (addon/extract.py). */
void main()
{
#ifdef STRAND_PARAMETERS
  vec4 sigma = v_sigma;
  vec3 shift = v_shift;
  vec3 width = v_width;
  vec2 optics = v_optics;
  vec4 scatter = v_scatter;
#else
  vec4 sigma = vec4(0.0);
  vec3 shift = vec3(1.0);
  vec3 width = vec3(1.0);
  vec2 optics = vec2(0.0);
  vec4 scatter = vec4(1.0);
#endif
  o_tangent = vec4(normalize(v_tan), 1.0 + scatter.w);
  o_normal = vec4(v_nrm, scatter.x);
  o_shift = vec4(shift, scatter.y);
  o_sigma = vec4((sigma.a > 0.5) ? sigma.rgb : vec3(-1.0), optics.x);
  o_width = vec4(width, optics.y);
  o_position = vec4(v_pos, scatter.z);
}
