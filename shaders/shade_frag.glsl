/* Deferred shading pass: one closed-form evaluation per covered pixel; outputs R, TT, TRT
 * premultiplied by the strand coverage. */
HairParams hair_params(vec4 sigma_override)
{
  HairParams prm;
  prm.alpha = hair.alpha_sm.xyz;
  prm.s_M = hair.alpha_sm.w;
  prm.beta = hair.beta_eta.xyz;
  prm.eta = hair.beta_eta.w;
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
  if (!(t.w > 0.0)) {
    o_r = vec4(0.0);
    o_tt = vec4(0.0);
    o_trt = vec4(0.0);
    return;
  }
  vec3 u = normalize(t.xyz);
  vec3 n = texelFetch(gb_normal, p, 0).xyz;
  vec3 v = normalize(n - dot(n, u) * u);
  vec3 wo = texelFetch(gb_view, p, 0).xyz;
  HairParams prm = hair_params(texelFetch(gb_sigma, p, 0));
  vec3 r, tt, trt;
  shade(prm, u, v, wo, r, tt, trt);
  o_r = vec4(r * t.w, t.w);
  o_tt = vec4(tt * t.w, t.w);
  o_trt = vec4(trt * t.w, t.w);
}
