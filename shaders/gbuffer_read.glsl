/* Reading the G-buffer in the shading passes: a hair pixel's frame, view, position and parameters. */

/* the longitudinal limits of params.py: shifts to +-30, 30, 45 deg, widths to 0.1-60 deg */
#define ALPHA_LIMIT vec3(30.0 * PI / 180.0, 30.0 * PI / 180.0, 45.0 * PI / 180.0)
#define BETA_MIN (0.1 * PI / 180.0)
#define BETA_MAX (60.0 * PI / 180.0)
#define OCCLUDED_STEP_DIVISOR 64      /* behind_transmittance_around's tap spacing: the image height / this */

/* the uniform parameters with the strand's overrides: per-lobe shift and width scales (w: caustic width
 * scale, eccentricity or 0), absorption (rgb, < 0: none; w: IOR or 0) and the glint, d_f and d_b scales,
 * the results clamped to the model's limits (precompute/params.py) */
HairParams hair_params(vec4 shift, vec4 width, vec4 sigma_ior, vec3 glint_df_db)
{
  HairParams prm;
  prm.alpha = clamp(hair.alpha_sm.xyz * shift.xyz, -ALPHA_LIMIT, ALPHA_LIMIT);
  prm.s_M = hair.alpha_sm.w;
  prm.beta = clamp(hair.beta_eta.xyz * width.xyz, vec3(BETA_MIN), vec3(BETA_MAX));
  prm.eta = (sigma_ior.w > 0.0) ? sigma_ior.w : hair.beta_eta.w;
  prm.sigma_a = (sigma_ior.r >= 0.0) ? sigma_ior.rgb : hair.sigma_a.rgb;
  prm.ecc = (width.w > 0.0) ? clamp(width.w, 0.5, 1.0) : hair.ecc_kg_wc_de.x;
  prm.k_G = min(hair.ecc_kg_wc_de.y * glint_df_db.x, 10.0);
  prm.w_c = clamp(hair.ecc_kg_wc_de.z * shift.w, 1.0 * PI / 180.0, 45.0 * PI / 180.0);
  prm.d_eta_star = hair.ecc_kg_wc_de.w;
  prm.dh_M = hair.dhm_df_db.x;
  prm.d_f = min(hair.dhm_df_db.y * glint_df_db.y, 1.0);
  prm.d_b = min(hair.dhm_df_db.z * glint_df_db.z, 1.0);
  return prm;
}

/* the shading inputs of pixel p; false where no strand covers it.  The view comes from the position and
 * u_eye (camera position, 1; or the direction towards an orthographic camera, 0) as in the G-buffer pass */
bool hair_pixel(ivec2 p, out vec3 u, out vec3 v, out vec3 wo, out vec3 pos, out HairParams prm)
{
  vec4 t = texelFetch(gb_tangent, p, 0);
  u = normalize(t.xyz);
  vec4 n = texelFetch(gb_normal, p, 0);
  v = normalize(n.xyz - dot(n.xyz, u) * u);
  vec4 position = texelFetch(gb_position, p, 0);
  pos = position.xyz;
  wo = normalize((u_eye.w > 0.5) ? u_eye.xyz - pos : u_eye.xyz);
  prm = hair_params(texelFetch(gb_shift, p, 0), texelFetch(gb_width, p, 0), texelFetch(gb_sigma, p, 0),
                    vec3(n.w, position.w, t.w - 1.0));
  return t.w > 0.0;
}

/* the view ray's transmittance behind the visible strands around pixel p: the mean over the hair and mesh
 * pixels among 5 x 5 taps about 1/16 of the image height across of each one's transmittance behind its
 * strands (pixel_behind_transmittance of opacity.glsl; 0 where the occluder pass marked a mesh), as TT's
 * spread of directions meets the hair and the meshes behind, soft at the meshes' silhouettes
 * (docs/shadows.md) */
float behind_transmittance_around(ivec2 p)
{
  ivec2 size = textureSize(gb_coverage, 0);
  int step = max(1, size.y / OCCLUDED_STEP_DIVISOR);
  vec2 sum = vec2(0.0);
  for (int k = 0; k < 25; k++) {
    vec4 cover = texelFetch(gb_coverage, clamp(p + (ivec2(k % 5, k / 5) - 2) * step, ivec2(0), size - 1), 0);
    float counts = (cover.x >= PIXEL_TAU_SMALL || cover.y > 0.5) ? 1.0 : 0.0;
    sum += counts * vec2(pixel_behind_transmittance(cover.x, cover.w) * (1.0 - cover.y), 1.0);
  }
  return sum.x / max(sum.y, 1.0);
}

/* pixel p's visible hair (opacity.glsl): xy the depths behind its nearest strand (at pos) where its
 * visible strands lie, from the coverage pass's optical depth x and depth moment z; w the view ray's
 * transmittance behind them (behind_transmittance_around) */
vec4 visible_hair(ivec2 p, vec3 pos)
{
  vec4 cover = texelFetch(gb_coverage, p, 0);
  float mean_behind = max(cover.z / max(cover.x, 1.0e-30) - view_depth(pos), 0.0);
  return vec4(pixel_depths(cover.x, mean_behind), 0.0, behind_transmittance_around(p));
}
