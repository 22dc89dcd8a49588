"""Numpy twin of multiple scattering under SRBF lights: dual scattering (global + local), docs/algorithm.md §7.

``shaders/dual_scattering.glsl`` mirrors these functions one to one.  Per light j the view-independent
averages (§7.1-7.2) are taken at theta = |theta_j|; the forward spread (§7.3) comes from the hair count
n_j of the light's opacity map; the global term G_j (§7.4) and the local terms B^d_j, B^s_j (§7.5) are
longitudinal integrals done with the single-scattering quadrature of closed_form, per RGB channel
(their widths and centres are per channel) on shared nodes.  Shapes as in closed_form.
"""
from __future__ import annotations

import collections
import math

import numpy as np

from . import closed_form as cf
from .gaussians import circ_integral_kappa, wrap
from .params import LOBES

# §7.1: P^f_k = int_0^pi phi |cos(phi/2)|^k dphi and P^b_k = int_0^pi (pi - phi) |cos(phi/2)|^k dphi
P_F = np.array([4.934802, 2.283185, 1.467401, 1.077679, 0.850551, 0.702143, 0.597681])
P_B = np.array([4.934802, 4.000000, 3.467401, 3.111111, 2.850551, 2.648889, 2.486570])
ENERGY_MAX = 0.99          # §7.2 guard: a_f + a_b <= 0.99
WEIGHT_MIN = 1e-6          # §7.2 guard: below this the weighted means fall back to plain means
A_F_MIN = 1e-8             # §7.3: a_f clamped away from 0
LOG_T_MIN = -80.0          # T_f below e^-80 is 0 for the image: clamp the exponent (no underflow)
N_SMALL = 1e-3             # below this expected count, the n -> 0 series of §7.3
KAPPA_MIN = 1e-30          # a uniform lobe (kappa = 0) has an infinite width
V_SKIP = 1e-3              # §5.5: no single scattering from a light with V_j below this
WEIGHT_REL = 1e-3          # channels weighing less than this share of the largest skip the MS integrals
MS_SKIP = 1e-3             # local or forward-scattered terms weighing less than this are not evaluated (0)
MS_OBJECT_SKIP = 0.003     # an object's MS pass is skipped below this ms_weight: half the largest weight whose
                           # MS stayed under 1 % of the single scattering (bench/results/ms_skip.md)
TT_AZIMUTH_WIDTH = 0.4     # TT's azimuthal width about phi = pi (radians), for its share of the visibility
TT_COS2_MIN = 1e-4
V_FLOOR = 1e-30
SHARED_WINDOW = 4.0        # channels share quadrature nodes while their union is at most this x the widest


DualAverages = collections.namedtuple("DualAverages", "a_f a_b beta_f2 A_b Delta_b sigma_b")


def lobe_width(kappa):
    """lam = sqrt(2 / kappa) of a circular lobe; kappa = 0 (uniform) -> an infinite width."""
    return np.sqrt(2.0 / np.maximum(kappa, KAPPA_MIN))


def circular_lobes(lobe, prm, tables, theta_d, sigma_a):
    """TT (one) or TRT (six, signed) circular Gaussians (a (..., 3), mu, kappa) of §5.2, eta* = eta."""
    if lobe == "TT":
        a, kappa = cf.tt_lobe(prm, tables, theta_d, sigma_a)
        return ((a, math.pi, kappa),)
    eta = np.full_like(theta_d, prm.eta)
    return tuple((a, np.asarray(mu)[..., None], np.asarray(kappa)[..., None])
                 for a, mu, kappa in cf.trt_lobes(prm, tables, theta_d, sigma_a, eta))


def lobe_attenuations(lobe, prm, tables, theta, sigma_a):
    """§7.1: forward and backward attenuations (a_f,t, a_b,t), each (..., 3), at theta_d = theta."""
    if lobe == "R":
        r = tables.r_k(prm.eta, np.abs(theta))
        a_f, a_b = (2.0 / math.pi) * (r @ P_F.astype(r.dtype)), (2.0 / math.pi) * (r @ P_B.astype(r.dtype))
        return np.repeat(a_f[..., None], 3, -1), np.repeat(a_b[..., None], 3, -1)
    a_f = a_b = 0.0
    for a, mu, kappa in circular_lobes(lobe, prm, tables, theta, sigma_a):
        energy = a * circ_integral_kappa(kappa)
        forward = tables.phi_f(np.abs(wrap(np.asarray(mu, energy.dtype))), lobe_width(kappa))
        a_f, a_b = a_f + energy * forward, a_b + energy * (1.0 - forward)
    return np.maximum(a_f, 0.0), np.maximum(a_b, 0.0)


def weighted_mean(weights, values):
    """sum_t w_t x_t / sum_t w_t, the plain mean of x_t where sum_t w_t < WEIGHT_MIN (§7.2 guard)."""
    total = sum(weights)
    mean = sum(w * x for w, x in zip(weights, values)) / np.maximum(total, WEIGHT_MIN)
    return np.where(total < WEIGHT_MIN, sum(values) / len(values), mean)


def dual_averages(att, prm):
    """§7.2 (Eq. 29): total a_f, a_b (guarded), beta_f^2 and the backscatter A_b, Delta_b, sigma_b."""
    a_f_t = [att[t][0] for t in LOBES]
    a_b_t = [att[t][1] for t in LOBES]
    a_f, a_b = sum(a_f_t), sum(a_b_t)
    scale = np.where(a_f + a_b > ENERGY_MAX, ENERGY_MAX / np.maximum(a_f + a_b, ENERGY_MAX), 1.0)
    a_f, a_b = a_f * scale, a_b * scale
    alphas = [prm.lobe(t)[0] for t in LOBES]
    beta2s = [prm.lobe(t)[1] ** 2 for t in LOBES]
    alpha_f, alpha_b = weighted_mean(a_f_t, alphas), weighted_mean(a_b_t, alphas)
    beta_f2, beta_b2 = weighted_mean(a_f_t, beta2s), weighted_mean(a_b_t, beta2s)
    one_m = (1.0 - a_f) * (1.0 + a_f)                                   # 1 - a_f^2
    a_f2, a_b2 = np.square(a_f), np.square(a_b)
    A_b = a_b * a_f2 / one_m + a_b * a_b2 * a_f2 / one_m ** 3
    Delta_b = (alpha_b * (1.0 - 2.0 * a_b2 / np.square(one_m))
               + alpha_f * (2.0 * np.square(one_m) + 4.0 * a_f2 * a_b2) / one_m ** 3)
    b = np.maximum(a_b, WEIGHT_MIN)                                     # a_b -> 0: the a_b-linear limit
    beta_f, beta_b = np.sqrt(beta_f2), np.sqrt(beta_b2)
    sigma_b = ((1.0 + 0.7 * a_f2) * (b * np.sqrt(2.0 * beta_f2 + beta_b2) + b ** 3 * np.sqrt(2.0 * beta_f2 + 3.0 * beta_b2))
               / (b + b ** 3 * (2.0 * beta_f + 3.0 * beta_b)))
    return DualAverages(a_f, a_b, beta_f2, A_b, Delta_b, np.minimum(sigma_b, 1.0))


def forward_scattering(avg, count, d_f):
    """§7.3 for a Poisson number N of strands met, mean n (the maps' expected count): T_f = d_f E[a_f^N |
    N >= 1] = d_f e^-n (e^(n a_f) - 1) / (1 - e^-n) and sigma_f^2 = E[N | N >= 1] beta_f^2, n / (1 - e^-n).

    [PROP] The light that reaches the point scattered has met at least one strand, so n -> 0 gives one
    strand (d_f a_f, beta_f^2), not none; a_f^n with a fractional n would pass dark hair's forward light
    almost unattenuated (measured: MS/SS 0.14 instead of 0.02 at sigma_a = 5 on the demo groom).  For
    n >> 1 this is e^(-n (1 - a_f)), the Poisson average of a_f^N."""
    n = np.asarray(count, dtype=np.result_type(avg.a_f, np.float32))[..., None]
    met = -np.expm1(-n)                                                  # P(N >= 1) = 1 - e^-n
    small = n < N_SMALL
    hits = np.where(small, 1.0 + 0.5 * n, n / np.where(small, 1.0, met))  # E[N | N >= 1]
    a_f = np.maximum(avg.a_f, A_F_MIN)
    x = n * a_f
    log_expm1 = np.where(x > 20.0, x, np.log(np.maximum(np.expm1(np.minimum(x, 20.0)), 1e-37)))
    log_t = np.maximum(-n + log_expm1 - np.log(np.where(small, 1.0, met)), LOG_T_MIN)
    t_small = a_f * (1.0 + 0.5 * n * (a_f - 1.0))                       # series of E[a_f^N | N >= 1] at n -> 0
    return d_f * np.where(small, t_small, np.exp(log_t)), hits * avg.beta_f2


def global_lobe(lobe, prm, tables, theta_c, sigma_a, phi_o, phi_j):
    """§7.4 [PROP] lobe t's azimuthal representation for one light, taken at the integration window's
    centre theta_d (the nodes then change only lambda'; measured: no change of the G error, 8.1 % in
    both cases, against per-node lobes): R: sum_k r_k B_k(Delta_j), (..., 1); TT, TRT: per circular
    lobe (a I(kappa) / pi, lam^2, Delta = |wrap(phi_o - mu - phi_j)|)."""
    if lobe == "R":
        r = tables.r_k(prm.eta, np.abs(theta_c))
        return np.sum(r * tables.b_k(phi_o - phi_j), axis=-1)[..., None]
    return tuple((a / math.pi * circ_integral_kappa(kappa), np.square(lobe_width(kappa)),
                  np.abs(wrap(phi_o[..., None] - mu - phi_j[..., None])))
                 for a, mu, kappa in circular_lobes(lobe, prm, tables, theta_c, sigma_a))


def global_inner(lobe, tables, g, kappa_p):
    """§7.4: N^G_t against the SRBF at the nodes (..., K, 3): I(lam') times R's B_k sum, or for circular
    lobes (a/pi) I(lam) I(lam') Psi(sqrt(lam^2 + lam'^2), Delta), summed and clamped >= 0."""
    i_p = circ_integral_kappa(kappa_p)[..., None]
    if lobe == "R":
        return i_p * g[..., None, :]
    lam_p2 = (2.0 / kappa_p)[..., None]
    total = sum(w[..., None, :] * tables.psi(np.sqrt(lam2[..., None, :] + lam_p2), delta[..., None, :])
                for w, lam2, delta in g)
    return np.maximum(total * i_p, 0.0)


def window_integral(inner, theta_c, xa, xb, n, log_b, mu3, lam3, wide, beta, theta_o, theta_j, lam_j):
    """The quadrature of ``smooth_lobe_srbf`` on the window [xa, xb] with n segments, every channel
    against its own Gaussian product; inner set up at theta_c."""
    x = cf.quadrature_nodes(xa, xb)
    theta_d = 0.5 * (theta_o[..., None] - x)
    kappa_p = cf.srbf_azimuthal_kappa(lam_j, np.cos(x), np.cos(theta_j)[..., None])
    f = inner(theta_c)(kappa_p) * (cf.cosine_ratio(x, theta_d)
                                   * cf.srbf_theta_correction(x, theta_j[..., None], lam_j, np.asarray(wide)))[..., None]
    f = np.broadcast_to(f, f.shape[:-1] + (3,))
    live = (log_b >= cf.LOG_B_MIN) & (xb > xa)[..., None]
    q = cf.segment_quadrature(x, n, f, mu3, np.where(live, lam3, 1.0))
    return np.where(live, np.exp(log_b) / (cf.SQRT_2PI * beta) * np.maximum(q, 0.0), 0.0)   # f >= 0: no round-off sign


def smooth_lobe_srbf(inner, alpha, beta, theta_o, theta_j, lam_j, weight):
    """§7.4-7.5 outer integral of a smooth lobe: int g(theta_i; 2 alpha - theta_o, 2 sqrt2 beta) g^c(theta_i;
    theta_j, lam_j) f(theta_i) dtheta_i / (sqrt(2 pi) beta) per channel, alpha and beta (..., 3).

    f = inner(theta_c)(kappa') cos^2 x / cos^2 theta_d, inner(theta_c) set up once at the window's centre
    theta_c = (theta_o - mean mu3) / 2.  One node set covers the channels' windows (the §5.4 segment rule
    at the widest channel), each channel integrated against its own Gaussian product; where the windows
    are too far apart to share nodes (their union wider than 4x the widest; the stress sweep found
    shared nodes giving 1e13 there), each channel is integrated on its own window and centre.  Channels
    whose ``weight`` (what multiplies the result) is below WEIGHT_REL of the largest are left out (0)."""
    log_b, mu3, lam3, wide = cf.longitudinal_product(alpha, beta, theta_o[..., None], theta_j[..., None], lam_j)
    lo, hi, n = cf.quadrature_window(mu3, lam3)
    kept = weight > WEIGHT_REL * np.max(weight, axis=-1, keepdims=True)
    log_b = np.where(kept, log_b, -np.inf)
    lo, hi = np.where(kept, lo, np.max(hi, axis=-1, keepdims=True)), np.where(kept, hi, np.min(lo, axis=-1, keepdims=True))
    xa, xb = np.min(lo, axis=-1), np.max(hi, axis=-1)
    args = (log_b, mu3, lam3, wide, beta, theta_o, theta_j, lam_j)
    joint = window_integral(inner, 0.5 * (theta_o - np.sum(mu3, axis=-1) / 3.0), xa, xb, np.max(n, axis=-1), *args)
    shared = (xb - xa) <= SHARED_WINDOW * np.max(np.maximum(hi - lo, 0.0), axis=-1)
    if np.all(shared):
        return joint
    own = np.stack([window_integral(inner, 0.5 * (theta_o - mu3[..., c]), lo[..., c], hi[..., c], n[..., c],
                                    *args)[..., c] for c in range(3)], axis=-1)
    return np.where(shared[..., None], joint, own)


def global_term(prm, tables, theta_o, phi_o, theta_j, phi_j, lam_j, sigma_a, sigma_f2, t_f):
    """§7.4: G_j = s_M sum_t of the lobes widened to sqrt(beta_t^2 + sigma_f^2), (..., 3); t_f (the
    forward transmittance that multiplies it) leaves out the channels where it is negligible."""
    total = 0.0
    for lobe in LOBES:
        alpha, beta = prm.lobe(lobe)

        def inner(theta_c, lobe=lobe):
            g = global_lobe(lobe, prm, tables, theta_c, sigma_a, phi_o, phi_j)
            return lambda kappa_p: global_inner(lobe, tables, g, kappa_p)
        total = total + smooth_lobe_srbf(inner, np.full_like(sigma_f2, alpha), np.sqrt(beta * beta + sigma_f2),
                                         theta_o, theta_j, lam_j, t_f)
    return prm.s_M * total


def backscatter_term(avg, theta_o, theta_j, lam_j, spread2):
    """§7.5: B_j = int 2 A_b g_n(theta_h - Delta_b; sqrt(sigma_b^2 + spread^2)) / (pi cos^2 theta_d) G_j cos^2
    theta_i dw_i, azimuth-independent: the phi_i integral is I(lam'); spread2 = 0 gives B^d, sigma_f^2 B^s."""
    def inner(theta_c):
        return lambda kappa_p: circ_integral_kappa(kappa_p)[..., None]
    width = np.sqrt(np.square(avg.sigma_b) + spread2)
    return 2.0 * avg.A_b / math.pi * smooth_lobe_srbf(inner, avg.Delta_b, width, theta_o, theta_j, lam_j, avg.A_b)


def dual_light(prm, tables, theta_o, phi_o, theta_j, phi_j, lam_j, sigma_a, visibility, count, direct):
    """§7.6 multiple scattering of one unit SRBF, (..., 3): direct d_b B^d + (T'_f - V) d_f [G + pi d_b B^s],
    with T'_f - V = (1 - V) T_f; ``direct`` is V, or 1 when shadows are off.  sigma_a (3,) or (..., 3).
    A term whose weight (direct d_b max A_b, or (1 - V) d_f max T_f) is below MS_SKIP is 0: the shader
    skips it, so a fully lit strand or dark hair costs no global term."""
    att = {t: lobe_attenuations(t, prm, tables, theta_j, sigma_a) for t in LOBES}
    avg = dual_averages(att, prm)
    t_f, sigma_f2 = forward_scattering(avg, count, prm.d_f)
    local = np.asarray(direct)[..., None] * prm.d_b * backscatter_term(avg, theta_o, theta_j, lam_j, 0.0)
    scattered = (global_term(prm, tables, theta_o, phi_o, theta_j, phi_j, lam_j, sigma_a, sigma_f2, t_f)
                 + math.pi * prm.d_b * backscatter_term(avg, theta_o, theta_j, lam_j, sigma_f2))
    carried = (1.0 - np.asarray(visibility))[..., None] * prm.d_f * t_f
    local_weight = np.asarray(direct) * prm.d_b * np.max(avg.A_b, axis=-1)
    return (np.where(local_weight[..., None] > MS_SKIP, local, 0.0)
            + np.where(np.max(carried, axis=-1, keepdims=True) > MS_SKIP, carried * scattered, 0.0))


def ms_weight(prm, tables, n_theta=33):
    """The largest weight multiple scattering can have for this hair: max over theta and channels of
    d_f a_f (what the global term carries) and d_b A_b (the local term).  Below MS_OBJECT_SKIP the
    object's MS pass is not run (bench/bench_ms_skip.py measures the MS/SS ratio it leaves out)."""
    theta = np.linspace(-0.5 * math.pi, 0.5 * math.pi, n_theta)
    avg = dual_averages({t: lobe_attenuations(t, prm, tables, theta, prm.sigma()) for t in LOBES}, prm)
    return float(max(np.max(prm.d_f * avg.a_f), np.max(prm.d_b * avg.A_b)))


def tt_visibility(prm, theta_j, lam_j, v_light, v_behind):
    """TT's share of a light's visibility (docs/shadows.md): TT takes its light from behind the strand,
    along -wo, where the hair behind the visible strands and the meshes behind the hair block it
    (v_behind); the product of the light's and TT's Gaussians in (theta, phi) lies a fraction f of the
    way from the light's axis (visibility v_light) to there, and the visibility is interpolated
    geometrically."""
    light_var = 0.5 * lam_j * lam_j
    light_var_phi = light_var / np.maximum(np.square(np.cos(theta_j)), TT_COS2_MIN)
    f = (light_var / (light_var + 4.0 * prm.beta_TT ** 2)
         * light_var_phi / (light_var_phi + TT_AZIMUTH_WIDTH ** 2))
    return np.maximum(v_light, V_FLOOR) ** (1.0 - f) * np.maximum(v_behind, V_FLOOR) ** f


def shade(prm, tables, lights, u, v, wo, visibility, count, lobes=LOBES, multiple=True, shadows=True,
          cap=cf.MAX_SEGMENTS, hair=None, mesh=None, behind=None):
    """§7.6: {lobe: V_j-shadowed single scattering, 'MS': multiple scattering} (..., 3) summed over the
    lights; visibility (of hair and meshes) and count (..., N) per point and light come from the opacity
    maps, ``hair`` and ``mesh`` (default: visibility and 1) are the hair's and the meshes' visibilities:
    the meshes' scales all the multiple scattering of the light (docs/shadows.md); ``behind`` (...) is
    the view ray's transmittance behind the visible strands, which TT's share leans towards
    (tt_visibility).  shadows=False sets V_j = 1 in the direct terms (single scattering and B^d) only;
    a light with V_j < V_SKIP adds no single scattering (§5.5).  ``cap`` limits the single-scattering quadrature segments (the quality
    setting); multiple scattering keeps its full rule."""
    dtype = np.result_type(u, v, wo)
    theta_o, phi_o = cf.hair_frame(wo, u, v)
    sigma_a = np.asarray(prm.sigma_a, dtype=dtype)
    sigma_nodes = cf.node_absorption(prm, dtype)
    visibility = np.asarray(visibility, dtype)
    count = np.asarray(count, dtype)
    hair = visibility if hair is None else np.asarray(hair, dtype)
    mesh = np.ones_like(visibility) if mesh is None else np.asarray(mesh, dtype)
    out = {t: np.zeros(theta_o.shape + (3,), dtype) for t in tuple(lobes) + ("MS",)}
    for j, theta_j, phi_j, lam, amp in cf.lit_lights(lights, u, v, wo):
        vis = visibility[..., j]
        direct = vis if shadows else np.ones_like(vis)
        lit = np.where(direct >= V_SKIP, direct, 0.0)[..., None]
        for t in lobes:
            s = cf.shade_lobe_srbf(t, prm, tables, theta_o, phi_o, theta_j, phi_j, lam, sigma_nodes, cap)
            share = lit
            if t == "TT" and shadows and behind is not None:
                share = np.where(lit > 0.0, tt_visibility(prm, theta_j, lam, direct, behind)[..., None], 0.0)
            out[t] += amp * share * s
        if multiple:
            m = mesh[..., j]
            out["MS"] += amp * m[..., None] * dual_light(prm, tables, theta_o, phi_o, theta_j, phi_j, lam,
                                                         sigma_a, hair[..., j], count[..., j],
                                                         direct / np.maximum(m, 1e-30))
    return out
