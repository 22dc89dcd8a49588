/* Reading the G-buffer in the shading passes: a hair pixel's frame, view, position and parameters. */

/* the uniform parameters with the strand's overrides: absorption (rgb, weight), lobe modifiers (shift
 * scale, width scale, IOR or 0, eccentricity or 0) and scattering scales (glint, caustic width, d_f, d_b),
 * the scaled values clamped to the model's limits (precompute/params.py) */
HairParams hair_params(vec4 sigma_override, vec4 lobe, vec4 scatter)
{
  HairParams prm;
  prm.alpha = hair.alpha_sm.xyz * lobe.x;
  prm.s_M = hair.alpha_sm.w;
  prm.beta = hair.beta_eta.xyz * lobe.y;
  prm.eta = (lobe.z > 0.0) ? lobe.z : hair.beta_eta.w;
  prm.sigma_a = mix(hair.sigma_a.rgb, sigma_override.rgb, sigma_override.a);
  prm.ecc = (lobe.w > 0.0) ? clamp(lobe.w, 0.5, 1.0) : hair.ecc_kg_wc_de.x;
  prm.k_G = min(hair.ecc_kg_wc_de.y * scatter.x, 10.0);
  prm.w_c = clamp(hair.ecc_kg_wc_de.z * scatter.y, 1.0 * PI / 180.0, 45.0 * PI / 180.0);
  prm.d_eta_star = hair.ecc_kg_wc_de.w;
  prm.dh_M = hair.dhm_df_db.x;
  prm.d_f = min(hair.dhm_df_db.y * scatter.z, 1.0);
  prm.d_b = min(hair.dhm_df_db.z * scatter.w, 1.0);
  return prm;
}

/* the shading inputs of pixel p; false where no strand covers it */
bool hair_pixel(ivec2 p, out vec3 u, out vec3 v, out vec3 wo, out vec3 pos, out HairParams prm)
{
  vec4 t = texelFetch(gb_tangent, p, 0);
  u = normalize(t.xyz);
  vec4 n = texelFetch(gb_normal, p, 0);
  v = normalize(n.xyz - dot(n.xyz, u) * u);
  vec4 view = texelFetch(gb_view, p, 0);
  wo = view.xyz;
  vec4 position = texelFetch(gb_position, p, 0);
  pos = position.xyz;
  prm = hair_params(texelFetch(gb_sigma, p, 0), texelFetch(gb_lobe, p, 0),
                    vec4(n.w, view.w, position.w, t.w - 1.0));
  return t.w > 0.0;
}
