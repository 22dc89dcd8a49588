"""Float64 brute-force ground truth of single scattering (docs/validation.md §3.2, docs/algorithm.md §4.1-4.2, §5.1).

L_o(ωo) = ∫ G(ωi; ξ, λ) S_t(ωi, ωo) cos θi dωi with dωi = cos θi dθi dφi in the fibre frame and S_t the exact
model of ``marschner`` (no circular-Gaussian or table substitutes).  G separates exactly (§4.2):
G = g^c(θi; θj, λ) · exp(-4 cos θi cos θj sin²((φi - φj)/2) / λ²).

- θi: composite Gauss-Legendre, panels split at the lobe centre 2α_t - θo, at the SRBF latitude θj and at the
  model's kinks in θd (TIR onset η'' = 1, TRT caustic switches), on the window where G and M_t exceed e^-36.
- φi, method 'h' (default): the defining h-integral ∫ N_p(φ) f(φ) dφ = ½∫ A_p(h) f(φ(p, h)) dh with h = sin γ and
  composite Gauss-Legendre in γ (smooth integrand, no caustic singularities; a sine map removes the square-root
  edge of p-wave TIR); for TRT the caustic notch multiplies
  the h-integrand and the two glints are integrated on a periodic trapezoid in φ (§2.7).
- φi, method 'phi': periodic trapezoid in φi of the pointwise root-sum N_t; the only exact route for eccentric
  fibres (TRT with a != 1, where η* follows φh = (φi + φo)/2), and an independent check of 'h' otherwise.
Resolutions double until the relative change is below ``tol``.
"""
from __future__ import annotations

import functools
import math

import numpy as np

from . import marschner
from .envmap import REC709_LUMA
from .gaussians import legendre_rule, wrap
from .params import LOBES
from .srbf import srbf_integral

HALF_PI = 0.5 * math.pi
TWO_PI = 2.0 * math.pi
CUT_LOG = 36.0            # G and M_t below e^-36 of their peaks are dropped from the θ window
THETA_ORDER = 8           # Gauss-Legendre points per θ panel at level 0
GAMMA_ORDER = 8           # Gauss-Legendre points per γ panel
MAX_LEVEL = 4             # at most 2^4 times the level-0 resolution
ZERO_FLOOR = 1e-10        # results below this fraction of ∫G count as zero in the convergence test
LIGHT_CHUNK = 1 << 17     # shading points x lights per scattering call in directional_reference
METHODS = ("h", "phi")
TIR_GRADING = 0.2 * np.array([0.0, -1.0, 1.0, -0.25, 0.25, -1 / 16, 1 / 16, -1 / 64, 1 / 64])  # graded
LAM_AZ_MAX = 4.0          # azimuthal widths above this resolve like 4 (128 φ nodes at level 0)
F_MIN = 1e-20             # h-integrand nodes whose SRBF factor is below this are skipped


class GroundTruthError(ValueError):
    """Bad input to the ground-truth integrators."""


def composite_gauss_legendre(breaks, order):
    """Composite Gauss-Legendre rule (x, w) with `order` points on each panel between sorted `breaks`."""
    t, wt = legendre_rule(order)
    a, b = breaks[..., :-1, None], breaks[..., 1:, None]
    shape = breaks.shape[:-1] + (-1,)
    return (0.5 * (a + b) + 0.5 * (b - a) * t).reshape(shape), (0.5 * (b - a) * wt).reshape(shape)


def periodic_trapezoid(centre, n):
    """Periodic trapezoid rule (x, w) with n nodes on a full circle, one node at `centre`."""
    return centre + TWO_PI * np.arange(n) / n - TWO_PI * (np.arange(n) >= n // 2), np.full(n, TWO_PI / n)


@functools.lru_cache(maxsize=64)
def trt_switch_eta_p(prm):
    """TRT Bravais indices η' where the model of §2.7 has kinks: 2, 2 + Δη*, and where Δh reaches Δh_M."""
    lo, hi = 1.0 + 1e-9, 2.0
    if marschner.caustic(np.array(lo), prm)[2] >= prm.dh_M:
        return 2.0, 2.0 + prm.d_eta_star
    for _ in range(60):                            # bisection on Δh(η') < Δh_M
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if marschner.caustic(np.array(mid), prm)[2] < prm.dh_M else (lo, mid)
    return 2.0, 2.0 + prm.d_eta_star, hi


def theta_i_of_eta_p(eta, eta_p, theta_o):
    """θi = θo ∓ 2θd where the Bravais index η'(θd) (§2.3) equals eta_p >= eta (empty otherwise)."""
    if eta_p < eta:
        return np.zeros(0)
    theta_d = math.asin(math.sqrt((eta_p * eta_p - eta * eta) / (eta_p * eta_p - 1.0)))
    return np.array([theta_o - 2.0 * theta_d, theta_o + 2.0 * theta_d])


def theta_kinks(prm, lobe, theta_o):
    """θi panel ends at the kinks of N_t in θd: the TRT switches of §2.7, and geometrically graded panels
    around the onset of p-wave TIR, η'' = 1 (§2.3), where N_t has a fractional-power edge."""
    tir = math.acos(1.0 / math.sqrt(prm.eta * prm.eta + 1.0))
    kinks = [(np.array([theta_o - 2.0 * tir, theta_o + 2.0 * tir])[:, None] + TIR_GRADING).ravel()]
    if lobe == "TRT" and prm.ecc == 1.0:
        kinks += [theta_i_of_eta_p(prm.eta, e, theta_o) for e in trt_switch_eta_p(prm)]
    return np.concatenate(kinks)


def theta_breaks(theta_o, theta_j, lam, alpha, beta, kinks=()):
    """θi panel ends (§3.2): window where G and M_t exceed e^-36, split at θj, 2α - θo, steps of their widths
    and the model's kinks."""
    centre = 2.0 * alpha - theta_o
    r_g = 2.0 * math.asin(min(1.0, 0.5 * math.sqrt(CUT_LOG) * lam))   # 4 sin²(r/2)/λ² = 36
    r_m = math.sqrt(8.0 * CUT_LOG) * beta                             # (θi - c)²/(8β²) = 36
    lo = max(-HALF_PI, theta_j - r_g, centre - r_m)
    hi = min(HALF_PI, theta_j + r_g, centre + r_m)
    if hi <= lo:
        return np.array([])
    steps = np.array([0.0, -1.0, 1.0, -2.5, 2.5])
    inner = np.concatenate([theta_j + lam * steps, centre + 2.0 * beta * steps, kinks])
    b = np.unique(np.clip(np.concatenate([[lo, hi], inner]), lo, hi))
    return b[np.concatenate([[True], np.diff(b) > 1e-12 * (hi - lo)])]


def theta_rule(theta_o, theta_j, lam, alpha, beta, order, kinks=()):
    """The θi nodes and weights of one case (empty when the window is empty)."""
    b = theta_breaks(theta_o, theta_j, lam, alpha, beta, kinks)
    return composite_gauss_legendre(b, order) if b.size > 1 else (np.zeros(0), np.zeros(0))


def srbf_theta(theta, theta_j, lam):
    """§4.2 latitude factor g^c(θ; θj, λ) = exp(-4 sin²((θ - θj)/2)/λ²)."""
    return np.exp(-4.0 * np.sin(0.5 * (theta - theta_j)) ** 2 / (lam * lam))


def srbf_phi(phi, phi_j, cc):
    """§4.2 azimuth factor exp(-4 cc sin²((φ - φj)/2)), cc = cos θ cos θj / λ² (no clamp: exact)."""
    return np.exp(-4.0 * cc * np.sin(0.5 * (phi - phi_j)) ** 2)


def azimuthal_width(lam, theta_j, x):
    """The SRBF's narrowest azimuthal width over the θ nodes x, λ' = λ / sqrt(cos θi cos θj) (§4.2), at
    most LAM_AZ_MAX: near the tangent pole λ' grows without bound and the azimuth needs few nodes."""
    cc = float(np.max(np.cos(x), initial=0.0)) * math.cos(theta_j)
    return lam / math.sqrt(max(cc, (lam / LAM_AZ_MAX) ** 2))


def resolution(lam_az, level):
    """(θ order, γ panels, φ nodes) of a level: level 0 resolves an azimuthal width lam_az (λ' >= λ)."""
    panels = max(16, math.ceil(4.0 / lam_az))
    n_phi = 1 << max(7, math.ceil(math.log2(12.0 / lam_az)))
    return THETA_ORDER << level, panels << level, n_phi << level


# ---------------------------------------------------------------- inner azimuthal integrals (§5.1)

def gamma_rule(eta_pp, n_panels):
    """γi nodes and weights (K, n) per θ node: composite Gauss-Legendre in s ∈ [-1, 1] with n_panels panels.

    External p-wave TIR (sin γ >= η'', §2.4) puts a square-root edge at γ* = asin(min(η'', 1)); the map
    γ = γ* sin(πs/2s*) for |s| <= s* = γ*/(π/2), linear beyond, makes the integrand smooth in s.
    """
    g_star = np.arcsin(np.minimum(eta_pp, 1.0))
    s_star = g_star / HALF_PI
    uniform = np.broadcast_to(np.linspace(-1.0, 1.0, n_panels + 1), (g_star.shape[0], n_panels + 1))
    s, ws = composite_gauss_legendre(np.sort(np.concatenate([uniform, -s_star, s_star], axis=1)), GAMMA_ORDER)
    inside = np.abs(s) <= s_star
    psi = HALF_PI * np.clip(s / s_star, -1.0, 1.0)
    gamma = np.where(inside, g_star * np.sin(psi), np.sign(s) * (g_star + (np.abs(s) - s_star) * HALF_PI))
    return gamma, ws * np.where(inside, HALF_PI * HALF_PI * np.cos(psi), HALF_PI)


def _trt_notch_and_glint(theta_d, prm):
    """§2.7 with η (a = 1): caustic φc, fade t and glint amplitude t k_G A_2(h_c) Δh per θ node."""
    eta_p = marschner.bravais(prm.eta, theta_d)[0]
    h_c, phi_c, dh, t = marschner.caustic(eta_p, prm)
    amp = (t * prm.k_G * dh)[:, None] * marschner.attenuation(2, h_c[:, None], prm.eta, theta_d[:, None],
                                                               prm.sigma())
    return phi_c[:, None], t[:, None], amp


def _gauss_unit(x, w):
    return np.exp(-0.5 * (x / w) ** 2) / (math.sqrt(TWO_PI) * w)


def inner_h(p, prm, theta_d, f, n_panels, n_phi):
    """∫ N_p(φ) f(φ) dφ = ½∫ A_p(sin γ) f(φ(p, sin γ)) cos γ dγ (§2.5), plus the TRT notch and glints (§2.7).

    theta_d (K,); f(φ) maps wrapped φ of shape (K, n) or (1, n) to (K, n); returns (K, 3).
    """
    eta_p, eta_pp = (e[:, None] for e in marschner.bravais(prm.eta, theta_d))
    gamma, wg = gamma_rule(eta_pp, n_panels)
    h = np.sin(gamma)
    phi = wrap(marschner.phi_of_h(p, h, eta_p))
    weight = (0.5 * wg * np.cos(gamma)) * f(phi)
    if p == 2:
        phi_c, t, amp = _trt_notch_and_glint(theta_d, prm)
        notch = (1.0 - t * np.exp(-0.5 * ((phi - phi_c) / prm.w_c) ** 2)) \
            * (1.0 - t * np.exp(-0.5 * ((phi + phi_c) / prm.w_c) ** 2))
        weight = weight * notch
    live = np.abs(weight) > F_MIN * wg                  # A_p only where f matters (narrow SRBFs)
    row = np.broadcast_to(np.arange(theta_d.size)[:, None], h.shape)[live]
    a = marschner.attenuation(p, h[live][:, None], prm.eta, theta_d[row][:, None], prm.sigma())
    part = weight[live][:, None] * a
    total = np.stack([np.bincount(row, part[:, c], minlength=theta_d.size) for c in range(3)], axis=1)
    if p == 2:
        x, wx = periodic_trapezoid(0.0, n_phi)
        glint = (_gauss_unit(x - phi_c, prm.w_c) + _gauss_unit(x + phi_c, prm.w_c)) * f(x[None, :])
        total = total + amp * (glint @ wx)[:, None]
    return total


def inner_phi(lobe, prm, theta_d, phi_o, phi_j, cc, n_phi):
    """∫ N_t(θd, φo - φi; φh) G_φ(φi) dφi by the periodic trapezoid in φi of the pointwise N_t (§5.1)."""
    phi_i, w = periodic_trapezoid(phi_j, n_phi)
    g = srbf_phi(phi_i, phi_j, cc[:, None]) * w
    n = marschner.n_lobe(lobe, theta_d[:, None], wrap(phi_o - phi_i), prm, 0.5 * (phi_i + phi_o))
    return np.einsum("kn,knc->kc", g, n)


# ---------------------------------------------------------------- the SRBF integral (§5.1, docs/validation.md §3.2)

def _lobe_srbf(prm, lobe, angles, lam, level, method):
    """L_o of one lobe at one resolution level, (3,)."""
    theta_o, phi_o, theta_j, phi_j = angles
    alpha, beta = prm.lobe(lobe)
    order = THETA_ORDER << level
    x, w = theta_rule(theta_o, theta_j, lam, alpha, beta, order, theta_kinks(prm, lobe, theta_o))
    if x.size == 0:
        return np.zeros(3)
    _, n_panels, n_phi = resolution(azimuthal_width(lam, theta_j, x), level)
    theta_d = 0.5 * (theta_o - x)
    cc = np.cos(x) * math.cos(theta_j) / (lam * lam)
    if method == "h":
        def f(phi):                                  # G_φ at φi = φo - φ
            return srbf_phi(phi_o - phi, phi_j, cc[:, None])
        inner = inner_h(marschner.MODES[lobe], prm, theta_d, f, n_panels, n_phi)
    else:
        inner = inner_phi(lobe, prm, theta_d, phi_o, phi_j, cc, n_phi)
    outer = (w * prm.s_M * marschner.cosine_ratio(x, theta_d)
             * marschner.longitudinal(0.5 * (x + theta_o), alpha, beta) * srbf_theta(x, theta_j, lam))
    return outer @ inner


def _unit(name, x):
    x = np.asarray(x, dtype=np.float64)
    if x.shape != (3,) or not np.all(np.isfinite(x)) or abs(np.linalg.norm(x) - 1.0) > 1e-6:
        raise GroundTruthError(f"{name} must be a finite unit 3-vector, got {x!r}: normalise it")
    return x


def _check_lobes(lobe):
    lobes = LOBES if lobe is None else (lobe,)
    for t in lobes:
        if t not in LOBES:
            raise GroundTruthError(f"unknown lobe {t!r}: use one of {LOBES} or None for their sum")
    return lobes


def _pick_method(prm, lobe, method):
    eccentric = lobe == "TRT" and prm.ecc != 1.0
    if method is None:
        return "phi" if eccentric else "h"
    if method not in METHODS:
        raise GroundTruthError(f"unknown method {method!r}: use 'h', 'phi' or None")
    if method == "h" and eccentric:
        raise GroundTruthError("method 'h' needs ecc = 1 for TRT (eta* follows phi_h): use method='phi'")
    return method


def srbf_reference(prm, xi, lam, u, v, wo, lobe, tol=1e-6, method=None, min_level=0, return_info=False):
    """L_o(ωo) = ∫ G(ωi; ξ, λ) S_t(ωi, ωo) cos θi dωi, (3,) RGB, unit amplitude (docs/validation.md §3.2).

    lobe: 'R', 'TT', 'TRT' or None (their sum, each converged on its own).  Resolutions double from
    `min_level` until the relative change is < tol (at most level MAX_LEVEL).  With return_info, also
    returns {lobe: {level, rel_change, converged, method, n_theta, n_gamma, n_phi}}.
    """
    xi, u, v, wo = (_unit(n, a) for n, a in (("xi", xi), ("u", u), ("v", v), ("wo", wo)))
    lam = float(lam)
    if not (math.isfinite(lam) and lam > 0.0):
        raise GroundTruthError(f"lam must be finite and > 0, got {lam!r}")
    if abs(float(u @ v)) > 1e-6:
        raise GroundTruthError("v must be perpendicular to u: orthogonalise the frame")
    theta_o, phi_o = marschner.hair_angles(wo, u, v)
    theta_j, phi_j = marschner.hair_angles(xi, u, v)
    angles = (float(theta_o), float(phi_o), float(theta_j), float(phi_j))
    floor = ZERO_FLOOR * float(srbf_integral(lam))
    total, info = np.zeros(3), {}
    for t in _check_lobes(lobe):
        m = _pick_method(prm, t, method)
        prev = _lobe_srbf(prm, t, angles, lam, min_level, m)
        for level in range(min_level + 1, max(MAX_LEVEL, min_level + 1) + 1):
            cur = _lobe_srbf(prm, t, angles, lam, level, m)
            rel = float(np.max(np.abs(cur - prev)) / (np.max(np.abs(cur)) + floor))
            prev = cur
            if rel < tol:
                break
        x = theta_rule(angles[0], angles[2], lam, *prm.lobe(t), THETA_ORDER << level,
                       theta_kinks(prm, t, angles[0]))[0]
        _, n_panels, n_phi = resolution(azimuthal_width(lam, angles[2], x), level)
        info[t] = dict(level=level, rel_change=rel, converged=rel < tol, method=m, n_theta=x.size,
                       n_gamma=n_panels * GAMMA_ORDER, n_phi=n_phi)
        total = total + cur
    return (total, info) if return_info else total


def srbf_reference_batch(prm, xi, lam, u, v, wo, lobe, tol=1e-6, method=None):
    """srbf_reference over broadcast cases: xi, u, v, wo (..., 3), lam (...) -> (..., 3)."""
    xi, u, v, wo = (np.asarray(a, dtype=np.float64) for a in (xi, u, v, wo))
    lam = np.asarray(lam, dtype=np.float64)[..., None]
    xi, lam, u, v, wo = np.broadcast_arrays(xi, lam, u, v, wo)
    shape = xi.shape[:-1]
    out = [srbf_reference(prm, x, lm[0], uu, vv, w, lobe, tol=tol, method=method)
           for x, lm, uu, vv, w in zip(*(a.reshape(-1, 3) for a in (xi, lam, u, v, wo)))]
    return np.asarray(out).reshape(shape + (3,))


# ---------------------------------------------------------------- directional lights

def directional_reference(prm, dirs, weights, u, v, wo, lobe=None, chunk=LIGHT_CHUNK):
    """Σ_k weights_k S_t(d_k, ωo) cos θ_k (..., 3) for directional lights d_k (K, 3), weights (K, 3) or (K,).

    weights are radiance x solid angle (RGB).  u, v, wo (..., 3) broadcast over the shading points; the
    lights are processed in chunks of about `chunk` (point, light) pairs.  lobe None sums R + TT + TRT.
    """
    _check_lobes(lobe)
    dirs = np.asarray(dirs, dtype=np.float64)
    weights = np.asarray(weights, dtype=np.float64)
    if weights.ndim == 1:
        weights = np.repeat(weights[:, None], 3, axis=1)
    if dirs.ndim != 2 or dirs.shape[1] != 3 or weights.shape != dirs.shape:
        raise GroundTruthError(f"dirs must be (K, 3) and weights (K, 3) or (K,), got {dirs.shape} and "
                               f"{np.shape(weights)}")
    u, v, wo = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in (u, v, wo)))
    shape = wo.shape[:-1]
    u, v, wo = (a.reshape(-1, 1, 3) for a in (u, v, wo))
    live = np.any(weights != 0.0, axis=1)
    dirs, weights = dirs[live], weights[live]
    out = np.zeros((wo.shape[0], 3))
    step = max(1, chunk // wo.shape[0])
    for s in range(0, dirs.shape[0], step):
        d, wk = dirs[s:s + step], weights[s:s + step]
        sin_t = np.clip(np.sum(d * u, axis=-1), -1.0, 1.0)
        cos_t = np.sqrt(np.maximum(1.0 - sin_t * sin_t, 0.0))
        s_t = marschner.scattering(d[None], wo, u, v, prm, lobe)
        out += np.einsum("pk,pkc,kc->pc", cos_t, s_t, wk)
    return out.reshape(shape + (3,))


def sample_directional_lights(envmap_radiance, solid_angles, directions, n, seed=0):
    """n directional lights from an environment map (the supplement's Fig. 4 baseline): (dirs (n, 3), weights (n, 3)).

    The luminance-power CDF is cut into n equal strata; each light sits at a texel drawn (jittered, seeded)
    inside its stratum and carries the stratum's RGB power, so the weights sum exactly to Σ L Δω.
    """
    rad = np.asarray(envmap_radiance, dtype=np.float64)
    if rad.ndim < 2 or rad.shape[-1] != 3:
        raise GroundTruthError(f"envmap_radiance must be (H, W, 3), got {rad.shape}")
    area = np.broadcast_to(np.asarray(solid_angles, dtype=np.float64), rad.shape[:-1]).reshape(-1)
    dirs = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
    rad = rad.reshape(-1, 3)
    if dirs.shape[0] != rad.shape[0]:
        raise GroundTruthError(f"directions must match the map's {rad.shape[0]} texels, got {dirs.shape[0]}")
    if not (np.all(np.isfinite(rad)) and np.all(rad >= 0.0) and np.all(np.isfinite(area)) and np.all(area >= 0.0)):
        raise GroundTruthError("radiance and solid angles must be finite and >= 0: sanitise the map first")
    if not (isinstance(n, (int, np.integer)) and n >= 1):
        raise GroundTruthError(f"n must be a positive integer, got {n!r}")
    power = rad * area[:, None]
    lum = power @ REC709_LUMA
    if not np.sum(lum) > 0.0:
        raise GroundTruthError("the environment map has no power: nothing to sample")
    cdf = np.concatenate([[0.0], np.cumsum(lum)])
    cdf = cdf / cdf[-1]
    cum = np.concatenate([np.zeros((1, 3)), np.cumsum(power, axis=0)])
    edges = np.arange(n + 1) / n
    k = np.clip(np.searchsorted(cdf, edges, side="right") - 1, 0, lum.size - 1)
    frac = np.clip((edges - cdf[k]) / np.maximum(cdf[k + 1] - cdf[k], 1e-300), 0.0, 1.0)
    at_edge = cum[k] + frac[:, None] * power[k]
    at_edge[0], at_edge[-1] = 0.0, cum[-1]
    picks = (np.arange(n) + np.random.default_rng(seed).random(n)) / n
    texel = np.clip(np.searchsorted(cdf, picks, side="right") - 1, 0, lum.size - 1)
    return dirs[texel], np.diff(at_edge, axis=0)
