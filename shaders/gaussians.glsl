/* Gaussian toolkit (mirrors precompute/gaussians.py; docs/algorithm.md §1.2, §3). */

#define PI 3.14159265358979
#define TWO_PI 6.28318530717959
#define HALF_PI 1.57079632679490
#define HALF_SQRT_PI 0.886226925452758
#define TWO_OVER_SQRT_PI 1.12837916709551

/* §1.1: x - 2 pi floor((x + pi) / 2 pi) */
float wrap(float x)
{
  return x - TWO_PI * floor((x + PI) / TWO_PI);
}

/* asin through atan: Mesa's (llvmpipe) asin is 4e-4 rad off, its atan 3e-6; GLSL leaves both loose */
float safe_asin(float x)
{
  x = clamp(x, -1.0, 1.0);
  return atan(x, sqrt(max(1.0 - x * x, 0.0)));
}

/* §1.2: g(x; mu, lam) = exp(-(x - mu)^2 / lam^2) */
float gauss(float x, float mu, float lam)
{
  float z = (x - mu) / lam;
  return exp(-z * z);
}

/* §3.6 cancellation-free log factor and sharpness of a circular product, delta = mu1 - mu2: (ell, kappa3) */
vec2 circ_product_factor(float delta, float kap1, float kap2)
{
  float c = cos(0.5 * delta);
  float s = sin(0.5 * delta);
  float kap3 = sqrt((kap1 - kap2) * (kap1 - kap2) + 4.0 * kap1 * kap2 * c * c);
  return vec2(-4.0 * kap1 * kap2 * s * s / max(kap1 + kap2 + kap3, 1.0e-37), kap3);
}

/* §3.6: (ell = log b, mu3, kappa3) of g^c(mu1, kap1) g^c(mu2, kap2) */
vec3 circ_product(float mu1, float kap1, float mu2, float kap2)
{
  vec2 f = circ_product_factor(mu1 - mu2, kap1, kap2);
  float mu3 = atan(kap1 * sin(mu1) + kap2 * sin(mu2), kap1 * cos(mu1) + kap2 * cos(mu2));
  return vec3(f.x, mu3, f.y);
}

/* §3.5: exp(-kappa) I0(kappa), A&S 9.8.1 (kappa < 3.75) and 9.8.2 */
float i0e(float kappa)
{
  if (kappa < 3.75) {
    float s = (kappa / 3.75) * (kappa / 3.75);
    return exp(-kappa) *
           (1.0 + s * (3.5156229 + s * (3.0899424 + s * (1.2067492 +
            s * (0.2659732 + s * (0.0360768 + s * 0.0045813))))));
  }
  float s = 3.75 / kappa;
  return (0.39894228 + s * (0.01328592 + s * (0.00225319 + s * (-0.00157565 + s * (0.00916281 +
          s * (-0.02057706 + s * (0.02635537 + s * (-0.01647633 + s * 0.00392377)))))))) /
         sqrt(kappa);
}

/* §3.5: 2 pi I0e(kappa) */
float circ_integral_kappa(float kappa)
{
  return TWO_PI * i0e(kappa);
}

/* §3.4 rules 1-2 for x >= 0: the series below 0.5, A&S 7.1.25 above */
float erf_positive(float x)
{
  if (x < 0.5) {
    float x2 = x * x;
    return TWO_OVER_SQRT_PI * x * (1.0 + x2 * (-1.0 / 3.0 + x2 * (0.1 + x2 * (-1.0 / 42.0))));
  }
  float t = 1.0 / (1.0 + 0.47047 * x);
  return 1.0 - t * (0.3480242 + t * (-0.0958798 + t * 0.7478556)) * exp(-x * x);
}

/* §3.4: odd extension */
float erf_as(float x)
{
  return sign(x) * erf_positive(abs(x));
}

/* §3.4 rule 3: A&S 7.1.26 erfc form for x >= 0 */
float erfc_positive(float x)
{
  float t = 1.0 / (1.0 + 0.3275911 * x);
  return t * (0.254829592 + t * (-0.284496736 + t * (1.421413741 + t * (-1.453152027 +
              t * 1.061405429)))) * exp(-x * x);
}

/* §3.4 rule 3: erf(x1) - erf(x0), erfc differences when both lie beyond 2 on one side */
float erf_diff(float x0, float x1)
{
  bool neg = (x0 < -2.0) && (x1 < -2.0);
  if (neg || ((x0 > 2.0) && (x1 > 2.0))) {
    float u0 = neg ? -x1 : x0;
    float u1 = neg ? -x0 : x1;
    return erfc_positive(abs(u0)) - erfc_positive(abs(u1));
  }
  return erf_as(x1) - erf_as(x0);
}

/* §3.3: int_{x0}^{x1} g(x; mu, lam) dx */
float gauss_integral(float x0, float x1, float mu, float lam)
{
  return HALF_SQRT_PI * lam * erf_diff((x0 - mu) / lam, (x1 - mu) / lam);
}

/* §3.3 centred form on one segment: int g(x; mu, lam) f~(x) dx, f~ linear from f0 to f1 */
vec3 linear_segment(float x0, float x1, vec3 f0, vec3 f1, float mu, float lam)
{
  float dx = x1 - x0;
  vec3 q = (f1 - f0) / ((dx == 0.0) ? 1.0 : dx);
  vec3 a = f0 + q * (mu - x0);
  float dg = gauss(x1, mu, lam) - gauss(x0, mu, lam);
  return a * gauss_integral(x0, x1, mu, lam) - 0.5 * q * lam * lam * dg;
}
