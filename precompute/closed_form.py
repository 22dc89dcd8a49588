"""Numpy twin of the hair shader: closed-form single scattering of R, TT and TRT under SRBF lights.

docs/algorithm.md §5.  ``shaders/closed_form.glsl`` mirrors these functions one to one (same names,
same order, same clamps), so the two can be read side by side; the GPU tests compare them per pixel.

Shapes: shading points on the leading axes ``(...)``, quadrature nodes on axis ``K`` after them,
RGB on the last axis.  Every function keeps the input float dtype (float32 in -> the shader's math).
"""
from __future__ import annotations

import math

import numpy as np

from . import marschner
from .gaussians import circ_integral_kappa, circ_product, circ_product_factor, linear_quadrature, wrap
from .params import LOBES

SQRT_2PI = math.sqrt(2.0 * math.pi)
LOG_B_MIN = math.log(1e-4)      # §5.4 step 1: cull a lobe whose longitudinal overlap is below 1e-4
WIDE_SRBF = 0.5                 # §5.4 step 1: wide path above this bandwidth
COS_MIN = 1e-3                  # §10.2: cos(theta_t), and cos(theta_d) of a directional light
RATIO_MAX = 4.0                 # §10.2: cos^2(theta_i)/cos^2(theta_d) <= 4
COS2_D_MIN = 1e-12              # below it cos^2(theta_d) counts as 0 in that ratio (the pole limit, 4)
KAPPA_AZ_MIN = 1e-12            # SRBF azimuthal sharpness floor: lam' = 1.4e6 is uniform, and finite
EXP_MAX = 80.0                  # exponent clamp: nodes of culled lobes stay finite
MAX_SEGMENTS = 8                # §5.4 step 2: n in {2, 4, 8}; all three share the 9 nodes of n = 8
TT_WINDOW = 1.5                 # §5.2 TT window: kappa_w (1 - cos phi_cut), measured (docs/closed_form.md)
TT_KEPT_MIN = 0.05              # the window never scales TT by more than 1 / 0.05
KAPPA_POINT = 1.0e6             # azimuthal sharpness standing in for a directional light (lam' = 1.4 mrad)


def hair_frame(w, u, v):
    """§1.1, §4.3: (theta, phi) of directions w in the frame (u tangent, v major axis, u x v)."""
    return marschner.hair_angles(w, u, v)


def longitudinal_product(alpha, beta, theta_o, theta_j, lam_j):
    """§5.4 step 1: M_t (a Gaussian in theta_i) times the SRBF's theta Gaussian -> (log b, mu3, lam3, wide)."""
    centre = 2.0 * alpha - theta_o
    var_m = 8.0 * beta * beta                  # (2 sqrt2 beta)^2
    var_j = lam_j * lam_j
    wide = lam_j > WIDE_SRBF
    log_b = np.where(wide, 0.0, -np.square(centre - theta_j) / (var_m + var_j))
    mu3 = np.where(wide, centre, (centre * var_j + var_m * theta_j) / (var_m + var_j))
    lam3 = np.where(wide, np.sqrt(var_m), np.sqrt(var_m * var_j / (var_m + var_j)))
    return log_b, mu3, lam3, wide


def srbf_theta_correction(x, theta_j, lam_j, wide):
    """§5.4 step 1: the factor that makes the quadrature integrate the exact g^c(theta_i; theta_j, lam_j).

    Wide path: g^c itself (the Gaussian product took b = 1).  Narrow path [PROP]: g^c / g =
    exp((d^2 - 4 sin^2(d/2)) / lam^2) >= 1, d = x - theta_j, which removes the g^c ~ g error of §3.1
    in the SRBF's tails and makes the two paths meet at lam_j = 0.5.
    """
    d = x - theta_j
    circ = -np.square(2.0 * np.sin(0.5 * d)) / (lam_j * lam_j)
    return np.exp(np.minimum(np.where(wide, circ, circ + np.square(d) / (lam_j * lam_j)), EXP_MAX))


def quadrature_window(mu3, lam3, cap=MAX_SEGMENTS):
    """§5.4 step 2: [x_a, x_b] = mu3 -+ 3 lam3 clipped to [-pi/2, pi/2], and the segment count (at most
    ``cap``: the quality setting, 2, 4 or 8).  A window clipped at a pole takes 8 even when lam3 < 0.05:
    with the view near the opposite pole the cosine ratio rises from 0 to 4 within the view's distance
    to it, and 2 segments left a light along the tangent 0.4-0.6x of the ground truth (view 0.001-0.01
    rad off the axis)."""
    lo, hi = mu3 - 3.0 * lam3, mu3 + 3.0 * lam3
    xa, xb = np.maximum(lo, -0.5 * math.pi), np.minimum(hi, 0.5 * math.pi)
    clipped = (lo < -0.5 * math.pi) | (hi > 0.5 * math.pi)
    n = np.minimum(np.where((lam3 >= 0.3) | clipped, 8, np.where(lam3 < 0.05, 2, 4)), cap)
    return xa, xb, n


def srbf_azimuthal_kappa(lam_j, cos_theta_i, cos_theta_j):
    """§4.2: sharpness 2/lam'^2 of the SRBF's azimuthal factor, lam' = lam / sqrt(cos theta_i cos theta_j).

    As a sharpness it needs no cosine clamp (§10.2 clamps them at 1e-3 inside lam'): at the tangent pole
    the factor is uniform.  The clamp made a narrow light along the tangent 2-3x too dark (lam 0.01-0.03,
    against ground_truth)."""
    cc = np.maximum(cos_theta_i, 0.0) * np.maximum(cos_theta_j, 0.0)
    return np.maximum(2.0 * cc / (lam_j * lam_j), KAPPA_AZ_MIN)


def cosine_ratio(x, theta_d):
    """§2.1: cos^2 theta_i / cos^2 theta_d at theta_i = x, <= 4 (§10.2).  Both cosines vanish together at
    the double pole (a node on the tangent, the view opposite), where the ratio tends to 4 along the node's
    segment: cos^2 theta_d < COS2_D_MIN (within 1e-6 rad of it) takes that limit.  A cos theta_d clamp at
    1e-3 instead sent the pole node to 0 and dimmed a narrow light along the tangent 3x."""
    cd2 = np.square(np.cos(theta_d))
    return np.where(cd2 < COS2_D_MIN, RATIO_MAX,
                    np.minimum(np.square(np.cos(x)) / np.maximum(cd2, COS2_D_MIN), RATIO_MAX))


def circular_lobe_against_srbf(a, mu, kappa, phi_o, phi_j, kappa_p):
    """§5.3: int a g^c(phi_i; phi_o - mu, kappa) g^c(phi_i; phi_j, kappa') dphi_i = a 2pi e^l I0e(kappa3)."""
    ell, kappa3 = circ_product_factor(phi_o - mu - phi_j, kappa, kappa_p)
    return a * np.exp(ell) * circ_integral_kappa(kappa3)


def absorption_exponent(sigma_a, eta, theta_d):
    """§2.5: sigma' = sigma_a / cos(theta_t), cos(theta_t) = sqrt(1 - sin^2(theta_d)/eta^2)."""
    cos_t = np.sqrt(np.maximum(1.0 - np.square(np.sin(theta_d) / eta), 0.0))
    return sigma_a / np.maximum(cos_t, COS_MIN)[..., None]


def series_energy(H, p, sigma_p, eta_p):
    """§5.2: E_t / e^{-2 p sigma'} = H0 + p sigma'/eta'^2 H2 + (p^2 sigma'^2 + p sigma'/2)/(2 eta'^4) H4."""
    e2 = np.square(eta_p)[..., None]
    return (H[..., 0:1] + p * sigma_p / e2 * H[..., 1:2]
            + (p * p * np.square(sigma_p) + 0.5 * p * sigma_p) / (2.0 * np.square(e2)) * H[..., 2:3])


def fresnel_normal(eta_p, eta_pp):
    """§2.6: F0 = F(eta', eta'', 0) = ((eta'-1)/(eta'+1))^2/2 + ((eta''-1)/(eta''+1))^2/2."""
    return 0.5 * (np.square((eta_p - 1.0) / (eta_p + 1.0)) + np.square((eta_pp - 1.0) / (eta_pp + 1.0)))


def tabulated_width(tables, a, E):
    """§3.7 via the width table: (a_out, kappa) with a_out I(kappa) = E exactly; kappa = 0 for rho >= 0.99."""
    rho = np.clip(E / (2.0 * math.pi * a), 1e-6, 0.99)
    kappa = np.where(rho >= 0.99, 0.0, tables.width(rho) / (2.0 * math.pi * np.square(rho)))
    return E / circ_integral_kappa(kappa), kappa


def tt_lobe(prm, tables, theta_d, sigma_a):
    """§5.2 TT: one circular Gaussian at pi with the analytic peak and an energy-exact width, per channel."""
    eta = prm.eta
    eta_p, eta_pp = marschner.bravais(eta, theta_d)
    sigma_p = absorption_exponent(sigma_a, eta, theta_d)
    energy = series_energy(tables.h_tt(eta, np.abs(theta_d)), 1.0, sigma_p, eta_p)
    peak = (np.square(1.0 - fresnel_normal(eta_p, eta_pp)) / (4.0 * (1.0 - 1.0 / eta_p)))[..., None]
    a, kappa = tabulated_width(tables, peak, np.maximum(energy, 0.0))
    return a * np.exp(-2.0 * sigma_p), kappa


def tt_window(eta_p, kappa):
    """§5.2 TT window (docs/closed_form.md): TT scatters only into |phi| >= phi_cut = 2 asin(1/eta'); the lobe
    times 1 - exp(kappa_w (cos phi - 1)), kappa_w = TT_WINDOW / (1 - cos phi_cut) = TT_WINDOW eta'^2 / 2, is
    the lobe less a notch lobe: the product of the lobe at pi and the window's Gaussian at 0, of sharpness
    |kappa_w - kappa| centred at 0 or pi.  -> (energy-keeping scale, ell, mu, kappa of the notch)."""
    kappa_w = (0.5 * TT_WINDOW * np.square(eta_p))[..., None]
    kappa_n = np.abs(kappa_w - kappa)
    ell = kappa_n - kappa_w - kappa
    mu = np.where(kappa_w >= kappa, 0.0, math.pi)
    whole = circ_integral_kappa(kappa)
    scale = whole / np.maximum(whole - np.exp(ell) * circ_integral_kappa(kappa_n), TT_KEPT_MIN * whole)
    return scale, ell, mu, kappa_n


def tt_inner(prm, tables, theta_d, sigma_a, phi_o, phi_j, kappa_p):
    """§5.3 TT: the windowed lobe at phi_o - pi against the SRBF, max(0, lobe - notch), energy kept."""
    a, kappa = tt_lobe(prm, tables, theta_d, sigma_a)
    eta_p, _ = marschner.bravais(prm.eta, theta_d)
    scale, ell, mu, kappa_n = tt_window(eta_p, kappa)
    po, pj, kp = phi_o[..., None], phi_j[..., None], kappa_p[..., None]
    lobe = circular_lobe_against_srbf(a, math.pi, kappa, po, pj, kp)
    notch = circular_lobe_against_srbf(a * np.exp(ell), mu, kappa_n, po, pj, kp)
    return scale * np.maximum(lobe - notch, 0.0)


def trt_lobes(prm, tables, theta_d, sigma_a, eta_s):
    """§5.2 TRT: six signed circular Gaussians (amplitude (...,3), centre, sharpness) from the notched lobe."""
    eta_p, _ = marschner.bravais(eta_s, theta_d)
    sigma_p = absorption_exponent(sigma_a, eta_s, theta_d)
    atten = np.exp(-4.0 * sigma_p)
    energy = atten * series_energy(tables.h_trt(eta_s, np.abs(theta_d)), 2.0, sigma_p, eta_p)
    lam_m = tables.w_trt(eta_s, np.abs(theta_d))
    kappa_m = 2.0 / np.square(lam_m)
    a_m = np.maximum(energy, 0.0) / circ_integral_kappa(kappa_m)[..., None]
    h_c, phi_c, dh, t = marschner.caustic(eta_p, prm)
    kappa_n = 1.0 / (prm.w_c * prm.w_c)
    ell_n, mu_n, kappa_pm = circ_product(0.0 * phi_c, kappa_m, phi_c, kappa_n)   # main x one notch
    m = kappa_m + 2.0 * kappa_n * np.cos(phi_c)                                  # main x both notches
    kappa_4 = np.abs(m)
    ell_4 = kappa_4 - kappa_m - 2.0 * kappa_n
    mu_4 = np.where(m >= 0.0, 0.0, math.pi)
    glint = (t * prm.k_G * dh / (SQRT_2PI * prm.w_c))[..., None] * marschner.attenuation(
        2, h_c[..., None], np.asarray(eta_s)[..., None], theta_d[..., None], sigma_a)
    tn = t[..., None]
    return (
        (a_m, 0.0 * phi_c, kappa_m),
        (-tn * a_m * np.exp(ell_n)[..., None], mu_n, kappa_pm),
        (-tn * a_m * np.exp(ell_n)[..., None], -mu_n, kappa_pm),
        (np.square(tn) * a_m * np.exp(ell_4)[..., None], mu_4, kappa_4),
        (glint, phi_c, np.full_like(phi_c, kappa_n)),
        (glint, -phi_c, np.full_like(phi_c, kappa_n)),
    )


def trt_inner(prm, tables, theta_d, sigma_a, phi_o, phi_j, kappa_p, eta_s):
    """§5.3 TRT: max(0, sum_k a_k 2pi e^{l_k} I0e(kappa3_k)) over the six lobes."""
    total = 0.0
    for a, mu, kappa in trt_lobes(prm, tables, theta_d, sigma_a, eta_s):
        total = total + circular_lobe_against_srbf(
            a, mu[..., None], kappa[..., None], phi_o[..., None], phi_j[..., None], kappa_p[..., None])
    return np.maximum(total, 0.0)


def r_inner(prm, tables, theta_d, phi_o, phi_j, kappa_p):
    """§5.3 R: N_R = max(0, I(lam') sum_k r_k C^_k(lam', Delta)), Delta = |wrap(phi_o - phi_j)| (§10.9)."""
    lam_p = np.sqrt(2.0 / kappa_p)
    delta = np.abs(wrap(phi_o - phi_j))
    r = tables.r_k(prm.eta, np.abs(theta_d))
    c = tables.c_hat(lam_p, np.broadcast_to(delta, lam_p.shape))
    n_r = np.maximum(circ_integral_kappa(kappa_p) * np.sum(r * c, axis=-1), 0.0)
    return n_r[..., None]


def lobe_inner(lobe, prm, tables, theta_d, phi_o, phi_j, kappa_p, sigma_a, eta_s):
    """§5.3: the lobe's azimuthal factor N_t against the SRBF's circular Gaussian of sharpness kappa_p."""
    if lobe == "R":
        return r_inner(prm, tables, theta_d, phi_o, phi_j, kappa_p)
    if lobe == "TT":
        return tt_inner(prm, tables, theta_d, sigma_a, phi_o, phi_j, kappa_p)
    return trt_inner(prm, tables, theta_d, sigma_a, phi_o, phi_j, kappa_p, eta_s)


def lobe_integrand(lobe, prm, tables, x, theta_o, theta_j, phi_o, phi_j, lam_j, sigma_a, eta_s):
    """§5.4 step 3: f_t(x) = N_t(x) cos^2 x / cos^2 theta_d at the nodes x (..., K), RGB last."""
    theta_d = 0.5 * (theta_o[..., None] - x)
    kappa_p = srbf_azimuthal_kappa(lam_j, np.cos(x), np.cos(theta_j)[..., None])
    inner = lobe_inner(lobe, prm, tables, theta_d, phi_o[..., None], phi_j[..., None], kappa_p, sigma_a,
                       eta_s[..., None])
    return inner * cosine_ratio(x, theta_d)[..., None]


def quadrature_nodes(xa, xb, segments=MAX_SEGMENTS):
    """§5.4 step 2: the uniform nodes of n segments on [x_a, x_b] (9 for n = 8; n = 4 and 2 take every
    2nd, 4th of them)."""
    m = np.arange(segments + 1, dtype=xa.dtype) / segments
    return xa[..., None] + (xb - xa)[..., None] * m


def segment_quadrature(x, n, f, mu3, lam3):
    """§5.4 step 4: linear quadrature on n in {2, 4, 8} uniform segments sharing the nodes x (..., 9);
    f (..., 9, 3); mu3, lam3 (..., 1) or per channel (..., 3)."""
    out = 0.0
    for segs in (2, 4, 8):
        step = MAX_SEGMENTS // segs
        q = linear_quadrature(x[..., None, ::step], np.moveaxis(f[..., ::step, :], -1, -2), mu3, lam3)
        out = out + np.where((n == segs)[..., None], q, 0.0)
    return out


def shade_lobe_srbf(lobe, prm, tables, theta_o, phi_o, theta_j, phi_j, lam_j, sigma_a, cap=MAX_SEGMENTS):
    """§5.4 step 5: S_{j,t} (..., 3) of one lobe under one unit-amplitude SRBF, at most ``cap`` segments."""
    alpha, beta = prm.lobe(lobe)
    log_b, mu3, lam3, wide = longitudinal_product(alpha, beta, theta_o, theta_j, lam_j)
    xa, xb, n = quadrature_window(mu3, lam3, cap)
    x = quadrature_nodes(xa, xb)
    eta_s = marschner.eta_star(prm.eta, prm.ecc, 0.5 * (phi_j + phi_o))
    f = lobe_integrand(lobe, prm, tables, x, theta_o, theta_j, phi_o, phi_j, lam_j, sigma_a, eta_s)
    f = f * srbf_theta_correction(x, theta_j[..., None], lam_j, wide[..., None])[..., None]
    live = (log_b >= LOG_B_MIN) & (xb > xa)
    integral = segment_quadrature(x, n, f, mu3[..., None], np.where(live, lam3, 1.0)[..., None])
    integral = np.maximum(integral, 0.0)                # f >= 0: no round-off sign from the linear segments
    return np.where(live[..., None], prm.s_M * np.exp(log_b)[..., None] / (SQRT_2PI * beta) * integral, 0.0)


def shade_lobe_directional(lobe, prm, tables, theta_o, phi_o, theta_j, phi_j, sigma_a):
    """§5.1 with G_j -> δ: S_t(ω_j, ω_o) cos θ_j = s_M M_t N_t cos θ_j / cos² θ_d (..., 3) of one unit-power
    directional light, N_t the fitted lobes at a point (§5.3 against a circular Gaussian of sharpness
    KAPPA_POINT, over its integral)."""
    alpha, beta = prm.lobe(lobe)
    m = prm.s_M * np.exp(-np.square(theta_j - (2.0 * alpha - theta_o)) / (8.0 * beta * beta)) / (SQRT_2PI * beta)
    x = theta_j[..., None]
    theta_d = 0.5 * (theta_o[..., None] - x)
    kappa_p = np.full_like(x, KAPPA_POINT)
    eta_s = marschner.eta_star(prm.eta, prm.ecc, 0.5 * (phi_j + phi_o))
    inner = lobe_inner(lobe, prm, tables, theta_d, phi_o[..., None], phi_j[..., None], kappa_p, sigma_a,
                       eta_s[..., None])[..., 0, :] / circ_integral_kappa(kappa_p)
    cd = np.maximum(np.cos(theta_d[..., 0]), COS_MIN)
    return (m * np.maximum(np.cos(theta_j), 0.0) / (cd * cd))[..., None] * inner   # float32 cos(pi/2) < 0


def lit_lights(lights, u, v, wo):
    """(index j, theta_j, phi_j, lam_j, amp_j) of each light with c_j > 0 (§5.5: the others add nothing),
    its axis in the hair frame of every shading point, in the points' dtype."""
    dtype = np.result_type(u, v, wo)
    for j, (axis, lam, amp) in enumerate(zip(np.asarray(lights.axes, dtype), np.asarray(lights.lam, dtype),
                                             np.asarray(lights.amp, dtype))):
        if np.any(amp > 0.0):
            yield (j, *hair_frame(np.broadcast_to(axis, wo.shape), u, v), lam, amp)


def node_absorption(prm, dtype):
    """sigma_a as the quadrature nodes take it: (3,), or per shading point (..., 1, 3)."""
    sigma_a = np.asarray(prm.sigma_a, dtype=dtype)
    return sigma_a[..., None, :] if sigma_a.ndim > 1 else sigma_a


def shade(prm, tables, lights, u, v, wo, lobes=LOBES, cap=MAX_SEGMENTS):
    """§5.1: L_ss per lobe, {lobe: (..., 3)}, summed over the SRBF lights (axes, lam, amp) with V_j = 1 and
    at most ``cap`` quadrature segments; a light with lam = 0 is directional and amp its power
    (precompute/directional.py)."""
    dtype = np.result_type(u, v, wo)
    theta_o, phi_o = hair_frame(wo, u, v)
    sigma_a = node_absorption(prm, dtype)
    out = {t: np.zeros(theta_o.shape + (3,), dtype) for t in lobes}
    for _, theta_j, phi_j, lam, amp in lit_lights(lights, u, v, wo):
        for t in lobes:
            out[t] += amp * (shade_lobe_directional(t, prm, tables, theta_o, phi_o, theta_j, phi_j, sigma_a)
                             if lam == 0.0 else
                             shade_lobe_srbf(t, prm, tables, theta_o, phi_o, theta_j, phi_j, lam, sigma_a, cap))
    return out
