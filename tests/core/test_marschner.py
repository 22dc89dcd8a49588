"""Marschner reference model (docs/algorithm.md §2, §15 "Scattering model"; docs/validation.md §3.1, §3.5, §3.6).

Every check compares against an independent evaluation written here: textbook Fresnel (sine and
tangent laws), brentq roots, histograms of phi(p, h) over dense h, scipy quadrature, brute-force
sphere quadrature.
"""
import dataclasses
import math

import numpy as np
import pytest
from scipy import integrate, optimize

from hair_lookdev.precompute import marschner as m
from hair_lookdev.precompute.params import LOBES, HairParams

DEG = math.pi / 180.0
PRM = HairParams()


def textbook_fresnel(eta, gamma_i):
    """Unpolarised dielectric Fresnel from Fresnel's sine and tangent laws (normal incidence: ((n-1)/(n+1))^2)."""
    gamma_i = np.asarray(gamma_i, dtype=float)
    gamma_t = np.arcsin(np.sin(gamma_i) / eta)
    with np.errstate(invalid="ignore", divide="ignore"):
        rs = np.sin(gamma_i - gamma_t) / np.sin(gamma_i + gamma_t)
        rp = np.tan(gamma_i - gamma_t) / np.tan(gamma_i + gamma_t)
    f = 0.5 * (rs ** 2 + rp ** 2)
    return np.where(gamma_i == 0.0, ((eta - 1.0) / (eta + 1.0)) ** 2, f)


def textbook_bravais(eta, theta_d):
    return (math.sqrt(eta ** 2 - math.sin(theta_d) ** 2) / math.cos(theta_d),
            eta ** 2 * math.cos(theta_d) / math.sqrt(eta ** 2 - math.sin(theta_d) ** 2))


def phi_raw(p, h, eta_p):
    """phi(p, h) written out independently of the module."""
    return 2 * p * np.arcsin(h / eta_p) - 2 * np.arcsin(h) + p * np.pi


def wrap(x):
    return (np.asarray(x) + np.pi) % (2 * np.pi) - np.pi


def caustic_phi(eta_p):
    """phi_c = phi(2, h_c) - 2 pi with d phi/dh (h_c) = 0, written out."""
    return float(phi_raw(2, math.sqrt((4 - eta_p ** 2) / 3), eta_p) - 2 * np.pi)


def breakpoints(p, eta_p, eta_pp=2.0):
    """Points where N_p is singular or has a kink: +-pi, the support edges phi(p, +-1), the caustics,
    the p-wave TIR onset h = eta'' < 1."""
    edges = [1.0] + ([eta_pp] if eta_pp < 1 else [])
    pts = [-np.pi, np.pi] + [s * abs(float(wrap(phi_raw(p, h, eta_p)))) for h in edges for s in (-1, 1)]
    if p == 2 and eta_p < 2:
        pts += [caustic_phi(eta_p), -caustic_phi(eta_p)]
    return np.unique(np.round(pts, 14))


def integrate_pieces(fun, pts, n=400):
    """int fun(phi) dphi over [pts[0], pts[-1]]: Gauss-Legendre after phi = mid + half sin(x) on each piece
    (removes 1/sqrt endpoint singularities)."""
    x, w = np.polynomial.legendre.leggauss(n)
    x, w = 0.5 * np.pi * x, 0.5 * np.pi * w
    total = 0.0
    for a, b in zip(pts[:-1], pts[1:]):
        mid, half = 0.5 * (a + b), 0.5 * (b - a)
        phi = mid + half * np.sin(x)
        total = total + np.sum((w * half * np.cos(x))[:, None] * np.atleast_2d(fun(phi).T).T, axis=0)
    return total


def half_h_integral(p, eta, theta_d, sigma):
    """(1/2) int_{-1}^{1} A_p(h) dh by adaptive scipy quadrature in gamma (h = sin gamma)."""
    val, _ = integrate.quad(lambda g: 0.5 * math.cos(g) * float(m.attenuation(p, math.sin(g), eta, theta_d, sigma)),
                            -np.pi / 2, np.pi / 2, epsabs=1e-13, epsrel=1e-12, limit=400)
    return val


def direction(theta, phi, u, v):
    w = np.cross(u, v)
    theta, phi = np.asarray(theta)[..., None], np.asarray(phi)[..., None]
    return np.sin(theta) * u + np.cos(theta) * (np.cos(phi) * v + np.sin(phi) * w)


def frame():
    u = np.array([0.3, -0.5, 0.8]); u /= np.linalg.norm(u)
    v = np.cross(u, [1.0, 0.0, 0.0]); v /= np.linalg.norm(v)
    return u, v


# ---------------------------------------------------------------- Bravais and Fresnel

def test_fresnel_at_theta_d_0_is_textbook_dielectric_fresnel():
    gamma = np.linspace(0.0, 0.5 * np.pi - 1e-9, 201)
    for eta in (1.3, 1.55, 1.8, 2.4):
        eta_p, eta_pp = m.bravais(eta, 0.0)
        assert eta_p == pytest.approx(eta, rel=1e-15) and eta_pp == pytest.approx(eta, rel=1e-15)
        np.testing.assert_allclose(m.fresnel_ext(eta_p, eta_pp, gamma), textbook_fresnel(eta, gamma),
                                   rtol=1e-9, atol=1e-13)
    # docs/validation.md §5.3 table at eta = 1.55, given to 4 decimals
    cosines = np.array([0.9, 0.7, 0.5, 0.3, 0.1, 0.01])
    table = np.array([0.0474, 0.0580, 0.0973, 0.2167, 0.5771, 0.9444])
    np.testing.assert_allclose(m.fresnel(1.55, 1.55, np.arccos(cosines)), table, atol=6e-5)
    # grazing incidence reflects everything
    assert float(m.fresnel(1.55, 1.55, 0.5 * np.pi)) == pytest.approx(1.0, abs=1e-12)


def test_bravais_matches_textbook_and_eta_pp_equals_eta2_over_eta_p():
    for eta in (1.3, 1.55, 2.0):
        for td in (-1.1, -0.4, 0.0, 0.3, 0.9, 1.3):
            ep, epp = m.bravais(eta, td)
            rp, rpp = textbook_bravais(eta, td)
            assert ep == pytest.approx(rp, rel=1e-13) and epp == pytest.approx(rpp, rel=1e-13)


def test_total_internal_reflection_returns_one():
    n = 1.0 / 1.55
    crit = math.asin(n)
    gamma = np.linspace(crit, 0.5 * np.pi, 50)
    assert np.all(m.fresnel(n, n, gamma) == 1.0)
    below = np.linspace(0.0, crit - 1e-6, 50)
    f = m.fresnel(n, n, below)
    assert np.all(f < 1.0) and np.all(f >= 0.0)
    # internal Fresnel at gamma_t equals external at gamma_i at theta_d = 0 (Stokes)
    gi = np.linspace(0.0, 1.5, 40)
    gt = np.arcsin(np.sin(gi) / 1.55)
    np.testing.assert_allclose(m.fresnel_int(1.55, 1.55, gt), textbook_fresnel(1.55, gi), rtol=1e-9, atol=1e-14)


def test_eta_pp_below_one_beyond_57_degrees_without_nan():
    eta = 1.55
    limit = math.acos(1.0 / math.sqrt(eta ** 2 + 1.0))
    assert limit / DEG == pytest.approx(57.2, abs=0.05)
    td = np.array([limit - 1e-4, limit + 1e-4, 1.2, 1.4, 0.5 * np.pi])
    ep, epp = m.bravais(eta, td)
    assert epp[0] > 1.0 and np.all(epp[1:] < 1.0)
    gamma = np.linspace(0.0, 0.5 * np.pi, 181)
    for e1, e2 in zip(ep[1:], epp[1:]):
        f = m.fresnel_ext(e1, e2, gamma)
        assert np.all(np.isfinite(f)) and np.all((f >= 0) & (f <= 1))
        tir = np.sin(gamma) ** 2 >= e2 ** 2
        assert tir.any()
        # p-wave totally reflected: F = (R_s + 1)/2 with R_s the textbook s-wave reflectance for eta'
        gt = np.arcsin(np.sin(gamma[tir]) / e1)
        rs = (np.sin(gamma[tir] - gt) / np.sin(gamma[tir] + gt)) ** 2
        np.testing.assert_allclose(f[tir], 0.5 * (rs + 1.0), rtol=1e-10)
        a = m.attenuation(2, np.linspace(-1, 1, 101), eta, float(np.arccos(np.cos(limit + 0.2))), 0.3)
        assert np.all(np.isfinite(a)) and np.all(a >= 0)


# ---------------------------------------------------------------- attenuation identity (docs/validation.md §3.1)

def test_attenuation_identity_sum_equals_one_minus_f2_one_minus_f():
    h = np.linspace(0.0, 1.0, 17)
    for eta in (1.01, 1.55, 2.5):
        f = textbook_fresnel(eta, np.arcsin(h))
        total = sum(m.attenuation(p, h, eta, 0.0, 0.0) for p in range(3))
        np.testing.assert_allclose(total, 1.0 - f ** 2 * (1.0 - f), rtol=1e-12, atol=1e-14)
        np.testing.assert_allclose(m.attenuation(0, h, eta, 0.0, 0.0), f, rtol=1e-12, atol=1e-15)
    # chord absorption: A_1(0) = (1 - F0)^2 exp(-2 sigma / cos(theta_t))
    td, s = 0.6, 0.7
    ep, epp = textbook_bravais(1.55, td)
    f0 = 0.5 * (((ep - 1) / (ep + 1)) ** 2 + ((epp - 1) / (epp + 1)) ** 2)
    cos_t = math.sqrt(1 - math.sin(td) ** 2 / 1.55 ** 2)
    assert float(m.attenuation(1, 0.0, 1.55, td, s)) == pytest.approx((1 - f0) ** 2 * math.exp(-2 * s / cos_t), rel=1e-12)


# ---------------------------------------------------------------- azimuthal root sums

@pytest.mark.parametrize("p,eta,theta_d", [(0, 1.55, 0.0), (0, 1.55, 0.9), (1, 1.55, 0.0), (1, 1.55, 0.6),
                                           (1, 1.8, 1.1), (2, 1.55, 0.0), (2, 1.55, 0.5), (2, 1.55, 0.9),
                                           (2, 2.3, 0.2)])
def test_root_sum_integrates_to_half_h_integral(p, eta, theta_d):
    sigma = 0.3
    got = integrate_pieces(lambda phi: m.n_p_roots(p, theta_d, phi, eta, sigma),
                           breakpoints(p, *textbook_bravais(eta, theta_d)))
    want = half_h_integral(p, eta, theta_d, sigma)
    assert float(got[0]) == pytest.approx(want, rel=1e-4)


def histogram_density(p, eta, theta_d, sigma, edges, shift=0.0, n=1_500_000):
    """Histogram of wrap(phi(p, h) - shift) over stratified h, weighted by A_p(h)/2 dh: a density in phi."""
    h = -1.0 + (np.arange(n) + 0.5) * (2.0 / n)
    eta_p = textbook_bravais(eta, theta_d)[0]
    phi = wrap(phi_raw(p, h, eta_p) - shift)
    weight = m.attenuation(p, h, eta, theta_d, sigma) * (0.5 * 2.0 / n)
    counts, _ = np.histogram(phi, bins=edges, weights=weight)
    return counts / np.diff(edges)


def bin_average(fun, edges, k=8):
    x, w = np.polynomial.legendre.leggauss(k)
    a, b = edges[:-1, None], edges[1:, None]
    phi = 0.5 * (a + b) + 0.5 * (b - a) * x
    return (fun(phi) * w).sum(axis=-1) / 2.0


@pytest.mark.parametrize("p,theta_d", [(0, 0.3), (1, 0.0), (1, 0.7), (2, 0.0), (2, 0.6)])
def test_root_sum_matches_histogram_shape(p, theta_d):
    eta, sigma = 1.55, 0.4
    edges = np.linspace(-np.pi, np.pi, 513) if p < 2 else np.linspace(-0.5, 0.5, 201)
    hist = histogram_density(p, eta, theta_d, sigma, edges)
    avg = bin_average(lambda phi: m.n_p_roots(p, theta_d, phi, eta, sigma), edges)
    keep = np.ones(hist.shape, bool)
    if p == 2:  # bins next to the integrable caustic singularity are not resolved by 8 nodes per bin
        phi_c = caustic_phi(textbook_bravais(eta, theta_d)[0])
        centre = 0.5 * (edges[1:] + edges[:-1])
        keep = np.abs(np.abs(centre) - abs(phi_c)) > 2.5 * np.diff(edges)[0]
    rel_l1 = np.abs(hist - avg)[keep].sum() / hist[keep].sum()
    assert rel_l1 < 2e-3
    assert np.abs(hist - avg)[keep].max() < 5e-3 * hist.max()


def brentq_root_sum(p, theta_d, phi, eta, sigma, n_grid=20001):
    """Independent N_p(phi): brentq on every sign change of wrap(phi(p, h) - phi), derivative written out."""
    eta_p = textbook_bravais(eta, theta_d)[0]
    g = lambda h: float(wrap(phi_raw(p, h, eta_p) - phi))
    hs = np.linspace(-1 + 1e-12, 1 - 1e-12, n_grid)
    d = wrap(phi_raw(p, hs, eta_p) - phi)
    total, roots = 0.0, []
    for i in np.nonzero(((d[:-1] < 0) != (d[1:] < 0)) & (np.abs(d[:-1] - d[1:]) < np.pi))[0]:
        h = optimize.brentq(g, hs[i], hs[i + 1], xtol=1e-15, rtol=1e-15)
        dphi = 2 * p / math.sqrt(eta_p ** 2 - h ** 2) - 2 / math.sqrt(1 - h ** 2)
        total += float(m.attenuation(p, h, eta, theta_d, sigma)) / abs(2 * dphi)
        roots.append(h)
    return total, roots


def test_root_sum_matches_brentq_oracle_including_three_root_region():
    eta, theta_d, sigma = 1.55, 0.2, 0.5
    eta_p = textbook_bravais(eta, theta_d)[0]
    phi_c = caustic_phi(eta_p)
    cases = [(0, 0.4), (0, -2.9), (1, 2.5), (1, -1.9), (1, np.pi), (2, 0.05), (2, -0.2),
             (2, phi_c - 1e-3), (2, phi_c + 1e-3), (2, -phi_c + 2e-3)]
    counts = []
    for p, phi in cases:
        want, roots = brentq_root_sum(p, theta_d, phi, eta, sigma)
        counts.append(len(roots))
        assert float(m.n_p_roots(p, theta_d, phi, eta, sigma)) == pytest.approx(want, rel=1e-8)
    assert counts[7] == 3 and counts[8] == 1 and counts[5] == 3
    for p, phi, theta_d in ((2, 0.0, 0.0), (2, 0.3, 0.0), (2, -1.0, 0.4), (1, np.pi, 0.0), (0, 0.0, 0.0)):
        want, roots = brentq_root_sum(p, theta_d, phi, 2.5, sigma)   # eta' >= 2.5: phi(2, h) monotone
        assert len(roots) == 1
        assert float(m.n_p_roots(p, theta_d, phi, 2.5, sigma)) == pytest.approx(want, rel=1e-8)


def test_n_r_closed_form_equals_root_sum():
    phi = np.linspace(-np.pi, np.pi, 721)
    for eta in (1.3, 1.55, 1.8):
        for td in (0.0, 0.5, 1.0, 1.3):
            closed = m.n_r(td, phi, eta)
            roots = m.n_p_roots(0, td, phi, eta, 0.0)
            np.testing.assert_allclose(roots, closed, rtol=1e-6, atol=1e-10)


@pytest.mark.parametrize("theta_d,sigma", [(0.0, 0.0), (0.3, 0.5), (0.8, 0.5), (0.0, 2.0)])
def test_tt_peak_formula_matches_histogram_peak(theta_d, sigma):
    eta = 1.55
    ep, epp = textbook_bravais(eta, theta_d)
    f0 = 0.5 * (((ep - 1) / (ep + 1)) ** 2 + ((epp - 1) / (epp + 1)) ** 2)
    cos_t = math.sqrt(1 - math.sin(theta_d) ** 2 / eta ** 2)
    a_tt = (1 - f0) ** 2 * math.exp(-2 * sigma / cos_t) / (4 * (1 - 1 / ep))
    edges = np.linspace(-0.2, 0.2, 41)   # centred on phi = pi
    hist = histogram_density(1, eta, theta_d, sigma, edges, shift=np.pi)
    assert hist.max() == pytest.approx(a_tt, rel=1e-2)
    assert abs(np.argmax(hist) - 19.5) <= 3
    assert float(m.n_p_roots(1, theta_d, np.pi, eta, sigma)) == pytest.approx(a_tt, rel=1e-10)
    prm = dataclasses.replace(PRM, sigma_a=(sigma,) * 3)
    np.testing.assert_allclose(m.n_tt(theta_d, -np.pi, prm), a_tt, rtol=1e-10)


# ---------------------------------------------------------------- longitudinal lobes and tilt sign

def test_longitudinal_as_gaussian_in_theta_i_is_exact():
    theta_i = np.linspace(-np.pi / 2, np.pi / 2, 401)
    for t in LOBES:
        alpha, beta = PRM.lobe(t)
        for theta_o in (-1.0, 0.0, 0.4):
            theta_h = 0.5 * (theta_i + theta_o)
            want = np.exp(-(theta_i - (2 * alpha - theta_o)) ** 2 / (2 * math.sqrt(2) * beta) ** 2) \
                / (math.sqrt(2 * np.pi) * beta)
            np.testing.assert_allclose(m.longitudinal(theta_h, alpha, beta), want, rtol=1e-12)
            gn = np.exp(-(theta_h - alpha) ** 2 / (2 * beta ** 2)) / (math.sqrt(2 * np.pi) * beta)
            np.testing.assert_allclose(m.longitudinal(theta_h, alpha, beta), gn, rtol=1e-13)
    val, _ = integrate.quad(lambda x: float(m.longitudinal(x, 0.1, 0.05)), -2, 2, points=[0.1])
    assert val == pytest.approx(1.0, rel=1e-10)


def test_tilt_sign_peak_at_two_alpha_minus_theta_o():
    theta_i = np.linspace(-np.pi / 2, np.pi / 2, 180001)
    step = theta_i[1] - theta_i[0]
    for t in LOBES:
        alpha, beta = PRM.lobe(t)
        for theta_o in (-0.6, 0.0, 0.5):
            peak = theta_i[np.argmax(m.longitudinal(0.5 * (theta_i + theta_o), alpha, beta))]
            assert abs(peak - (2 * alpha - theta_o)) <= step
    # full S_R over theta_i with a narrow lobe peaks there as well (N_R/cos^2 theta_d shifts it slightly)
    u, v = frame()
    prm = dataclasses.replace(PRM, beta_R=1.0 * DEG)
    theta_o, phi_o = 0.4, 0.3
    wo = direction(theta_o, phi_o, u, v)
    ti = np.linspace(-1.0, 0.2, 6001)
    s = m.scattering(direction(ti, phi_o + 0.9, u, v), wo, u, v, prm, "R")[:, 0]
    assert abs(ti[np.argmax(s)] - (2 * prm.alpha_R - theta_o)) < 0.1 * DEG


def test_highlight_side_r_toward_root_trt_toward_tip():
    """T root -> tip; tilted scales: R is shifted toward the root, TRT toward the tip (Marschner 2003)."""
    u, v = frame()
    theta_o = 0.3
    wo = direction(theta_o, 0.0, u, v)
    ti = np.linspace(-np.pi / 2, np.pi / 2, 20001)
    wi = direction(ti, 0.2, u, v)
    specular = -theta_o
    r_peak = ti[np.argmax(m.scattering(wi, wo, u, v, PRM, "R")[:, 1])]
    trt_peak = ti[np.argmax(m.scattering(wi, wo, u, v, PRM, "TRT")[:, 1])]
    assert r_peak < specular - 5 * DEG       # toward -u, the root
    assert trt_peak > specular + 10 * DEG    # toward +u, the tip


# ---------------------------------------------------------------- furnace

def furnace(prm, theta_o, n_theta=32, n_phi=2048):
    """int S cos(theta_i) d omega_i by sphere quadrature around the specular cone (lobes are negligible elsewhere)."""
    u, v = frame()
    beta = max(prm.beta_R, prm.beta_TT, prm.beta_TRT)
    a, b = max(-theta_o - 20 * beta, -np.pi / 2), min(-theta_o + 20 * beta, np.pi / 2)
    x, w = np.polynomial.legendre.leggauss(n_theta)
    ti, wt = 0.5 * (a + b) + 0.5 * (b - a) * x, 0.5 * (b - a) * w
    pi_ = -np.pi + (np.arange(n_phi) + 0.5) * (2 * np.pi / n_phi)
    wo = direction(theta_o, 0.7, u, v)
    wi = direction(ti[:, None], pi_[None, :], u, v)
    s = m.scattering(wi, wo, u, v, prm)
    weight = (wt * np.cos(ti) ** 2)[:, None, None] * (2 * np.pi / n_phi)
    return (s * weight).sum(axis=(0, 1))


@pytest.mark.parametrize("eta", [2.5, 1.55])
def test_white_furnace_equals_two_s_m_sum_of_energies(eta):
    narrow = 1.0 * DEG
    prm = HairParams(alpha_R=0.0, alpha_TT=0.0, alpha_TRT=0.0, beta_R=narrow, beta_TT=narrow, beta_TRT=narrow,
                     eta=eta, sigma_a=(0.0, 0.0, 0.0), k_G=0.0)
    for theta_o in (0.0, 0.5, -1.0):
        got = furnace(prm, theta_o)
        energies = [m.lobe_energy(p, theta_o, prm) for p in range(2)]
        # eta = 2.5 gives eta' > 2 + d_eta*: t = 0, no caustic treatment, E_TRT is the raw lobe energy.
        # eta = 1.55: the notch stays (t = 1), k_G = 0 removes the glints: E_TRT is the notched energy.
        energies.append(m.lobe_energy(2, theta_o, prm) if eta > 2 else
                        m.azimuthal_integral(2, theta_o, lambda phi: np.ones_like(phi), prm))
        want = 2 * prm.s_M * sum(energies)
        np.testing.assert_allclose(got, want, rtol=1e-2)
        assert np.all(got <= 1.0)
        half = [half_h_integral(p, eta, theta_o, 0.0) for p in range(3)]
        np.testing.assert_allclose(m.lobe_energy(2, theta_o, prm)[0], half[2], rtol=1e-6)
        np.testing.assert_allclose(energies[0][0] + energies[1][0], half[0] + half[1], rtol=1e-6)


# ---------------------------------------------------------------- TRT caustic and eccentricity

def test_caustic_formulas():
    narrow = dataclasses.replace(PRM, w_c=10 * DEG, dh_M=1.0)
    for ep in (1.3, 1.55, 1.9):
        h_c, phi_c, dh, t = m.caustic(ep, narrow)
        dphi = lambda h: 4 / math.sqrt(ep ** 2 - h ** 2) - 2 / math.sqrt(1 - h ** 2)
        assert float(h_c) == pytest.approx(optimize.brentq(dphi, 1e-9, 1 - 1e-9, xtol=1e-15), abs=1e-12)
        assert float(phi_c) == pytest.approx(float(phi_raw(2, h_c, ep) - 2 * np.pi), abs=1e-12)
        d2 = (dphi(h_c + 1e-6) - dphi(h_c - 1e-6)) / 2e-6
        assert float(dh) == pytest.approx(min(1.0, 2 * math.sqrt(2 * narrow.w_c / abs(d2))), rel=1e-6)
        assert t == 1.0
    for ep, t_want in ((2.0, 1.0), (2.15, 0.5), (2.3, 0.0), (2.6, 0.0)):
        h_c, phi_c, dh, t = m.caustic(ep, PRM)
        assert (h_c, phi_c, dh) == (0.0, 0.0, PRM.dh_M) and float(t) == pytest.approx(t_want, abs=1e-12)


def test_trt_continuous_across_eta_prime_2():
    phi = np.linspace(-np.pi, np.pi, 2001)
    for theta_d in (0.0, 0.5):
        c, s = math.cos(theta_d), math.sin(theta_d)
        eta_for = lambda ep: math.sqrt(ep ** 2 * c ** 2 + s ** 2)
        lo, hi = (dataclasses.replace(PRM, eta=eta_for(2.0 + d)) for d in (-1e-7, 1e-7))
        assert m.bravais(lo.eta, theta_d)[0] < 2.0 < m.bravais(hi.eta, theta_d)[0]
        a, b = m.n_trt(theta_d, phi, lo), m.n_trt(theta_d, phi, hi)
        assert np.max(np.abs(a - b)) <= 1e-3 * np.max(a)


def test_eccentricity_circular_limit_and_eta_star_range():
    phi_h = np.linspace(-np.pi, np.pi, 37)
    assert np.array_equal(m.eta_star(1.55, 1.0, phi_h), np.full_like(phi_h, 1.55))
    theta_d, phi = np.linspace(0, 1.2, 5)[:, None], np.linspace(-0.5, 0.5, 41)
    base = m.n_trt(theta_d, phi, PRM)
    for ph in (0.3, 1.2, -2.0):
        assert np.array_equal(m.n_trt(theta_d, phi, PRM, phi_h=ph), base)
    # circular model assembled from its parts
    ep = m.bravais(1.55, theta_d)[0]
    h_c, phi_c, dh, t = m.caustic(ep, PRM)
    raw = m.n_p_roots(2, theta_d[..., None], phi[..., None], 1.55, PRM.sigma())
    n = lambda x: np.exp(-x ** 2 / (2 * PRM.w_c ** 2))
    gn = lambda x: n(x) / (math.sqrt(2 * np.pi) * PRM.w_c)
    notch = ((1 - t * n(phi - phi_c)) * (1 - t * n(phi + phi_c)))[..., None]
    glint = (t * PRM.k_G * dh)[..., None] * m.attenuation(2, h_c[..., None], 1.55, theta_d[..., None], PRM.sigma())
    np.testing.assert_allclose(base, raw * notch + glint * (gn(phi - phi_c) + gn(phi + phi_c))[..., None],
                               rtol=1e-13, atol=1e-300)
    # range for the UI ranges of eta and a, and the a <-> 1/a, phi_h <-> phi_h + pi/2 symmetry
    eta, a = np.meshgrid(np.linspace(1.3, 1.8, 26), np.linspace(0.85, 1.0, 16))
    es = m.eta_star(eta[..., None], a[..., None], phi_h)
    assert es.min() >= 1.1 and es.max() <= 2.5
    assert es.min() == pytest.approx(1.13, abs=0.01) and es.max() == pytest.approx(2.42, abs=0.01)
    np.testing.assert_allclose(m.eta_star(1.6, 0.9, phi_h), m.eta_star(1.6, 1 / 0.9, phi_h + np.pi / 2), rtol=1e-13)
    ecc = dataclasses.replace(PRM, ecc=0.85)
    assert not np.allclose(m.n_trt(0.3, phi, ecc, 0.0), m.n_trt(0.3, phi, ecc, np.pi / 2))


# ---------------------------------------------------------------- azimuthal integrals

def test_azimuthal_integral_of_one_is_lobe_energy_plus_glints():
    theta_d = np.array([0.0, 0.4, 0.9, 1.2])
    one = lambda phi: np.ones_like(phi)
    for p in (0, 1):
        np.testing.assert_allclose(m.azimuthal_integral(p, theta_d, one, PRM), m.lobe_energy(p, theta_d, PRM),
                                   rtol=1e-14)
        for td in (0.0, 0.9):
            np.testing.assert_allclose(m.lobe_energy(p, td, PRM),
                                       [half_h_integral(p, 1.55, td, s) for s in PRM.sigma_a], rtol=1e-7)
    off = dataclasses.replace(PRM, eta=2.5)    # eta' >= 2.5 > 2 + d_eta*: t = 0
    np.testing.assert_allclose(m.azimuthal_integral(2, theta_d, one, off), m.lobe_energy(2, theta_d, off),
                               rtol=1e-14)
    # glints: t k_G A_2(h_c) dh times two unit-area Gaussians, all inside [-pi, pi)
    no_glint = dataclasses.replace(PRM, k_G=0.0)
    for k_g in (1.0, 3.0):
        prm = dataclasses.replace(PRM, k_G=k_g)
        diff = m.azimuthal_integral(2, theta_d, one, prm) - m.azimuthal_integral(2, theta_d, one, no_glint)
        ep = np.array([textbook_bravais(1.55, td)[0] for td in theta_d])
        h_c = np.sqrt(np.clip((4 - ep ** 2) / 3, 0, 1))
        t_dh = np.array([float(m.caustic(e, prm)[3] * m.caustic(e, prm)[2]) for e in ep])
        a2 = m.attenuation(2, h_c[:, None], 1.55, theta_d[:, None], PRM.sigma())
        np.testing.assert_allclose(diff, 2 * k_g * t_dh[:, None] * a2, rtol=1e-10, atol=1e-300)
        assert t_dh[-1] == 0.0 and 0 < t_dh[-2] < prm.dh_M
    notched = m.azimuthal_integral(2, theta_d, one, no_glint)
    energy = m.lobe_energy(2, theta_d, PRM)
    assert np.all(notched[:-1] < energy[:-1]) and np.allclose(notched[-1], energy[-1], rtol=1e-14)


def direct_phi_quadrature(lobe, theta_d, f, prm, phi_h=0.0, n=40000):
    """Periodic midpoint rule of the pointwise n_lobe(phi) f(phi) on a fine phi grid."""
    phi = -np.pi + (np.arange(n) + 0.5) * (2 * np.pi / n)
    vals = m.n_lobe(lobe, theta_d, phi, prm, phi_h) * f(phi)[..., None]
    return vals.sum(axis=-2) * (2 * np.pi / n)


@pytest.mark.parametrize("lobe", ["R", "TT", "TRT"])
def test_azimuthal_integral_matches_pointwise_quadrature(lobe):
    f = lambda phi: 1.0 + 0.5 * np.cos(phi - 0.3) + 0.2 * np.sin(2 * phi) + 0.3 * np.exp(-(phi - 0.25) ** 2 / 0.02)
    prm = dataclasses.replace(PRM, ecc=0.9)
    for theta_d, phi_h in ((0.0, 0.0), (0.5, 0.7), (1.0, -1.3)):
        got = m.azimuthal_integral(lobe, theta_d, f, prm, n_h=1024, phi_h=phi_h)
        want = direct_phi_quadrature(lobe, theta_d, f, prm, phi_h)
        np.testing.assert_allclose(got, want, rtol=2e-4)


def test_azimuthal_integral_broadcasts_and_takes_rgb_f():
    theta_d = np.array([[0.1, 0.5], [0.8, 1.1]])
    f_rgb = lambda phi: np.stack([np.ones_like(phi), np.cos(phi) ** 2, 1 + np.sin(phi)], axis=-1)
    for p in range(3):
        got = m.azimuthal_integral(p, theta_d, f_rgb, PRM)
        assert got.shape == (2, 2, 3)
        for c in range(3):
            single = m.azimuthal_integral(p, theta_d[1, 0], lambda phi: f_rgb(phi)[..., c], PRM)
            assert got[1, 0, c] == pytest.approx(single[c], rel=1e-12)
    # per-node f: a parameter shaped like theta_d + (1,) broadcasts against the nodes
    mu = np.array([0.0, 1.0])[:, None]
    got = m.azimuthal_integral(1, np.array([0.3, 0.3]), lambda phi: np.cos(phi - mu) ** 2, PRM)
    for i in range(2):
        single = m.azimuthal_integral(1, 0.3, lambda phi: np.cos(phi - mu[i, 0]) ** 2, PRM)
        np.testing.assert_allclose(got[i], single, rtol=1e-12)


# ---------------------------------------------------------------- symmetry and absorption (docs/validation.md §2.1, §3.6)

def test_reciprocity_and_azimuthal_symmetry():
    rng = np.random.default_rng(7)
    u, v = frame()
    wi = rng.normal(size=(4000, 3)); wi /= np.linalg.norm(wi, axis=-1, keepdims=True)
    wo = rng.normal(size=(4000, 3)); wo /= np.linalg.norm(wo, axis=-1, keepdims=True)
    prm = dataclasses.replace(PRM, ecc=0.85)
    for lobe in (*LOBES, None):
        np.testing.assert_allclose(m.scattering(wi, wo, u, v, prm, lobe), m.scattering(wo, wi, u, v, prm, lobe),
                                   rtol=1e-9, atol=1e-300)
    phi = np.linspace(0, np.pi, 301)
    for lobe in LOBES:
        for td in (0.0, -0.7, 1.2):
            np.testing.assert_allclose(m.n_lobe(lobe, td, phi, prm, 0.4), m.n_lobe(lobe, td, -phi, prm, 0.4),
                                       rtol=1e-9, atol=1e-300)
            np.testing.assert_allclose(m.n_lobe(lobe, td, phi, prm, 0.4), m.n_lobe(lobe, -td, phi, prm, 0.4),
                                       rtol=1e-12, atol=1e-300)


def test_hair_angles_frame_convention():
    u, v = frame()
    w = np.cross(u, v)
    theta, phi = m.hair_angles(np.stack([u, v, w, -v]), u, v)
    np.testing.assert_allclose(theta, [np.pi / 2, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(phi[1:], [0, np.pi / 2, np.pi], atol=1e-12)
    th, ph = np.array([0.4, -1.1]), np.array([2.0, -0.5])
    t2, p2 = m.hair_angles(direction(th, ph, u, v), u, v)
    np.testing.assert_allclose(t2, th, atol=1e-12)
    np.testing.assert_allclose(p2, ph, atol=1e-12)


def test_absorption_behaviour():
    theta_d, phi = 0.3, np.linspace(-np.pi, np.pi, 361)
    sigmas = [0.0, 0.1, 0.5, 2.0, 8.0]
    prms = [dataclasses.replace(PRM, sigma_a=(s, s, s)) for s in sigmas]
    r = [m.n_lobe("R", theta_d, phi, q) for q in prms]
    assert all(np.array_equal(r[0], x) for x in r)
    for lobe in ("TT", "TRT"):
        vals = np.array([m.n_lobe(lobe, theta_d, phi, q)[:, 0] for q in prms])
        energy = np.array([m.azimuthal_integral(lobe, theta_d, lambda x: np.ones_like(x), q)[0] for q in prms])
        assert np.all(np.diff(vals, axis=0) <= 0) and np.all(np.diff(energy) < 0)
        rgb = m.n_lobe(lobe, theta_d, phi, PRM)        # sigma_a R < G < B
        big = rgb[:, 0] > 1e-12
        assert np.all(rgb[big, 0] > rgb[big, 1]) and np.all(rgb[big, 1] > rgb[big, 2])
    u, v = frame()
    rng = np.random.default_rng(3)
    wi = rng.normal(size=(500, 3)); wi /= np.linalg.norm(wi, axis=-1, keepdims=True)
    wo = direction(0.2, 0.0, u, v)
    for s in (50.0, 1000.0):
        dark = dataclasses.replace(PRM, sigma_a=(s, s, s))
        sr = m.scattering(wi, wo, u, v, dark, "R")
        assert np.all(m.scattering(wi, wo, u, v, dark, "TT") <= 1e-6 * sr.max())
        assert np.all(m.scattering(wi, wo, u, v, dark, "TRT") <= 1e-6 * sr.max())
        for p in (1, 2):
            assert np.all(m.lobe_energy(p, 0.3, dark) < 1e-6 * m.lobe_energy(0, 0.3, dark))


# ---------------------------------------------------------------- robustness (docs/validation.md §3.5)

def finite_nonneg(x):
    x = np.asarray(x)
    return bool(np.all(np.isfinite(x)) and np.all(x >= 0))


def test_stability_sweep_no_nan_inf_or_negative():
    h = np.array([-1 - 1e-4, -1, -1 + 1e-7, -0.5, 0, 0.5, 1 - 1e-7, 1, 1 + 1e-4])[:, None, None, None]
    theta = np.array([-np.pi / 2, -(np.pi / 2 - 1e-7), -0.5, 0, 0.5, np.pi / 2 - 1e-7, np.pi / 2])[:, None, None]
    sigma = np.array([0.0, 1e-8, 1.0, 50.0])[:, None]
    eta = np.array([1.3, 1.55, 1.8, 2.0, 2.5])
    for p in range(3):
        a = m.attenuation(p, h, eta, theta, sigma)
        assert a.shape == (9, 7, 4, 5) and finite_nonneg(a) and np.all(a <= 1 + 1e-12)
        ep = m.bravais(eta, theta)[0]
        assert np.all(np.isfinite(m.dphi_dh(p, h, ep))) and np.all(np.isfinite(m.phi_of_h(p, h, ep)))
    phi = np.array([0, np.pi, -np.pi, np.pi - 1e-6, -(np.pi - 1e-6), 2 * np.pi, 7 * np.pi, -13 * np.pi, 1e4, 0.33])
    for p in range(3):
        assert finite_nonneg(m.n_p_roots(p, theta, phi[:, None, None, None], eta, sigma))
    for ecc, k_g in ((1.0, 1.0), (0.85, 5.0)):
        for eta_ in (1.3, 1.55, 1.8, 2.0):
            prm = HairParams(eta=eta_, ecc=ecc, k_G=k_g, sigma_a=(0.0, 1.0, 50.0))
            for lobe in LOBES:
                assert finite_nonneg(m.n_lobe(lobe, theta, phi[:, None, None, None], prm, phi_h=1.1))
                assert finite_nonneg(m.azimuthal_integral(lobe, theta[:, 0, 0], np.cos, prm, n_h=64, phi_h=0.4)
                                     + 10.0)
                assert finite_nonneg(m.azimuthal_integral(lobe, theta[:, 0, 0], lambda x: 1 + np.cos(x), prm,
                                                          n_h=64, phi_h=0.4))
                assert finite_nonneg(m.lobe_energy(lobe, theta[:, 0, 0], prm, phi_h=0.4, n_h=64))
    # degenerate directions: along +-u, almost along u, wo = +-wi
    u, v = frame()
    dirs = np.stack([u, -u, direction(np.pi / 2 - 1e-7, 0.3, u, v), direction(-(np.pi / 2 - 1e-7), 1.0, u, v),
                     direction(0.0, 0.0, u, v), direction(0.3, np.pi, u, v)])
    wi, wo = np.broadcast_arrays(dirs[:, None], dirs[None, :])
    prm = HairParams(ecc=0.85, sigma_a=(0.0, 1.0, 50.0))
    for lobe in (*LOBES, None):
        s = m.scattering(wi, wo, u, v, prm, lobe)
        assert s.shape == (6, 6, 3) and finite_nonneg(s)
        assert finite_nonneg(m.scattering(wi, -wi, u, v, prm, lobe))


def test_float32_in_float32_out():
    td = np.linspace(0, 1, 5, dtype=np.float32)
    phi = np.linspace(-3, 3, 5, dtype=np.float32)
    assert m.bravais(1.55, td)[0].dtype == np.float32
    assert m.fresnel(1.55, 1.55, td).dtype == np.float32
    assert m.attenuation(1, td, 1.55, td, 0.5).dtype == np.float32
    for p in range(3):
        r32 = m.n_p_roots(p, td, phi, 1.55, 0.5)
        assert r32.dtype == np.float32
        np.testing.assert_allclose(r32, m.n_p_roots(p, td.astype(float), phi.astype(float), 1.55, 0.5),
                                   rtol=2e-3, atol=1e-6)
    for lobe in LOBES:
        assert m.n_lobe(lobe, td, phi, PRM).dtype == np.float32


def test_bad_input_raises_value_error_naming_the_fix():
    u, v = frame()
    with pytest.raises(ValueError, match="lobe|mode"):
        m.n_lobe("TRRT", 0.1, 0.2, PRM)
    with pytest.raises(ValueError, match="lobe|mode"):
        m.scattering(u, v, u, v, PRM, "X")
    with pytest.raises(ValueError, match="n_h"):
        m.azimuthal_integral(1, 0.1, np.cos, PRM, n_h=1)
    with pytest.raises(ValueError, match="eta"):
        m.bravais(0.9, 0.1)
    with pytest.raises(ValueError, match="finite"):
        m.n_p_roots(1, 0.1, np.nan, 1.55, 0.0)
    with pytest.raises(ValueError, match="last axis"):
        m.hair_angles(np.ones(2), u, v)
    assert issubclass(m.MarschnerError, ValueError)
