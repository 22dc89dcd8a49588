"""Marschner et al. 2003 hair scattering: the exact reference model of docs/algorithm.md §2.

The closed form approximates this model and the ground truth integrates it.  Everything is
vectorised numpy and broadcasts; angles are radians.  Functions that take a ``HairParams``
return a trailing RGB axis (..., 3); the lower-level functions broadcast ``sigma_a`` as numpy does.

Azimuthal roots are found on the monotone branches of phi(p, h), whose ends are the exact
critical offsets h^2 = (p^2 - eta'^2)/(p^2 - 1) (for p = 2 the caustic h_c of section 2.7), so
no root is lost next to a caustic.  The root search works in gamma_i = arcsin h, where phi is smooth.
"""
from __future__ import annotations

import math

import numpy as np

from .gaussians import legendre_rule, wrap
from .params import LOBES

PI = math.pi
TWO_PI = 2.0 * math.pi
HALF_PI = 0.5 * math.pi
COS_MIN = 1e-3          # cos(theta_d), cos(theta_t) clamp (section 10.2)
DPHI_MIN = 1e-10        # |d phi / d gamma| clamp at a caustic (section 10.7)
TINY = 1e-30            # denominator guard, a normal float32 number
MODES = {"R": 0, "TT": 1, "TRT": 2}
ETA_STAR_MIN = 1.01     # the smallest index the model accepts (HairParams.LIMITS)
GLINT_SPAN = 8.0        # glint quadrature covers +-8 w_c around each glint centre


class MarschnerError(ValueError):
    """Bad input to the Marschner model (unknown lobe, wrong shape, eta <= 1, ...)."""


def _dtype(*xs):
    """Common float dtype of the typed inputs; python scalars do not promote float32 (contract)."""
    typed = [x.dtype for x in xs if isinstance(x, (np.ndarray, np.generic))]
    dt = np.result_type(*typed) if typed else np.dtype(np.float64)
    return dt if np.issubdtype(dt, np.floating) else np.dtype(np.float64)


def _arrays(*xs):
    dt = _dtype(*xs)
    return [np.asarray(x, dtype=dt) for x in xs]


def _unit_gauss(x, beta):
    """Unit-area Gaussian g_n(x; beta) (section 1.2)."""
    return np.exp(-0.5 * (x / beta) ** 2) / (math.sqrt(TWO_PI) * beta)


def _mode(p):
    """Mode index p from 0/1/2 or 'R'/'TT'/'TRT'."""
    if isinstance(p, str) and p in MODES:
        return MODES[p]
    if isinstance(p, (int, np.integer)) and not isinstance(p, bool) and 0 <= p <= 2:
        return int(p)
    raise MarschnerError(f"unknown scattering mode {p!r}: use 0, 1, 2 or one of {LOBES}")


# ---------------------------------------------------------------- indices and Fresnel (2.3, 2.4)

def bravais(eta, theta_d):
    """Bravais indices (eta', eta'') of section 2.3, cos(theta_d) clamped >= 1e-3."""
    eta, theta_d = _arrays(eta, theta_d)
    if np.any(eta <= 1.0):
        raise MarschnerError("index of refraction must be > 1: pass eta in (1, 3]")
    root = np.sqrt(np.maximum(eta * eta - np.sin(theta_d) ** 2, 0.0))
    eta_p = root / np.maximum(np.cos(theta_d), COS_MIN)
    return eta_p, eta * eta / eta_p


def _polarised(a, q, tir):
    """((a - q)/(a + q))^2, 1 under total internal reflection: R_s with a = c, R_p with a = n^2 c (section 2.4)."""
    return np.where(tir, 1.0, ((a - q) / np.maximum(a + q, TINY)) ** 2)


def fresnel(n_s, n_p, gamma):
    """Exact unpolarised Fresnel F(n_s, n_p, gamma) = (R_s + R_p)/2 with TIR -> 1 (section 2.4).

    With q = n c_t = sqrt(n^2 - sin^2 gamma): R_s = ((c - q)/(c + q))^2 and R_p = ((n^2 c - q)/(n^2 c + q))^2.
    """
    n_s, n_p, gamma = _arrays(n_s, n_p, gamma)
    s2 = np.sin(gamma) ** 2
    c = np.clip(np.cos(gamma), 0.0, 1.0)
    ns2, np2 = n_s * n_s, n_p * n_p
    r_s = _polarised(c, np.sqrt(np.maximum(ns2 - s2, 0.0)), s2 >= ns2)
    r_p = _polarised(np2 * c, np.sqrt(np.maximum(np2 - s2, 0.0)), s2 >= np2)
    return 0.5 * (r_s + r_p)


def fresnel_ext(eta_p, eta_pp, gamma):
    """External incidence F(eta', eta'', gamma_i) (section 2.4)."""
    return fresnel(eta_p, eta_pp, gamma)


def fresnel_int(eta_p, eta_pp, gamma_t):
    """Internal incidence F(1/eta', 1/eta'', gamma_t) (section 2.4)."""
    eta_p, eta_pp, gamma_t = _arrays(eta_p, eta_pp, gamma_t)
    return fresnel(1.0 / eta_p, 1.0 / eta_pp, gamma_t)


def eta_star(eta, a, phi_h):
    """Eccentric effective index eta*(phi_h) of section 2.8, written as eta + exact offsets (a = 1 -> eta),
    kept >= ETA_STAR_MIN: Marschner's eta*_1 = 2 (eta - 1) a^2 - eta + 2 falls below 1 for strong
    eccentricity and a high index (a = 0.5, eta > 5/3), where the model has no refraction."""
    eta, a, phi_h = _arrays(eta, a, phi_h)
    d1 = 2.0 * (eta - 1.0) * (a * a - 1.0)          # eta*_1 - eta
    d2 = 2.0 * (eta - 1.0) * (1.0 / (a * a) - 1.0)  # eta*_2 - eta
    return np.maximum(eta + 0.5 * ((d1 + d2) + np.cos(2.0 * phi_h) * (d1 - d2)), ETA_STAR_MIN)


# ---------------------------------------------------------------- geometry and attenuation (2.5)

def _phi_gamma(p, gamma, eta_p):
    """phi(p, h = sin gamma) = 2p gamma_t - 2 gamma + p pi, unwrapped (section 2.5)."""
    gamma_t = np.arcsin(np.clip(np.sin(gamma) / eta_p, -1.0, 1.0))
    return 2.0 * p * gamma_t - 2.0 * gamma + p * PI


def _dphi_dgamma(p, gamma, eta_p):
    """d phi / d gamma_i = 2p cos(gamma)/sqrt(eta'^2 - sin^2 gamma) - 2, smooth at |h| = 1."""
    s = np.sin(gamma)
    return 2.0 * p * np.cos(gamma) / np.sqrt(np.maximum(eta_p * eta_p - s * s, TINY)) - 2.0


def phi_of_h(p, h, eta_p):
    """phi(p, h) = 2p gamma_t - 2 gamma_i + p pi (section 2.5), not wrapped; h clamped to [-1, 1]."""
    h, eta_p = _arrays(h, eta_p)
    return _phi_gamma(p, np.arcsin(np.clip(h, -1.0, 1.0)), eta_p)


def dphi_dh(p, h, eta_p):
    """d phi / dh (section 2.5); |h| is clamped to 1 - 5e-15 so |h| = 1 stays finite (section 10.1)."""
    h, eta_p = _arrays(h, eta_p)
    gamma = np.arcsin(np.clip(h, -1.0, 1.0))
    return _dphi_dgamma(p, gamma, eta_p) / np.maximum(np.cos(gamma), 1e-7)


def _fresnel_weight(p, h, eta_p, eta_pp):
    """Fresnel part of A_p: F_ext for p = 0, (1 - F_ext)^2 F_int^(p-1) otherwise (section 2.5)."""
    f_ext = fresnel_ext(eta_p, eta_pp, np.arcsin(h))
    if p == 0:
        return f_ext
    gamma_t = np.arcsin(np.clip(h / eta_p, -1.0, 1.0))
    return (1.0 - f_ext) ** 2 * fresnel_int(eta_p, eta_pp, gamma_t) ** (p - 1)


def _absorption_path(p, h, eta, theta_d, eta_p):
    """p chord lengths 2 cos(gamma_t)/cos(theta_t), so T^p = exp(-sigma_a * path) (section 2.5)."""
    cos_t = np.maximum(np.sqrt(np.maximum(1.0 - (np.sin(theta_d) / eta) ** 2, 0.0)), COS_MIN)
    cos_gt = np.sqrt(np.maximum(1.0 - (h / eta_p) ** 2, 0.0))
    return 2.0 * p * cos_gt / cos_t


def attenuation(p, h, eta, theta_d, sigma_a):
    """A_p(h) with exact Fresnel and chord absorption T = exp(-2 sigma' cos gamma_t) (section 2.5)."""
    h, eta, theta_d, sigma_a = _arrays(h, eta, theta_d, sigma_a)
    h = np.clip(h, -1.0, 1.0)
    eta_p, eta_pp = bravais(eta, theta_d)
    return (_fresnel_weight(p, h, eta_p, eta_pp)
            * np.exp(-sigma_a * _absorption_path(p, h, eta, theta_d, eta_p)))


# ---------------------------------------------------------------- azimuthal lobes (2.5 - 2.7)

def _critical_h(p, eta_p):
    """Offset where d phi/dh = 0 for p >= 2: h^2 = (p^2 - eta'^2)/(p^2 - 1) if eta' < p, else 0 (h_c of 2.7)."""
    return np.sqrt(np.clip((p * p - eta_p * eta_p) / (p * p - 1.0), 0.0, 1.0))


def _branches(p, eta_p):
    """Edges of the monotone branches of phi(p, gamma) along a new last axis: [-pi/2, pi/2] for p < 2,
    else [-pi/2, -gamma_c, gamma_c, pi/2] (an empty middle branch when eta' >= p)."""
    half = np.full_like(eta_p, HALF_PI)
    if p < 2:
        return np.stack([-half, half], axis=-1)
    g_c = np.arcsin(_critical_h(p, eta_p))
    return np.stack([-half, -g_c, g_c, half], axis=-1)


def _solve_branch(p, eta_p, y, lo, hi, f_lo):
    """Root of phi(p, gamma) = y on [lo, hi] where phi is monotone: Newton kept inside the bracket, else bisection."""
    tol = max(1e-12, 64.0 * float(np.finfo(y.dtype).eps))
    sign = np.where(_phi_gamma(p, hi, eta_p) >= f_lo, 1.0, -1.0).astype(y.dtype)
    x = 0.5 * (lo + hi)
    act = np.arange(y.size)
    for _ in range(200):
        xa, ea, ya, sa = x[act], eta_p[act], y[act], sign[act]
        g = sa * (_phi_gamma(p, xa, ea) - ya)
        d = sa * _dphi_dgamma(p, xa, ea)
        la = np.where(g < 0.0, xa, lo[act])
        ha = np.where(g > 0.0, xa, hi[act])
        newton = xa - g / np.where(d > 0.0, d, 1.0)
        xn = np.where((d > 0.0) & (newton > la) & (newton < ha), newton, 0.5 * (la + ha))
        xn = np.where(g == 0.0, xa, xn)
        lo[act], hi[act], x[act] = la, ha, xn
        act = act[~((g == 0.0) | (np.abs(xn - xa) <= tol) | (ha - la <= tol))]
        if act.size == 0:
            break
    return x


def _roots(p, eta_p, phi):
    """All gamma_i with phi(p, gamma_i) = phi mod 2 pi: (mask (..., slots), flat gamma of the True slots).

    Each branch owns its start value and not its end value, so shared ends count once.
    """
    edges = _branches(p, eta_p)
    f_edge = _phi_gamma(p, edges, eta_p[..., None])
    g0, g1, f0, f1 = edges[..., :-1], edges[..., 1:], f_edge[..., :-1], f_edge[..., 1:]
    target = phi[..., None]
    k0 = np.ceil((np.minimum(f0, f1) - target) / TWO_PI)
    spread = np.floor((np.maximum(f0, f1) - target) / TWO_PI) - k0
    n_k = int(np.max(spread, initial=0.0)) + 1
    y = (target + TWO_PI * k0)[..., None] + TWO_PI * np.arange(n_k, dtype=phi.dtype)
    f0, f1, g0, g1 = (a[..., None] for a in (f0, f1, g0, g1))
    valid = ((y - f0) * (y - f1) <= 0.0) & (y != f1)
    shape = y.shape
    pick = [np.broadcast_to(a, shape)[valid] for a in (eta_p[..., None, None], y, g0, g1, f0)]
    return valid, _solve_branch(p, pick[0], pick[1], pick[2].copy(), pick[3].copy(), pick[4])


def n_p_roots(p, theta_d, phi, eta, sigma_a):
    """Raw N_p(phi) = sum over roots h of A_p(h)/|2 d phi/dh| (section 2.5); sigma_a broadcasts."""
    theta_d, phi, eta, sigma_a = _arrays(theta_d, phi, eta, sigma_a)
    theta_d, phi, eta = np.broadcast_arrays(theta_d, phi, eta)
    if not (np.all(np.isfinite(phi)) and np.all(np.isfinite(theta_d))):
        raise MarschnerError("phi and theta_d must be finite: check the directions and the hair frame")
    eta_p, eta_pp = bravais(eta, theta_d)
    valid, gamma = _roots(p, eta_p, wrap(phi))
    at = [np.broadcast_to(a[..., None, None], valid.shape)[valid] for a in (eta_p, eta_pp, eta, theta_d)]
    h = np.sin(gamma)
    weight = np.zeros(valid.shape, phi.dtype)
    path = np.zeros(valid.shape, phi.dtype)
    weight[valid] = (_fresnel_weight(p, h, at[0], at[1]) * np.cos(gamma)
                     / np.maximum(np.abs(2.0 * _dphi_dgamma(p, gamma, at[0])), DPHI_MIN))
    path[valid] = _absorption_path(p, h, at[2], at[3], at[0])
    flat = weight.shape[:-2] + (-1,)
    n = weight.reshape(flat) * np.exp(-sigma_a[..., None] * path.reshape(flat))
    return n.sum(axis=-1)


def n_r(theta_d, phi, eta):
    """Closed-form N_R = |cos(phi/2)| F(eta', eta'', phi/2) / 4 (section 2.6); |.| absorbs wrap round-off at +-pi."""
    theta_d, phi, eta = _arrays(theta_d, phi, eta)
    half = 0.5 * wrap(phi)
    eta_p, eta_pp = bravais(eta, theta_d)
    return 0.25 * np.abs(np.cos(half)) * fresnel_ext(eta_p, eta_pp, half)


def _smoothstep(a, b, x):
    u = np.clip((x - a) / (b - a), 0.0, 1.0)
    return u * u * (3.0 - 2.0 * u)


def caustic(eta_p, prm):
    """TRT caustic (h_c, phi_c, dh, t) of section 2.7 for the TRT Bravais index eta' (from eta*).

    One formula covers both cases: for eta' >= 2, h_c = phi_c = 0, phi''(0) = 0 gives dh = dh_M,
    and 1 - smoothstep(2, 2 + d_eta*, eta') is 1 for every eta' < 2.
    """
    (eta_p,) = _arrays(eta_p)
    h_c = _critical_h(2, eta_p)
    phi_c = 4.0 * np.arcsin(h_c / eta_p) - 2.0 * np.arcsin(h_c)
    d2phi = (4.0 * h_c * np.maximum(eta_p * eta_p - h_c * h_c, TINY) ** -1.5
             - 2.0 * h_c * np.maximum(1.0 - h_c * h_c, TINY) ** -1.5)
    dh = np.minimum(prm.dh_M, 2.0 * np.sqrt(2.0 * prm.w_c / np.maximum(np.abs(d2phi), 1e-6)))
    t = 1.0 - _smoothstep(2.0, 2.0 + prm.d_eta_star, eta_p)
    return h_c, phi_c, dh, t


def _notch(phi, phi_c, t, w_c):
    """Caustic notch [1 - t n(phi - phi_c)][1 - t n(phi + phi_c)], n(x) = exp(-x^2/2w_c^2) (section 2.7)."""
    def n(x):
        return np.exp(-0.5 * (x / w_c) ** 2)
    return (1.0 - t * n(phi - phi_c)) * (1.0 - t * n(phi + phi_c))


def _trt_setup(theta_d, prm, phi_h):
    """eta*, its Bravais eta', the caustic and the glint amplitude t k_G A_2(h_c) dh (sections 2.7, 2.8)."""
    es = eta_star(prm.eta, prm.ecc, phi_h)
    eta_p = bravais(es, theta_d)[0]
    h_c, phi_c, dh, t = caustic(eta_p, prm)
    sigma = prm.sigma().astype(es.dtype)
    amp = (t * prm.k_G * dh)[..., None] * attenuation(2, h_c[..., None], es[..., None],
                                                      theta_d[..., None], sigma)
    return es, phi_c, t, amp


def n_tt(theta_d, phi, prm):
    """N_TT(theta_d, phi) (..., 3) from the raw root sum (section 2.5)."""
    theta_d, phi = _arrays(theta_d, phi)
    sigma = prm.sigma().astype(theta_d.dtype)
    return n_p_roots(1, theta_d[..., None], phi[..., None], prm.eta, sigma)


def n_trt(theta_d, phi, prm, phi_h=0.0):
    """N_TRT (..., 3): raw N_2 times the caustic notch plus the two glints, with eta*(phi_h) (2.7, 2.8)."""
    theta_d, phi, phi_h = np.broadcast_arrays(*_arrays(theta_d, phi, phi_h))
    es, phi_c, t, amp = _trt_setup(theta_d, prm, phi_h)
    sigma = prm.sigma().astype(theta_d.dtype)
    x = wrap(phi)
    raw = n_p_roots(2, theta_d[..., None], phi[..., None], es[..., None], sigma)
    glint = _unit_gauss(x - phi_c, prm.w_c) + _unit_gauss(x + phi_c, prm.w_c)
    return raw * _notch(x, phi_c, t, prm.w_c)[..., None] + amp * glint[..., None]


def n_lobe(t, theta_d, phi, prm, phi_h=0.0):
    """N_t(theta_d, phi) (..., 3) for t in 'R', 'TT', 'TRT'."""
    p = _mode(t)
    if p == 0:
        r = n_r(theta_d, phi, prm.eta)
        return np.broadcast_to(r[..., None], r.shape + (3,))
    return n_tt(theta_d, phi, prm) if p == 1 else n_trt(theta_d, phi, prm, phi_h)


# ---------------------------------------------------------------- longitudinal, frame, S (1.1, 2.1, 2.2)

def longitudinal(theta_h, alpha, beta):
    """M_t(theta_h) = g_n(theta_h - alpha; beta), unit area (section 2.2)."""
    theta_h, alpha, beta = _arrays(theta_h, alpha, beta)
    return _unit_gauss(theta_h - alpha, beta)


def _check_vectors(**vs):
    for name, x in vs.items():
        if np.shape(x)[-1:] != (3,):
            raise MarschnerError(f"{name} must have a last axis of length 3, got shape {np.shape(x)}")


def hair_angles(w, u, v):
    """(theta, phi) of unit directions w in the frame (u, v, u x v): sin(theta) = w.u, phi = atan2(w.(u x v), w.v)."""
    _check_vectors(w=w, u=u, v=v)
    w, u, v = _arrays(w, u, v)
    theta = np.arcsin(np.clip(np.sum(w * u, axis=-1), -1.0, 1.0))
    phi = np.arctan2(np.sum(w * np.cross(u, v), axis=-1), np.sum(w * v, axis=-1))
    return theta, phi


def cosine_ratio(theta_i, theta_d):
    """cos^2(theta_i) / cos^2(theta_d), the factor S cos(theta_i) takes over d theta_i d phi_i (section 2.1):
    exact, <= 4, and 4 in the limit at the double pole (theta_i = -theta_o = +-pi/2), where a cos(theta_d)
    clamp would send it to 0."""
    return np.minimum(np.cos(theta_i) ** 2 / np.maximum(np.cos(theta_d) ** 2, np.finfo(np.float64).tiny), 4.0)


def scattering(wi, wo, u, v, prm, lobe=None):
    """S_t = s_M M_t(theta_h) N_t(theta_d, phi) / cos^2(theta_d), (..., 3) (section 2.1); lobe None sums R+TT+TRT."""
    lobes = LOBES if lobe is None else (lobe,)
    for t in lobes:
        _mode(t)
    theta_i, phi_i = hair_angles(wi, u, v)
    theta_o, phi_o = hair_angles(wo, u, v)
    theta_h, theta_d = 0.5 * (theta_i + theta_o), 0.5 * (theta_o - theta_i)
    phi, phi_h = wrap(phi_o - phi_i), 0.5 * (phi_i + phi_o)
    scale = prm.s_M / np.maximum(np.cos(theta_d), COS_MIN) ** 2
    total = 0.0
    for t in lobes:
        alpha, beta = prm.lobe(t)
        m = longitudinal(theta_h, alpha, beta) * scale
        total = total + m[..., None] * n_lobe(t, theta_d, phi, prm, phi_h)
    return total


# ---------------------------------------------------------------- h-integrals (section 2.5 identity)

def _gauss_legendre(a, b, n, dt):
    """Gauss-Legendre nodes and weights on [a, b] (arrays broadcast), along a new last axis."""
    x, w = (c.astype(dt) for c in legendre_rule(n))
    a, b = np.asarray(a, dt)[..., None], np.asarray(b, dt)[..., None]
    return 0.5 * (a + b) + 0.5 * (b - a) * x, 0.5 * (b - a) * w


def _gamma_nodes(eta_pp, n_h):
    """Composite Gauss-Legendre in gamma on [-pi/2, pi/2], split at the p-wave TIR kink sin(gamma) = eta'' < 1
    (section 2.3), else at +-3 pi/8; n_h/8 nodes per outer panel."""
    if not (isinstance(n_h, (int, np.integer)) and n_h >= 8):
        raise MarschnerError(f"n_h must be an integer >= 8 (512 or more for reference work), got {n_h!r}")
    split = np.where(eta_pp < 1.0, np.arcsin(np.minimum(eta_pp, 1.0)), 0.375 * PI)
    n_out = n_h // 8
    panels = [_gauss_legendre(-HALF_PI, -split, n_out, eta_pp.dtype),
              _gauss_legendre(-split, split, n_h - 2 * n_out, eta_pp.dtype),
              _gauss_legendre(split, HALF_PI, n_out, eta_pp.dtype)]
    return (np.concatenate([q[i] for q in panels], axis=-1) for i in (0, 1))


def _h_quadrature(p, theta_d, prm, phi_h, n_h):
    """Nodes of (1/2) int A_p(h) dh with h = sin(gamma), composite Gauss-Legendre in gamma:
    (phi nodes (..., n), weighted A (..., n, 3))."""
    theta_d, phi_h = np.broadcast_arrays(*_arrays(theta_d, phi_h))
    dt = theta_d.dtype
    eta = eta_star(prm.eta, prm.ecc, phi_h) if p == 2 else np.full_like(theta_d, prm.eta)
    eta_p, eta_pp = bravais(eta, theta_d)
    gamma, weight = _gamma_nodes(eta_pp, n_h)
    h = np.sin(gamma)
    eta_p, eta_pp = eta_p[..., None], eta_pp[..., None]
    phi = wrap(_phi_gamma(p, gamma, eta_p))
    fresnel_part = _fresnel_weight(p, h, eta_p, eta_pp) * (0.5 * weight * np.cos(gamma))
    path = _absorption_path(p, h, eta[..., None], theta_d[..., None], eta_p)
    return phi, fresnel_part[..., None] * np.exp(-prm.sigma().astype(dt) * path[..., None])


def lobe_energy(p, theta_d, prm, phi_h=0.0, n_h=512):
    """E_p = (1/2) int A_p(h) dh, notch free (section 2.5), (..., 3); p = 2 uses eta*(phi_h)."""
    p = _mode(p)
    return _h_quadrature(p, theta_d, prm, phi_h, n_h)[1].sum(axis=-2)


def _rgb(values, shape):
    """f's result as (..., n, 1) or (..., n, 3)."""
    values = np.asarray(values)
    if values.shape[-1:] == (3,) and values.ndim == len(shape) + 1:
        return values
    return np.broadcast_to(values, shape)[..., None]


def azimuthal_integral(p, theta_d, f, prm, n_h=512, phi_h=0.0):
    """int N_p(phi) f(phi) dphi as (1/2) int A_p(h) f(phi(p, h)) dh (section 2.5), (..., 3).

    f receives wrapped phi of shape broadcast(theta_d, phi_h) + (n,) and may return a trailing RGB
    axis.  For p = 2 the caustic notch multiplies the h-integrand and the two glint Gaussians are
    added as a Gauss-Legendre phi-quadrature over +-8 w_c around +-phi_c (clipped to [-pi, pi]).
    Raise n_h for sharply peaked f.
    """
    p = _mode(p)
    phi, weighted = _h_quadrature(p, theta_d, prm, phi_h, n_h)
    if p < 2:
        return (weighted * _rgb(f(phi), phi.shape)).sum(axis=-2)
    theta_d, phi_h = np.broadcast_arrays(*_arrays(theta_d, phi_h))
    _, phi_c, t, amp = _trt_setup(theta_d, prm, phi_h)
    notch = _notch(phi, phi_c[..., None], t[..., None], prm.w_c)
    total = (weighted * (notch[..., None] * _rgb(f(phi), phi.shape))).sum(axis=-2)
    span = GLINT_SPAN * prm.w_c
    glint = 0.0
    for centre in (phi_c, -phi_c):
        nodes, w = _gauss_legendre(np.maximum(centre - span, -PI), np.minimum(centre + span, PI), n_h,
                                   theta_d.dtype)
        g = w * _unit_gauss(nodes - centre[..., None], prm.w_c)
        glint = glint + (g[..., None] * _rgb(f(nodes), nodes.shape)).sum(axis=-2)
    return total + amp * glint
