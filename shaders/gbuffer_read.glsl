/* Reading the G-buffer in the shading passes: a hair pixel's frame, view, position and parameters. */

/* the uniform parameters with the strand's overrides: absorption (rgb, weight) and lobe modifiers
 * (shift scale, width scale, IOR or 0) */
HairParams hair_params(vec4 sigma_override, vec4 lobe)
{
  HairParams prm;
  prm.alpha = hair.alpha_sm.xyz * lobe.x;
  prm.s_M = hair.alpha_sm.w;
  prm.beta = hair.beta_eta.xyz * lobe.y;
  prm.eta = (lobe.z > 0.0) ? lobe.z : hair.beta_eta.w;
  prm.sigma_a = mix(hair.sigma_a.rgb, sigma_override.rgb, sigma_override.a);
  prm.ecc = hair.ecc_kg_wc_de.x;
  prm.k_G = hair.ecc_kg_wc_de.y;
  prm.w_c = hair.ecc_kg_wc_de.z;
  prm.d_eta_star = hair.ecc_kg_wc_de.w;
  prm.dh_M = hair.dhm_df_db.x;
  prm.d_f = hair.dhm_df_db.y;
  prm.d_b = hair.dhm_df_db.z;
  return prm;
}

/* the shading inputs of pixel p; false where no strand covers it */
bool hair_pixel(ivec2 p, out vec3 u, out vec3 v, out vec3 wo, out vec3 pos, out HairParams prm)
{
  vec4 t = texelFetch(gb_tangent, p, 0);
  u = normalize(t.xyz);
  vec3 n = texelFetch(gb_normal, p, 0).xyz;
  v = normalize(n - dot(n, u) * u);
  wo = texelFetch(gb_view, p, 0).xyz;
  pos = texelFetch(gb_position, p, 0).xyz;
  prm = hair_params(texelFetch(gb_sigma, p, 0), texelFetch(gb_lobe, p, 0));
  return t.w > 0.0;
}
