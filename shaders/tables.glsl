/* Parameter-free tables (mirrors precompute/tables.py lookups, docs/algorithm.md §8).
 * Bilinear filtering is done here from four texelFetch reads, exactly as the numpy emulation does, so
 * results do not depend on a GPU's fixed-point filter weights.  TABLE_AXES_* constants are generated
 * by the renderer from precompute/tables.LAYOUT. */

/* texel-space coordinate of x on an axis (lo, hi, n): (index, fraction), clamp to edge */
vec2 table_coordinate(float x, vec3 axis)
{
  float t = clamp((x - axis.x) / (axis.y - axis.x), 0.0, 1.0);
  float uv = (t * (axis.z - 1.0) + 0.5) / axis.z;
  float s = uv * axis.z - 0.5;
  float i0 = floor(s);
  return vec2(clamp(i0, 0.0, axis.z - 1.0), s - i0);
}

vec4 table_fetch(sampler2D tex, vec3 x_axis, vec3 y_axis, float x, float y)
{
  vec2 cx = table_coordinate(x, x_axis);
  vec2 cy = table_coordinate(y, y_axis);
  int ix = int(cx.x);
  int iy = int(cy.x);
  int jx = min(ix + 1, int(x_axis.z) - 1);
  int jy = min(iy + 1, int(y_axis.z) - 1);
  vec4 bottom = texelFetch(tex, ivec2(ix, iy), 0) * (1.0 - cx.y) + texelFetch(tex, ivec2(jx, iy), 0) * cx.y;
  vec4 top = texelFetch(tex, ivec2(ix, jy), 0) * (1.0 - cx.y) + texelFetch(tex, ivec2(jx, jy), 0) * cx.y;
  return bottom * (1.0 - cy.y) + top * cy.y;
}

/* width coordinate u = lam / (1 + lam), infinite widths -> 1 */
float table_width(float lam)
{
  lam = min(lam, 1.0e30);
  return lam / (1.0 + lam);
}

/* C^_k(lam', Delta), k = 0..3 in the first vec4, 4..6 in the second (§5.3) */
void c_hat(float lam_p, float delta, out vec4 c0, out vec4 c1)
{
  float u = table_width(lam_p);
  float d = abs(wrap(delta));
  c0 = table_fetch(tex_c_hat_0, TABLE_AXES_c_hat_0_X, TABLE_AXES_c_hat_0_Y, d, u);
  c1 = table_fetch(tex_c_hat_1, TABLE_AXES_c_hat_1_X, TABLE_AXES_c_hat_1_Y, d, u);
}

/* H^TT_k(eta, |theta_d|), k = 0, 2, 4 (§5.2) */
vec3 h_tt(float eta, float theta_d)
{
  return table_fetch(tex_h_tt, TABLE_AXES_h_tt_X, TABLE_AXES_h_tt_Y, abs(theta_d), eta).rgb;
}

/* H^TRT_k(eta, |theta_d|), k = 0, 2, 4 in rgb and the main-lobe width W^TRT in a (§5.2) */
vec4 h_trt(float eta, float theta_d)
{
  return table_fetch(tex_h_trt, TABLE_AXES_h_trt_X, TABLE_AXES_h_trt_Y, abs(theta_d), eta);
}

/* r_k(eta, |theta_d|), k = 0..3 and 4..6 (§5.2) */
void r_k(float eta, float theta_d, out vec4 r0, out vec4 r1)
{
  r0 = table_fetch(tex_r_0, TABLE_AXES_r_0_X, TABLE_AXES_r_0_Y, abs(theta_d), eta);
  r1 = table_fetch(tex_r_1, TABLE_AXES_r_1_X, TABLE_AXES_r_1_Y, abs(theta_d), eta);
}

/* kappa(rho) 2 pi rho^2 of the §3.7 width solve, rho = E / (2 pi a): a 1D table, its rows identical,
 * so the bilinear fetch reduces to two texels of row 0 */
float width_table(float rho)
{
  vec2 c = table_coordinate(rho, TABLE_AXES_width_X);
  int i = int(c.x);
  int j = min(i + 1, int(TABLE_AXES_width_X.z) - 1);
  return texelFetch(tex_width, ivec2(i, 0), 0).r * (1.0 - c.y) + texelFetch(tex_width, ivec2(j, 0), 0).r * c.y;
}

/* forward fraction Phi_f(|wrap mu|, lam) (§7.1) */
float phi_f(float mu, float lam)
{
  return table_fetch(tex_phi_psi, TABLE_AXES_phi_psi_X, TABLE_AXES_phi_psi_Y, abs(wrap(mu)), table_width(lam)).r;
}

/* arc fraction Psi(lam, |wrap Delta|) (§7.4) */
float psi(float lam, float delta)
{
  return table_fetch(tex_phi_psi, TABLE_AXES_phi_psi_X, TABLE_AXES_phi_psi_Y, abs(wrap(delta)), table_width(lam)).g;
}

/* B_k(|wrap phi|), k = 0..3 (row 0) and 4..6 (row 1) (§7.4) */
void b_k(float phi, out vec4 b0, out vec4 b1)
{
  float p = abs(wrap(phi));
  b0 = table_fetch(tex_b_k, TABLE_AXES_b_k_X, TABLE_AXES_b_k_Y, p, 0.0);
  b1 = table_fetch(tex_b_k, TABLE_AXES_b_k_X, TABLE_AXES_b_k_Y, p, 1.0);
}
