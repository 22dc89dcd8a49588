/* Closed-form single scattering of R, TT and TRT under SRBF lights (mirrors precompute/closed_form.py,
 * docs/algorithm.md §5).  Lobe index: 0 = R, 1 = TT, 2 = TRT. */

#define SQRT_2PI 2.50662827463100
#define LOG_B_MIN -9.21034037197618
#define WIDE_SRBF 0.5
#define RATIO_MAX 4.0
#define COS2_D_MIN 1.0e-12
#define KAPPA_AZ_MIN 1.0e-12
#define EXP_MAX 80.0
#define MAX_SEGMENTS 8
#define KAPPA_POINT 1.0e6

struct HairParams {
  vec3 alpha;   /* R, TT, TRT shifts */
  vec3 beta;    /* R, TT, TRT widths */
  vec3 sigma_a; /* per unit radius, RGB */
  float eta;
  float ecc;
  float k_G;
  float w_c;
  float d_eta_star;
  float dh_M;
  float s_M;
  float d_f;    /* dual scattering density factors (§7) */
  float d_b;
};

/* §1.1, §4.3: (theta, phi) of w in the frame (u, v, u x v); atan(0, 0) -> 0 as numpy's arctan2 */
vec2 hair_frame(vec3 w, vec3 u, vec3 v)
{
  float y = dot(w, cross(u, v));
  float x = dot(w, v);
  return vec2(safe_asin(clamp(dot(w, u), -1.0, 1.0)), atan(y, (x == 0.0 && y == 0.0) ? 1.0 : x));
}

/* §5.4 step 1: M_t times the SRBF's theta Gaussian -> (log b, mu3, lam3, wide) */
vec4 longitudinal_product(float alpha, float beta, float theta_o, float theta_j, float lam_j)
{
  float centre = 2.0 * alpha - theta_o;
  float var_m = 8.0 * beta * beta;
  float var_j = lam_j * lam_j;
  if (lam_j > WIDE_SRBF) {
    return vec4(0.0, centre, sqrt(var_m), 1.0);
  }
  float d = centre - theta_j;
  return vec4(-d * d / (var_m + var_j), (centre * var_j + var_m * theta_j) / (var_m + var_j),
              sqrt(var_m * var_j / (var_m + var_j)), 0.0);
}

/* §5.4 step 2: window [x_a, x_b] clipped to [-pi/2, pi/2] and the segment count n in {2, 4, 8}, at most cap */
vec3 quadrature_window(float mu3, float lam3, float cap)
{
  float lo = mu3 - 3.0 * lam3;
  float hi = mu3 + 3.0 * lam3;
  bool clipped = (lo < -HALF_PI) || (hi > HALF_PI);
  float n = min(((lam3 >= 0.3) || clipped) ? 8.0 : ((lam3 < 0.05) ? 2.0 : 4.0), cap);
  return vec3(max(lo, -HALF_PI), min(hi, HALF_PI), n);
}

/* §4.2: sharpness 2 / lam'^2 of the SRBF's azimuthal factor, no cosine clamp (uniform at the pole) */
float srbf_azimuthal_kappa(float lam_j, float cos_theta_i, float cos_theta_j)
{
  return max(2.0 * max(cos_theta_i, 0.0) * max(cos_theta_j, 0.0) / (lam_j * lam_j), KAPPA_AZ_MIN);
}

/* §2.1: cos^2 theta_i / cos^2 theta_d <= 4, its limit 4 at the double pole */
float cosine_ratio(float x, float theta_d)
{
  float cd2 = cos(theta_d) * cos(theta_d);
  return (cd2 < COS2_D_MIN) ? RATIO_MAX : min(cos(x) * cos(x) / cd2, RATIO_MAX);
}

/* §5.3: int a g^c(phi_i; phi_o - mu, kappa) g^c(phi_i; phi_j, kappa') dphi_i */
float circular_lobe_against_srbf(float a, float mu, float kappa, float phi_o, float phi_j, float kappa_p)
{
  vec2 prod = circ_product_factor(phi_o - mu - phi_j, kappa, kappa_p);
  return a * exp(prod.x) * circ_integral_kappa(prod.y);
}

/* §2.5: sigma' = sigma_a / cos(theta_t) */
vec3 absorption_exponent(vec3 sigma_a, float eta, float theta_d)
{
  float s = sin(theta_d) / eta;
  return sigma_a / max(sqrt(max(1.0 - s * s, 0.0)), COS_MIN);
}

/* §5.2: E_t / e^{-2 p sigma'} from the H series */
vec3 series_energy(vec3 H, float p, vec3 sigma_p, float eta_p)
{
  float e2 = eta_p * eta_p;
  return H.x + p * sigma_p / e2 * H.y + (p * p * sigma_p * sigma_p + 0.5 * p * sigma_p) / (2.0 * e2 * e2) * H.z;
}

/* §2.6: F0 = F(eta', eta'', 0) */
float fresnel_normal(float eta_p, float eta_pp)
{
  float a = (eta_p - 1.0) / (eta_p + 1.0);
  float b = (eta_pp - 1.0) / (eta_pp + 1.0);
  return 0.5 * (a * a + b * b);
}

/* §3.7 via the width table: (a_out, kappa) with a_out I(kappa) = E; kappa = 0 for rho >= 0.99 */
vec2 tabulated_width(float a, float E)
{
  float rho = clamp(E / (TWO_PI * a), 1.0e-6, 0.99);
  float kappa = (rho >= 0.99) ? 0.0 : width_table(rho) / (TWO_PI * rho * rho);
  return vec2(E / circ_integral_kappa(kappa), kappa);
}

/* §5.2 TT: one circular Gaussian at pi, analytic peak, energy-exact width: amplitude and sharpness per channel */
void tt_lobe(HairParams prm, float theta_d, out vec3 a, out vec3 kappa)
{
  vec2 b = bravais(prm.eta, theta_d);
  vec3 sigma_p = absorption_exponent(prm.sigma_a, prm.eta, theta_d);
  vec3 energy = max(series_energy(h_tt(prm.eta, abs(theta_d)), 1.0, sigma_p, b.x), vec3(0.0));
  float f0 = fresnel_normal(b.x, b.y);
  float peak = (1.0 - f0) * (1.0 - f0) / (4.0 * (1.0 - 1.0 / b.x));
  vec3 atten = exp(-2.0 * sigma_p);
  for (int c = 0; c < 3; c++) {
    vec2 lobe = tabulated_width(peak, energy[c]);
    a[c] = lobe.x * atten[c];
    kappa[c] = lobe.y;
  }
}

/* §5.2 TT window (docs/closed_form.md): the lobe times 1 - exp(kappa_w (cos phi - 1)), kappa_w = TT_WINDOW
 * eta'^2 / 2, is the lobe less a notch of sharpness |kappa_w - kappa| at 0 or pi; returns (energy-keeping
 * scale, ell, mu, kappa) of the notch */
vec4 tt_window(float eta_p, float kappa)
{
  float kappa_w = 0.5 * TT_WINDOW * eta_p * eta_p;
  float kappa_n = abs(kappa_w - kappa);
  float ell = kappa_n - kappa_w - kappa;
  float whole = circ_integral_kappa(kappa);
  float scale = whole / max(whole - exp(ell) * circ_integral_kappa(kappa_n), TT_KEPT_MIN * whole);
  return vec4(scale, ell, (kappa_w >= kappa) ? 0.0 : PI, kappa_n);
}

/* §5.3 TT: the windowed lobe at phi_o - pi against the SRBF, max(0, lobe - notch), energy kept */
vec3 tt_inner(HairParams prm, float theta_d, float phi_o, float phi_j, float kappa_p)
{
  vec3 a, kappa;
  tt_lobe(prm, theta_d, a, kappa);
  float eta_p = bravais(prm.eta, theta_d).x;
  vec3 out_v;
  for (int c = 0; c < 3; c++) {
    vec4 w = tt_window(eta_p, kappa[c]);
    float lobe = circular_lobe_against_srbf(a[c], PI, kappa[c], phi_o, phi_j, kappa_p);
    float notch = circular_lobe_against_srbf(a[c] * exp(w.y), w.z, w.w, phi_o, phi_j, kappa_p);
    out_v[c] = w.x * max(lobe - notch, 0.0);
  }
  return out_v;
}

/* §5.2 TRT: the six signed circular Gaussians of the notched lobe as four amplitudes (main, notch pair,
 * notch product, glint pair) with centres mu = (0, +-mu_n, mu_4, +-phi_c) and sharpnesses kappa */
void trt_lobes(HairParams prm, float theta_d, float eta_s, out vec3 a_m, out vec3 a_n, out vec3 a_4,
               out vec3 a_g, out vec4 mu, out vec4 kappa)
{
  float eta_p = bravais(eta_s, theta_d).x;
  vec3 sigma_p = absorption_exponent(prm.sigma_a, eta_s, theta_d);
  vec4 H = h_trt(eta_s, abs(theta_d));
  vec3 energy = exp(-4.0 * sigma_p) * series_energy(H.xyz, 2.0, sigma_p, eta_p);
  float kappa_m = 2.0 / (H.w * H.w);
  a_m = max(energy, vec3(0.0)) / circ_integral_kappa(kappa_m);
  vec4 cst = caustic(eta_p, prm.w_c, prm.dh_M, prm.d_eta_star);
  float phi_c = cst.y;
  float t = cst.w;
  float kappa_n = 1.0 / (prm.w_c * prm.w_c);
  vec3 one = circ_product(0.0, kappa_m, phi_c, kappa_n);
  float m = kappa_m + 2.0 * kappa_n * cos(phi_c);
  float kappa_4 = abs(m);
  a_n = -t * a_m * exp(one.x);
  a_4 = t * t * a_m * exp(kappa_4 - kappa_m - 2.0 * kappa_n);
  a_g = (t * prm.k_G * cst.z / (SQRT_2PI * prm.w_c)) * attenuation(2, cst.x, eta_s, theta_d, prm.sigma_a);
  mu = vec4(0.0, one.y, (m >= 0.0) ? 0.0 : PI, phi_c);
  kappa = vec4(kappa_m, one.z, kappa_4, kappa_n);
}

/* §5.3 TRT: max(0, sum_k a_k 2pi e^{l_k} I0e(kappa3_k)) over the six lobes */
vec3 trt_inner(HairParams prm, float theta_d, float phi_o, float phi_j, float kappa_p, float eta_s)
{
  vec3 a_m, a_n, a_4, a_g;
  vec4 mu, kappa;
  trt_lobes(prm, theta_d, eta_s, a_m, a_n, a_4, a_g, mu, kappa);
  float g1 = circular_lobe_against_srbf(1.0, mu.x, kappa.x, phi_o, phi_j, kappa_p);
  float g2 = circular_lobe_against_srbf(1.0, mu.y, kappa.y, phi_o, phi_j, kappa_p);
  float g3 = circular_lobe_against_srbf(1.0, -mu.y, kappa.y, phi_o, phi_j, kappa_p);
  float g4 = circular_lobe_against_srbf(1.0, mu.z, kappa.z, phi_o, phi_j, kappa_p);
  float g5 = circular_lobe_against_srbf(1.0, mu.w, kappa.w, phi_o, phi_j, kappa_p);
  float g6 = circular_lobe_against_srbf(1.0, -mu.w, kappa.w, phi_o, phi_j, kappa_p);
  return max(a_m * g1 + a_n * (g2 + g3) + a_4 * g4 + a_g * (g5 + g6), vec3(0.0));
}

/* §5.3 R: max(0, I(lam') sum_k r_k C^_k(lam', Delta)) */
vec3 r_inner(HairParams prm, float theta_d, float phi_o, float phi_j, float kappa_p)
{
  float lam_p = sqrt(2.0 / kappa_p);
  float delta = abs(wrap(phi_o - phi_j));
  vec4 r0, r1, c0, c1;
  r_k(prm.eta, abs(theta_d), r0, r1);
  c_hat(lam_p, delta, c0, c1);
  float s = dot(r0, c0) + dot(r1.xyz, c1.xyz);
  return vec3(max(circ_integral_kappa(kappa_p) * s, 0.0));
}

/* §5.4 step 1: factor making the quadrature integrate the exact g^c(theta_i; theta_j, lam_j) */
float srbf_theta_correction(float x, float theta_j, float lam_j, bool wide)
{
  float d = x - theta_j;
  float s = 2.0 * sin(0.5 * d);
  float circ = -s * s / (lam_j * lam_j);
  return exp(min(wide ? circ : circ + d * d / (lam_j * lam_j), EXP_MAX));
}

/* §5.3: the lobe's azimuthal factor N_t against the SRBF's circular Gaussian of sharpness kappa_p */
vec3 lobe_inner(int lobe, HairParams prm, float theta_d, float phi_o, float phi_j, float kappa_p, float eta_s)
{
  if (lobe == 0) {
    return r_inner(prm, theta_d, phi_o, phi_j, kappa_p);
  }
  if (lobe == 1) {
    return tt_inner(prm, theta_d, phi_o, phi_j, kappa_p);
  }
  return trt_inner(prm, theta_d, phi_o, phi_j, kappa_p, eta_s);
}

/* §5.4 step 3: f_t(x) = N_t(x) cos^2 x / cos^2 theta_d, times the SRBF theta correction */
vec3 lobe_integrand(int lobe, HairParams prm, float x, float theta_o, float theta_j, float phi_o,
                    float phi_j, float lam_j, float eta_s, bool wide)
{
  float theta_d = 0.5 * (theta_o - x);
  vec3 inner = lobe_inner(lobe, prm, theta_d, phi_o, phi_j, srbf_azimuthal_kappa(lam_j, cos(x), cos(theta_j)),
                          eta_s);
  return inner * cosine_ratio(x, theta_d) * srbf_theta_correction(x, theta_j, lam_j, wide);
}

/* §2.8: eta*(phi_h) at phi_h = (phi_j + phi_o) / 2; a variant without ECCENTRIC (bit 1024: no
 * elliptical strand in the frame) uses eta, which eta* equals for a = 1 */
float eccentric_eta(HairParams prm, float phi_o, float phi_j)
{
  return ((SHADE_FLAGS & FLAG_ECCENTRIC) != 0) ? eta_star(prm.eta, prm.ecc, 0.5 * (phi_j + phi_o)) : prm.eta;
}

/* §5.4 steps 2-5: S_{j,t} of one lobe under one unit-amplitude SRBF, at most SEGMENT_CAP segments (the
 * quality setting, a compile-time constant of the variant) */
vec3 shade_lobe_srbf(int lobe, HairParams prm, float theta_o, float phi_o, float theta_j, float phi_j,
                     float lam_j)
{
  float alpha = prm.alpha[lobe];
  float beta = prm.beta[lobe];
  vec4 lp = longitudinal_product(alpha, beta, theta_o, theta_j, lam_j);
  vec3 win = quadrature_window(lp.y, lp.z, float(SEGMENT_CAP));
  if (lp.x < LOG_B_MIN || !(win.y > win.x)) {
    return vec3(0.0);
  }
  float eta_s = eccentric_eta(prm, phi_o, phi_j);
  int n = int(win.z);
  int stride = MAX_SEGMENTS / n;
  bool wide = lp.w > 0.5;
  float x0 = win.x;
  vec3 f0 = lobe_integrand(lobe, prm, x0, theta_o, theta_j, phi_o, phi_j, lam_j, eta_s, wide);
  vec3 integral = vec3(0.0);
  for (int k = 1; k <= n; k++) {
    float x1 = win.x + (win.y - win.x) * (float(k * stride) / 8.0);
    vec3 f1 = lobe_integrand(lobe, prm, x1, theta_o, theta_j, phi_o, phi_j, lam_j, eta_s, wide);
    integral += linear_segment(x0, x1, f0, f1, lp.y, lp.z);
    x0 = x1;
    f0 = f1;
  }
  return prm.s_M * exp(lp.x) / (SQRT_2PI * beta) * max(integral, vec3(0.0));   /* f >= 0: no round-off sign */
}

/* §5.1 with G_j -> delta: S_t(w_j, w_o) cos theta_j = s_M M_t N_t cos theta_j / cos^2 theta_d of one
 * unit-power directional light, N_t the fitted lobes at a point (§5.3 against a circular Gaussian of
 * sharpness KAPPA_POINT, over its integral) */
vec3 shade_lobe_directional(int lobe, HairParams prm, float theta_o, float phi_o, float theta_j, float phi_j)
{
  float beta = prm.beta[lobe];
  float d = theta_j - (2.0 * prm.alpha[lobe] - theta_o);
  float m = prm.s_M * exp(-d * d / (8.0 * beta * beta)) / (SQRT_2PI * beta);
  float theta_d = 0.5 * (theta_o - theta_j);
  float eta_s = eccentric_eta(prm, phi_o, phi_j);
  vec3 inner = lobe_inner(lobe, prm, theta_d, phi_o, phi_j, KAPPA_POINT, eta_s) / circ_integral_kappa(KAPPA_POINT);
  float cd = max(cos(theta_d), COS_MIN);
  return m * max(cos(theta_j), 0.0) / (cd * cd) * inner;   /* float32 cos(pi/2) < 0 */
}
