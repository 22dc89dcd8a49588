/* Multiple scattering under SRBF lights: dual scattering, global + local (mirrors
 * precompute/dual_scattering.py, docs/algorithm.md §7).  Lobe index: 0 = R, 1 = TT, 2 = TRT, 3 = backscatter. */

#define P_F_0 vec4(4.934802, 2.283185, 1.467401, 1.077679)
#define P_F_1 vec3(0.850551, 0.702143, 0.597681)
#define P_B_0 vec4(4.934802, 4.0, 3.467401, 3.111111)
#define P_B_1 vec3(2.850551, 2.648889, 2.486570)
#define ENERGY_MAX 0.99
#define WEIGHT_MIN 1.0e-6
#define A_F_MIN 1.0e-8
#define LOG_T_MIN -80.0
#define N_SMALL 1.0e-3
#define KAPPA_MIN 1.0e-30
#define V_SKIP 1.0e-3
#define SHARED_WINDOW 4.0
#define WEIGHT_REL 1.0e-3
#define MS_SKIP 1.0e-3
#define TT_AZIMUTH_WIDTH 0.4     /* TT's azimuthal width about phi = pi (radians) */
#define TT_COS2_MIN 1.0e-4
#define V_FLOOR 1.0e-30

struct DualAverages {
  vec3 a_f;
  vec3 a_b;
  vec3 beta_f2;
  vec3 A_b;
  vec3 Delta_b;
  vec3 sigma_b;
};

/* lam = sqrt(2 / kappa) of a circular lobe; kappa = 0 (uniform) -> an infinite width */
float lobe_width(float kappa)
{
  return sqrt(2.0 / max(kappa, KAPPA_MIN));
}

/* §7.1: forward and backward parts of one circular lobe (a, mu, kappa) */
void add_circular_attenuation(vec3 a, float mu, float kappa, inout vec3 a_f, inout vec3 a_b)
{
  vec3 energy = a * circ_integral_kappa(kappa);
  float forward = phi_f(abs(wrap(mu)), lobe_width(kappa));
  a_f += energy * forward;
  a_b += energy * (1.0 - forward);
}

/* §7.1: forward and backward attenuations (a_f,t, a_b,t) at theta_d = theta */
void lobe_attenuations(int lobe, HairParams prm, float theta, out vec3 a_f, out vec3 a_b)
{
  a_f = vec3(0.0);
  a_b = vec3(0.0);
  if (lobe == 0) {
    vec4 r0, r1;
    r_k(prm.eta, abs(theta), r0, r1);
    a_f = vec3((2.0 / PI) * (dot(r0, P_F_0) + dot(r1.xyz, P_F_1)));
    a_b = vec3((2.0 / PI) * (dot(r0, P_B_0) + dot(r1.xyz, P_B_1)));
    return;
  }
  if (lobe == 1) {
    vec3 a, kappa;
    tt_lobe(prm, theta, a, kappa);
    for (int c = 0; c < 3; c++) {
      float energy = a[c] * circ_integral_kappa(kappa[c]);
      float forward = phi_f(PI, lobe_width(kappa[c]));
      a_f[c] = energy * forward;
      a_b[c] = energy * (1.0 - forward);
    }
  }
  else {
    vec3 a_m, a_n, a_4, a_g;
    vec4 mu, kappa;
    trt_lobes(prm, theta, prm.eta, a_m, a_n, a_4, a_g, mu, kappa);
    add_circular_attenuation(a_m, mu.x, kappa.x, a_f, a_b);
    add_circular_attenuation(a_n, mu.y, kappa.y, a_f, a_b);
    add_circular_attenuation(a_n, -mu.y, kappa.y, a_f, a_b);
    add_circular_attenuation(a_4, mu.z, kappa.z, a_f, a_b);
    add_circular_attenuation(a_g, mu.w, kappa.w, a_f, a_b);
    add_circular_attenuation(a_g, -mu.w, kappa.w, a_f, a_b);
  }
  a_f = max(a_f, vec3(0.0));
  a_b = max(a_b, vec3(0.0));
}

/* sum_t w_t x_t / sum_t w_t, the plain mean where sum_t w_t < WEIGHT_MIN (§7.2 guard) */
vec3 weighted_mean(vec3 w0, vec3 w1, vec3 w2, vec3 x)
{
  vec3 total = w0 + w1 + w2;
  vec3 mean = (w0 * x.x + w1 * x.y + w2 * x.z) / max(total, vec3(WEIGHT_MIN));
  return mix(mean, vec3((x.x + x.y + x.z) / 3.0), lessThan(total, vec3(WEIGHT_MIN)));
}

/* §7.2 (Eq. 29): guarded totals, beta_f^2 and the backscatter A_b, Delta_b, sigma_b at theta */
DualAverages dual_averages(HairParams prm, float theta)
{
  vec3 f0, b0, f1, b1, f2, b2;
  lobe_attenuations(0, prm, theta, f0, b0);
  lobe_attenuations(1, prm, theta, f1, b1);
  lobe_attenuations(2, prm, theta, f2, b2);
  vec3 a_f = f0 + f1 + f2;
  vec3 a_b = b0 + b1 + b2;
  vec3 sum = a_f + a_b;
  vec3 scale = mix(vec3(1.0), ENERGY_MAX / max(sum, vec3(ENERGY_MAX)), greaterThan(sum, vec3(ENERGY_MAX)));
  a_f *= scale;
  a_b *= scale;
  vec3 beta2 = prm.beta * prm.beta;
  vec3 alpha_f = weighted_mean(f0, f1, f2, prm.alpha);
  vec3 alpha_b = weighted_mean(b0, b1, b2, prm.alpha);
  vec3 beta_f2 = weighted_mean(f0, f1, f2, beta2);
  vec3 beta_b2 = weighted_mean(b0, b1, b2, beta2);
  vec3 one_m = (1.0 - a_f) * (1.0 + a_f);
  vec3 a_f2 = a_f * a_f;
  vec3 a_b2 = a_b * a_b;
  DualAverages avg;
  avg.a_f = a_f;
  avg.a_b = a_b;
  avg.beta_f2 = beta_f2;
  avg.A_b = a_b * a_f2 / one_m + a_b * a_b2 * a_f2 / (one_m * one_m * one_m);
  avg.Delta_b = alpha_b * (1.0 - 2.0 * a_b2 / (one_m * one_m)) +
                alpha_f * (2.0 * one_m * one_m + 4.0 * a_f2 * a_b2) / (one_m * one_m * one_m);
  vec3 b = max(a_b, vec3(WEIGHT_MIN));
  vec3 beta_f = sqrt(beta_f2);
  vec3 beta_b = sqrt(beta_b2);
  vec3 sigma_b = (1.0 + 0.7 * a_f2) * (b * sqrt(2.0 * beta_f2 + beta_b2) + b * b * b * sqrt(2.0 * beta_f2 + 3.0 * beta_b2)) /
                 (b + b * b * b * (2.0 * beta_f + 3.0 * beta_b));
  avg.sigma_b = min(sigma_b, vec3(1.0));
  return avg;
}

/* e^x - 1 without cancellation near 0 (numpy's expm1) */
vec3 expm1(vec3 x)
{
  return mix(exp(x) - 1.0, x * (1.0 + x * (0.5 + x / 6.0)), lessThan(abs(x), vec3(1.0e-2)));
}

/* §7.3 for a Poisson number N of strands met, mean n: T_f = d_f E[a_f^N | N >= 1] (out t_f) and
 * sigma_f^2 = E[N | N >= 1] beta_f^2 (out sigma_f2) */
void forward_scattering(DualAverages avg, float n, float d_f, out vec3 t_f, out vec3 sigma_f2)
{
  vec3 a_f = max(avg.a_f, vec3(A_F_MIN));
  if (n < N_SMALL) {
    t_f = d_f * a_f * (1.0 + 0.5 * n * (a_f - 1.0));
    sigma_f2 = (1.0 + 0.5 * n) * avg.beta_f2;
    return;
  }
  float met = -expm1(vec3(-n)).x;
  vec3 x = n * a_f;
  vec3 log_expm1 = mix(log(max(expm1(min(x, vec3(20.0))), vec3(1.0e-37))), x, greaterThan(x, vec3(20.0)));
  vec3 log_t = max(-n + log_expm1 - log(met), vec3(LOG_T_MIN));
  t_f = d_f * exp(log_t);
  sigma_f2 = n / met * avg.beta_f2;
}

/* §7.4 [PROP] lobe t's azimuthal representation for one light at the window's centre theta_d: R in w0
 * (sum_k r_k B_k(Delta_j)); TT as three one-channel lobes, TRT as six lobes, each with weight
 * a I(kappa) / pi, squared width lam^2 and Delta = |wrap(phi_o - mu - phi_j)| */
struct GlobalLobe {
  vec3 w0;
  vec3 w1;
  vec3 w2;
  vec3 w3;
  vec3 w4;
  vec3 w5;
  vec3 lam2_a;   /* lobes 0-2 */
  vec3 lam2_b;   /* lobes 3-5 */
  vec3 delta_a;
  vec3 delta_b;
};

GlobalLobe global_lobe(int lobe, HairParams prm, float theta_c, float phi_o, float phi_j)
{
  GlobalLobe g;
  g.w0 = g.w1 = g.w2 = g.w3 = g.w4 = g.w5 = vec3(0.0);
  g.lam2_a = g.lam2_b = vec3(1.0);
  g.delta_a = g.delta_b = vec3(0.0);
  if (lobe == 3) {              /* the backscatter lobe needs no azimuthal representation */
    return g;
  }
  if (lobe == 0) {
    vec4 r0, r1, b0, b1;
    r_k(prm.eta, abs(theta_c), r0, r1);
    b_k(phi_o - phi_j, b0, b1);
    g.w0 = vec3(dot(r0, b0) + dot(r1.xyz, b1.xyz));
    return g;
  }
  if (lobe == 1) {
    vec3 a, kappa;
    tt_lobe(prm, theta_c, a, kappa);
    vec3 w = a / PI * vec3(circ_integral_kappa(kappa.x), circ_integral_kappa(kappa.y), circ_integral_kappa(kappa.z));
    g.w0 = vec3(w.x, 0.0, 0.0);
    g.w1 = vec3(0.0, w.y, 0.0);
    g.w2 = vec3(0.0, 0.0, w.z);
    vec3 lam = vec3(lobe_width(kappa.x), lobe_width(kappa.y), lobe_width(kappa.z));
    g.lam2_a = lam * lam;
    g.delta_a = vec3(abs(wrap(phi_o - PI - phi_j)));
    return g;
  }
  vec3 a_m, a_n, a_4, a_g;
  vec4 mu, kappa;
  trt_lobes(prm, theta_c, prm.eta, a_m, a_n, a_4, a_g, mu, kappa);
  g.w0 = a_m / PI * circ_integral_kappa(kappa.x);
  g.w1 = a_n / PI * circ_integral_kappa(kappa.y);
  g.w2 = g.w1;
  g.w3 = a_4 / PI * circ_integral_kappa(kappa.z);
  g.w4 = a_g / PI * circ_integral_kappa(kappa.w);
  g.w5 = g.w4;
  vec4 lam = vec4(lobe_width(kappa.x), lobe_width(kappa.y), lobe_width(kappa.z), lobe_width(kappa.w));
  g.lam2_a = vec3(lam.x * lam.x, lam.y * lam.y, lam.y * lam.y);
  g.lam2_b = vec3(lam.z * lam.z, lam.w * lam.w, lam.w * lam.w);
  g.delta_a = vec3(abs(wrap(phi_o - mu.x - phi_j)), abs(wrap(phi_o - mu.y - phi_j)), abs(wrap(phi_o + mu.y - phi_j)));
  g.delta_b = vec3(abs(wrap(phi_o - mu.z - phi_j)), abs(wrap(phi_o - mu.w - phi_j)), abs(wrap(phi_o + mu.w - phi_j)));
  return g;
}

/* §7.4: N^G_t against the SRBF: I(lam') times R's B_k sum, or the circular lobes'
 * (a/pi) I(lam) I(lam') Psi(sqrt(lam^2 + lam'^2), Delta) clamped >= 0; lobe 3 (backscatter): I(lam') */
vec3 global_inner(int lobe, GlobalLobe g, float kappa_p)
{
  float i_p = circ_integral_kappa(kappa_p);
  if (lobe == 3) {
    return vec3(i_p);
  }
  if (lobe == 0) {
    return g.w0 * i_p;
  }
  float lam_p2 = 2.0 / kappa_p;
  vec3 total = g.w0 * psi(sqrt(g.lam2_a.x + lam_p2), g.delta_a.x) + g.w1 * psi(sqrt(g.lam2_a.y + lam_p2), g.delta_a.y) +
               g.w2 * psi(sqrt(g.lam2_a.z + lam_p2), g.delta_a.z);
  if (lobe == 2) {
    total += g.w3 * psi(sqrt(g.lam2_b.x + lam_p2), g.delta_b.x) + g.w4 * psi(sqrt(g.lam2_b.y + lam_p2), g.delta_b.y) +
             g.w5 * psi(sqrt(g.lam2_b.z + lam_p2), g.delta_b.z);
  }
  return max(total * i_p, vec3(0.0));
}

/* f(x) = inner(kappa'(x)) cos^2 x / cos^2 theta_d times the SRBF theta correction */
vec3 smooth_integrand(int lobe, GlobalLobe g, float x, float theta_o, float theta_j, float lam_j, bool wide)
{
  float theta_d = 0.5 * (theta_o - x);
  float kappa_p = srbf_azimuthal_kappa(lam_j, cos(x), cos(theta_j));
  return global_inner(lobe, g, kappa_p) * cosine_ratio(x, theta_d) * srbf_theta_correction(x, theta_j, lam_j, wide);
}

/* the quadrature of smooth_lobe_srbf on [xa, xb] with n segments, every channel against its own Gaussian
 * product, the lobe set up at theta_c */
vec3 window_integral(int lobe, HairParams prm, float theta_c, float xa, float xb, float n, vec3 log_b, vec3 mu3,
                     vec3 lam3, vec3 beta, float theta_o, float phi_o, float theta_j, float phi_j, float lam_j)
{
  bvec3 live = bvec3(log_b.x >= LOG_B_MIN && xb > xa, log_b.y >= LOG_B_MIN && xb > xa,
                     log_b.z >= LOG_B_MIN && xb > xa);
  if (!any(live)) {
    return vec3(0.0);
  }
  bool wide = lam_j > WIDE_SRBF;
  GlobalLobe g = global_lobe(lobe, prm, theta_c, phi_o, phi_j);
  int stride = MAX_SEGMENTS / int(n);
  float x0 = xa;
  vec3 f0 = smooth_integrand(lobe, g, x0, theta_o, theta_j, lam_j, wide);
  vec3 q = vec3(0.0);
  for (int k = 1; k <= int(n); k++) {
    float x1 = xa + (xb - xa) * (float(k * stride) / 8.0);
    vec3 f1 = smooth_integrand(lobe, g, x1, theta_o, theta_j, lam_j, wide);
    for (int c = 0; c < 3; c++) {
      q[c] += linear_segment(x0, x1, vec3(f0[c]), vec3(f1[c]), mu3[c], live[c] ? lam3[c] : 1.0).x;
    }
    x0 = x1;
    f0 = f1;
  }
  vec3 value = exp(log_b) / (SQRT_2PI * beta) * max(q, vec3(0.0));
  return mix(vec3(0.0), value, live);
}

/* §7.4-7.5 outer integral of a smooth lobe, per channel (alpha, beta per channel):
 * int g(x; 2 alpha - theta_o, 2 sqrt2 beta) g^c(x; theta_j, lam_j) f(x) dx / (sqrt(2 pi) beta), on nodes
 * shared by the channels, or on each channel's own window where the windows lie too far apart; channels
 * whose weight is below WEIGHT_REL of the largest are left out */
vec3 smooth_lobe_srbf(int lobe, HairParams prm, vec3 alpha, vec3 beta, float theta_o, float phi_o, float theta_j,
                      float phi_j, float lam_j, vec3 weight)
{
  vec3 log_b, mu3, lam3, lo, hi, n;
  for (int c = 0; c < 3; c++) {
    vec4 lp = longitudinal_product(alpha[c], beta[c], theta_o, theta_j, lam_j);
    vec3 win = quadrature_window(lp.y, lp.z, float(MAX_SEGMENTS));
    log_b[c] = lp.x;
    mu3[c] = lp.y;
    lam3[c] = lp.z;
    lo[c] = win.x;
    hi[c] = win.y;
    n[c] = win.z;
  }
  bvec3 kept = greaterThan(weight, vec3(WEIGHT_REL * max(max(weight.x, weight.y), weight.z)));
  log_b = mix(vec3(-1.0e30), log_b, kept);
  vec3 lo_all = lo;
  lo = mix(vec3(max(max(hi.x, hi.y), hi.z)), lo, kept);
  hi = mix(vec3(min(min(lo_all.x, lo_all.y), lo_all.z)), hi, kept);
  float xa = min(min(lo.x, lo.y), lo.z);
  float xb = max(max(hi.x, hi.y), hi.z);
  vec3 span = max(hi - lo, vec3(0.0));
  bool joint = xb - xa <= SHARED_WINDOW * max(max(span.x, span.y), span.z);
  vec3 result = vec3(0.0);
  for (int c = 0; c < (joint ? 1 : 3); c++) {     /* one call site: the shared window, or each channel's */
    float theta_c = 0.5 * (theta_o - (joint ? (mu3.x + mu3.y + mu3.z) / 3.0 : mu3[c]));
    vec3 r = window_integral(lobe, prm, theta_c, joint ? xa : lo[c], joint ? xb : hi[c],
                             joint ? max(max(n.x, n.y), n.z) : n[c], log_b, mu3, lam3, beta, theta_o, phi_o,
                             theta_j, phi_j, lam_j);
    if (joint) {
      result = r;
    }
    else {
      result[c] = r[c];
    }
  }
  return result;
}

/* §7.4: G_j = s_M sum_t of the lobes widened to sqrt(beta_t^2 + sigma_f^2) */
vec3 global_term(HairParams prm, float theta_o, float phi_o, float theta_j, float phi_j, float lam_j, vec3 sigma_f2,
                 vec3 t_f)
{
  vec3 total = vec3(0.0);
  for (int t = 0; t < 3; t++) {
    total += smooth_lobe_srbf(t, prm, vec3(prm.alpha[t]), sqrt(prm.beta[t] * prm.beta[t] + sigma_f2), theta_o,
                              phi_o, theta_j, phi_j, lam_j, t_f);
  }
  return prm.s_M * total;
}

/* §7.5: B_j with the backscatter lobe widened by spread2 (0: B^d, sigma_f^2: B^s) */
vec3 backscatter_term(HairParams prm, DualAverages avg, float theta_o, float theta_j, float lam_j, vec3 spread2)
{
  vec3 width = sqrt(avg.sigma_b * avg.sigma_b + spread2);
  return 2.0 * avg.A_b / PI * smooth_lobe_srbf(3, prm, avg.Delta_b, width, theta_o, 0.0, theta_j, 0.0, lam_j, avg.A_b);
}

/* §7.6: multiple scattering of one unit SRBF: direct d_b B^d + (1 - V) T_f d_f [G + pi d_b B^s]; a term whose
 * weight (direct d_b A_b, or (1 - V) d_f T_f) is below MS_SKIP is not evaluated */
vec3 dual_light(HairParams prm, float theta_o, float phi_o, float theta_j, float phi_j, float lam_j,
                float visibility, float count, float direct)
{
  DualAverages avg = dual_averages(prm, theta_j);
  vec3 t_f, sigma_f2;
  forward_scattering(avg, count, prm.d_f, t_f, sigma_f2);
  vec3 result = vec3(0.0);
  float local_weight = direct * prm.d_b * max(max(avg.A_b.x, avg.A_b.y), avg.A_b.z);
  if (local_weight > MS_SKIP) {
    result += direct * prm.d_b * backscatter_term(prm, avg, theta_o, theta_j, lam_j, vec3(0.0));
  }
  float carried = (1.0 - visibility) * prm.d_f * max(max(t_f.x, t_f.y), t_f.z);
  if (carried > MS_SKIP) {
    vec3 scattered = global_term(prm, theta_o, phi_o, theta_j, phi_j, lam_j, sigma_f2, t_f) +
                     PI * prm.d_b * backscatter_term(prm, avg, theta_o, theta_j, lam_j, sigma_f2);
    result += (1.0 - visibility) * t_f * prm.d_f * scattered;
  }
  return result;
}

/* one lobe under light j: a directional light (flag 128: lam = 0, amp its power) or an SRBF */
vec3 shade_lobe(int lobe, HairParams prm, vec2 o, vec2 l, float lam_j, int flags)
{
  return ((flags & FLAG_DIRECTIONAL) != 0) ? shade_lobe_directional(lobe, prm, o.x, o.y, l.x, l.y)
                              : shade_lobe_srbf(lobe, prm, o.x, o.y, l.x, l.y, lam_j);
}

/* TT's share of light j's visibility (docs/shadows.md): TT takes its light from behind the strand, along
 * -wo, where the hair behind the visible strands and the meshes behind the hair block it (v_behind);
 * the product of the light's and TT's Gaussians in (theta, phi) lies a fraction f of the way from the
 * light's axis (visibility v_light) to there, and the visibility is interpolated geometrically */
float tt_visibility(HairParams prm, vec2 l, float lam_j, float v_light, float v_behind)
{
  float light_var = 0.5 * lam_j * lam_j;
  float c = cos(l.x);
  float light_var_phi = light_var / max(c * c, TT_COS2_MIN);
  float f = light_var / (light_var + 4.0 * prm.beta.y * prm.beta.y) *
            light_var_phi / (light_var_phi + TT_AZIMUTH_WIDTH * TT_AZIMUTH_WIDTH);
  return pow(max(v_light, V_FLOOR), 1.0 - f) * pow(max(v_behind, V_FLOOR), f);
}

/* §7.6, §5.5: per lobe the V_j-shadowed single scattering and the multiple scattering, summed over the
 * SRBF lights of the uniform buffer; V_j = exp(-tau_j) and n_j from the opacity maps when bound (else 1
 * and 0), averaged over the pixel's visible strands at depths pixel.xy behind p along the view ray; the meshes'
 * visibility scales the direct terms and all the multiple scattering of the light (it enters the hair
 * from outside).  ``pixel``: xy the depths, w the transmittance behind the visible strands along the view
 * ray (gbuffer_read.glsl visible_hair), which TT's share of the visibility leans towards.  Flags (a
 * compile-time constant at the call, so unused terms compile away): lobe
 * bits 1, 2, 4; 8 multiple scattering; 16 V_j on the direct terms; 32 maps bound; 128 directional lights. */
void shade(HairParams prm, vec3 u, vec3 v, vec3 wo, vec3 p, vec4 pixel, int flags, out vec3 r, out vec3 tt,
           out vec3 trt, out vec3 ms)
{
  vec2 o = hair_frame(wo, u, v);
  r = vec3(0.0);
  tt = vec3(0.0);
  trt = vec3(0.0);
  ms = vec3(0.0);
  for (int j = 0; j < hair.counts.x; j++) {
    vec3 amp = hair.light_amp[j].rgb;
    if (!any(greaterThan(amp, vec3(0.0)))) {
      continue;
    }
    vec4 axis_lam = hair.light_axis_lam[j];
    vec2 l = hair_frame(axis_lam.xyz, u, v);
    vec4 v_n = ((flags & FLAG_MAPS) != 0) ? pixel_visibility(j, p, -wo, pixel.xy) : vec4(1.0, 0.0, 1.0, 1.0);
    float direct = ((flags & FLAG_SHADOWS) != 0) ? v_n.x : 1.0;
    if (direct >= V_SKIP) {
      vec3 lobe_v = vec3(direct);
      if ((flags & (FLAG_TT | FLAG_SHADOWS | FLAG_MAPS)) == (FLAG_TT | FLAG_SHADOWS | FLAG_MAPS)) {
        lobe_v.y = tt_visibility(prm, l, axis_lam.w, direct, pixel.w);
      }
      if ((flags & FLAG_R) != 0) {
        r += amp * lobe_v.x * shade_lobe(0, prm, o, l, axis_lam.w, flags);
      }
      if ((flags & FLAG_TT) != 0) {
        tt += amp * lobe_v.y * shade_lobe(1, prm, o, l, axis_lam.w, flags);
      }
      if ((flags & FLAG_TRT) != 0) {
        trt += amp * lobe_v.z * shade_lobe(2, prm, o, l, axis_lam.w, flags);
      }
    }
    if ((flags & FLAG_MULTIPLE) != 0) {
      ms += amp * v_n.w * dual_light(prm, o.x, o.y, l.x, l.y, axis_lam.w, v_n.z, v_n.y, direct / max(v_n.w, 1.0e-30));
    }
  }
}
