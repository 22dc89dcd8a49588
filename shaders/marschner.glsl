/* Marschner model pieces the closed form evaluates analytically (mirrors precompute/marschner.py, docs/algorithm.md §2). */

#define COS_MIN 1.0e-3

/* §2.3: Bravais indices (eta', eta''), cos(theta_d) clamped >= 1e-3 */
vec2 bravais(float eta, float theta_d)
{
  float s = sin(theta_d);
  float eta_p = sqrt(max(eta * eta - s * s, 0.0)) / max(cos(theta_d), COS_MIN);
  return vec2(eta_p, eta * eta / eta_p);
}

/* §2.4: ((a - q)/(a + q))^2, 1 under total internal reflection */
float polarised(float a, float q, bool tir)
{
  float r = (a - q) / max(a + q, 1.0e-30);
  return tir ? 1.0 : r * r;
}

/* §2.4: exact unpolarised Fresnel F(n_s, n_p, gamma) */
float fresnel(float n_s, float n_p, float gamma)
{
  float s = sin(gamma);
  float s2 = s * s;
  float c = clamp(cos(gamma), 0.0, 1.0);
  float ns2 = n_s * n_s;
  float np2 = n_p * n_p;
  float r_s = polarised(c, sqrt(max(ns2 - s2, 0.0)), s2 >= ns2);
  float r_p = polarised(np2 * c, sqrt(max(np2 - s2, 0.0)), s2 >= np2);
  return 0.5 * (r_s + r_p);
}

/* §2.8: eccentric effective index eta*(phi_h) = eta + exact offsets, kept >= 1.01 */
float eta_star(float eta, float a, float phi_h)
{
  float d1 = 2.0 * (eta - 1.0) * (a * a - 1.0);
  float d2 = 2.0 * (eta - 1.0) * (1.0 / (a * a) - 1.0);
  return max(eta + 0.5 * ((d1 + d2) + cos(2.0 * phi_h) * (d1 - d2)), 1.01);   /* eta*_1 < 1 for a = 0.5, eta > 5/3 */
}

/* §2.7: TRT caustic (h_c, phi_c, dh, t) for the Bravais index eta' */
vec4 caustic(float eta_p, float w_c, float dh_M, float d_eta_star)
{
  float h_c = sqrt(clamp((4.0 - eta_p * eta_p) / 3.0, 0.0, 1.0));
  float phi_c = 4.0 * safe_asin(h_c / eta_p) - 2.0 * safe_asin(h_c);
  float d2phi = 4.0 * h_c * pow(max(eta_p * eta_p - h_c * h_c, 1.0e-30), -1.5) -
                2.0 * h_c * pow(max(1.0 - h_c * h_c, 1.0e-30), -1.5);
  float dh = min(dh_M, 2.0 * sqrt(2.0 * w_c / max(abs(d2phi), 1.0e-6)));
  float t = 1.0 - smoothstep(2.0, 2.0 + d_eta_star, eta_p);
  return vec4(h_c, phi_c, dh, t);
}

/* §2.5: A_p(h) = F_ext (p = 0) or (1 - F_ext)^2 F_int^(p-1) T^p, chord absorption, per channel */
vec3 attenuation(int p, float h, float eta, float theta_d, vec3 sigma_a)
{
  h = clamp(h, -1.0, 1.0);
  vec2 b = bravais(eta, theta_d);
  float gamma_t = safe_asin(clamp(h / b.x, -1.0, 1.0));
  float f_ext = fresnel(b.x, b.y, safe_asin(h));
  float fresnel_part = (p == 0) ? f_ext : (1.0 - f_ext) * (1.0 - f_ext);
  for (int k = 1; k < p; k++) {
    fresnel_part *= fresnel(1.0 / b.x, 1.0 / b.y, gamma_t);
  }
  float st = sin(theta_d) / eta;
  float cos_t = max(sqrt(max(1.0 - st * st, 0.0)), COS_MIN);
  float cos_gt = sqrt(max(1.0 - (h / b.x) * (h / b.x), 0.0));
  return fresnel_part * exp(-sigma_a * (2.0 * float(p) * cos_gt / cos_t));
}
