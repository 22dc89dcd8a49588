/* Deferred shading pass: one closed-form evaluation per hair pixel (the nearest strand); outputs R, TT,
 * TRT premultiplied by 1 - exp(-tau), tau the summed optical depth of all strands there. */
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
  return prm;
}

void main()
{
  ivec2 p = ivec2(gl_FragCoord.xy);
  vec4 t = texelFetch(gb_tangent, p, 0);
  vec4 cover = texelFetch(gb_coverage, p, 0);   /* x: summed optical depth, y: 1 behind an occluder */
  if (!(t.w > 0.0)) {
    vec4 background = vec4(0.0, 0.0, 0.0, cover.y);  /* occluders hold out */
    o_r = background;
    o_tt = background;
    o_trt = background;
    return;
  }
  vec3 u = normalize(t.xyz);
  vec3 n = texelFetch(gb_normal, p, 0).xyz;
  vec3 v = normalize(n - dot(n, u) * u);
  vec3 wo = texelFetch(gb_view, p, 0).xyz;
  HairParams prm = hair_params(texelFetch(gb_sigma, p, 0), texelFetch(gb_lobe, p, 0));
  vec3 r, tt, trt;
  shade(prm, u, v, wo, r, tt, trt);
  float hair_alpha = 1.0 - exp(-cover.x);
  float alpha = 1.0 - exp(-cover.x) * (1.0 - cover.y);     /* hair over a black holdout */
  o_r = vec4(r * hair_alpha, alpha);
  o_tt = vec4(tt * hair_alpha, alpha);
  o_trt = vec4(trt * hair_alpha, alpha);
}
