/* Ribbon passes (G-buffer, coverage): camera-facing ribbons half a pixel wider than the strand on each
 * side, carrying the distance from the centre line and the radius in pixels (v_footprint) for the
 * coverage of the pixel's box (coverage_frag.glsl); the per-strand parameters pass through where the
 * vertices carry them (STRAND_PARAMETERS). */
void main()
{
  vec3 to_eye = (u_eye.w > 0.5) ? u_eye.xyz - a_pos : u_eye.xyz;
  vec3 side = cross(a_tan, to_eye);
  float len_side = length(side);
  side = (len_side > 1.0e-12) ? side / len_side : vec3(0.0);
  vec4 clip_centre = u_view_proj * vec4(a_pos, 1.0);
  float pixel = max(2.0 * u_pixel.x * abs(clip_centre.w), 1.0e-30);    /* one pixel, in world units */
  float half_width = a_radius + 0.5 * pixel;
  v_footprint = vec2(a_side * half_width, a_radius) / pixel;
  v_tan = a_tan;
  v_nrm = a_nrm;
  v_pos = a_pos;
#ifdef STRAND_PARAMETERS
  v_sigma = a_sigma;
  v_shift = a_shift;
  v_width = a_width;
  v_optics = a_optics;
  v_scatter = a_scatter;
#endif
  gl_Position = u_view_proj * vec4(a_pos + side * (a_side * half_width), 1.0);
}
