"""Multiple scattering: the numpy twin (precompute/dual_scattering.py) against direct quadrature of the
docs/algorithm.md §7 definitions over the exact Marschner model (precompute/ground_truth_dual.py), the
Eq. 29 closed forms against their series, and stability over the parameter sweep."""
import itertools
import math

import numpy as np
import pytest
from scipy import integrate

from hair_lookdev.precompute import dual_scattering as ds
from hair_lookdev.precompute import ground_truth_dual as gd
from hair_lookdev.precompute import tables
from hair_lookdev.precompute.params import DEG, LOBES, HairParams
from hair_lookdev.precompute.srbf import SRBFLights

F32 = np.float32
ABSORPTIONS = ((0.1, 0.1, 0.1), (0.2455, 0.52, 1.365), (2.0, 3.0, 5.0))
ROUGHNESS = (5.0 * DEG, 7.5 * DEG, 12.0 * DEG)        # beta_R; TT and TRT follow Marschner's table
# (theta_o, theta_j, lam, n): views and lights off the cone and on it, narrow to wide SRBFs, few to many hairs
LIGHTS = ((0.2, 0.3, 0.3, 2.0), (-0.3, 0.5, 0.8, 5.0), (0.6, -0.2, 0.15, 1.0), (0.0, 0.0, 1.2, 20.0))
AZIMUTHS = (0.3, 1.8, 3.1)                        # phi_o - phi_j


@pytest.fixture(scope="module")
def tabs():
    return tables.load_or_bake()[0]


def params(sigma, beta_r=7.5 * DEG):
    return HairParams.from_marschner(beta_R=beta_r, sigma_a=sigma)


def test_half_circle_moments_match_quadrature():
    """§7.1 P^f_k, P^b_k and P^f_k + P^b_k = pi eps_k / 2 by scipy quadrature."""
    for k in range(7):
        pf = integrate.quad(lambda p: p * abs(math.cos(p / 2)) ** k, 0, math.pi)[0]
        pb = integrate.quad(lambda p: (math.pi - p) * abs(math.cos(p / 2)) ** k, 0, math.pi)[0]
        eps = integrate.quad(lambda p: abs(math.cos(p / 2)) ** k, -math.pi, math.pi)[0]
        assert ds.P_F[k] == pytest.approx(pf, abs=2e-6) and ds.P_B[k] == pytest.approx(pb, abs=2e-6)
        assert pf + pb == pytest.approx(math.pi * eps / 2, rel=1e-9)


def test_attenuations_match_the_exact_model(tabs):
    """§7.1 a_f,t and a_b,t (lobes and tables) vs h-integrals of the exact N_t.  Channels with sigma_a <= 1.4:
    error relative to E_t (the §5.2 lobe representations: TRT's main lobe is the loosest); strongly
    absorbing channels (sigma_a >= 2, E_TT < 0.03): absolute error, the series energy of §5.2 being loose
    there and the term negligible for multiple scattering."""
    worst = {t: 0.0 for t in LOBES}
    worst_dark = 0.0
    for sigma, theta, eta in itertools.product(ABSORPTIONS, (0.0, 0.4, 0.9), (1.4, 1.55, 1.8)):
        prm = HairParams(sigma_a=sigma, eta=eta)
        light = np.asarray(sigma) <= 1.4
        for t in LOBES:
            got = ds.lobe_attenuations(t, prm, tabs, F32(theta), np.asarray(sigma, F32))
            ref = gd.attenuation_reference(t, prm, theta)
            energy = ref[0] + ref[1]
            for g, r in zip(got, ref):
                err = np.abs(g - r)
                worst[t] = max(worst[t], float(np.max((err / energy)[light], initial=0.0)))
                worst_dark = max(worst_dark, float(np.max(err[~light], initial=0.0)))
    print("worst |a_twin - a_ref| / E_t:", {t: round(e, 4) for t, e in worst.items()},
          f"absorbing channels: {worst_dark:.2e} absolute")
    assert worst["R"] < 0.005 and worst["TT"] < 0.05 and worst["TRT"] < 0.16 and worst_dark < 2e-3


def test_backscatter_closed_forms_are_their_series():
    """Eq. 29 A_b: the sums over the two lowest back-scattering paths, done term by term."""
    for a_f, a_b in ((0.1, 0.05), (0.5, 0.2), (0.8, 0.15), (0.9, 0.09)):
        x = a_f * a_f
        k = np.arange(400)
        first = a_b * np.sum(x ** (k + 1))                                       # a_b sum_{i>=1} a_f^{2i}
        second = a_b ** 3 * x * np.sum((k + 1) * (k + 2) / 2 * x ** k)           # a_b^3 a_f^2 / (1 - a_f^2)^3
        att = {"R": (np.full(3, a_f), np.full(3, a_b)), "TT": (np.zeros(3), np.zeros(3)),
               "TRT": (np.zeros(3), np.zeros(3))}
        avg = ds.dual_averages(att, HairParams())
        assert avg.A_b == pytest.approx(np.full(3, first + second), rel=1e-9)
        assert np.all(avg.Delta_b == pytest.approx(HairParams().alpha_R * (1 - 2 * a_b ** 2 / (1 - x) ** 2)
                                                   + HairParams().alpha_R * (2 * (1 - x) ** 2 + 4 * x * a_b ** 2)
                                                   / (1 - x) ** 3))


def test_energy_guard_bounds_backscatter():
    """§7.2 guards: a_f + a_b scaled to 0.99, so A_b <= 0.47; empty weights fall back to plain means."""
    for a_f in np.linspace(0.0, 1.5, 31):
        att = {"R": (np.full(3, a_f), np.full(3, 1.5 - a_f)), "TT": (np.zeros(3), np.zeros(3)),
               "TRT": (np.zeros(3), np.zeros(3))}
        avg = ds.dual_averages(att, HairParams())
        assert np.all(avg.a_f + avg.a_b <= 0.99 + 1e-12) and np.all(avg.A_b <= 0.47)
        assert np.all(np.isfinite(avg.sigma_b)) and np.all(avg.sigma_b <= 1.0)
    zero = {t: (np.zeros(3), np.zeros(3)) for t in LOBES}
    avg = ds.dual_averages(zero, HairParams())
    assert np.all(avg.A_b == 0.0) and np.all(np.isfinite(avg.Delta_b))


def test_global_and_local_terms_match_quadrature(tabs):
    """§7.4-7.5 G_j, B^d_j, B^s_j (twin) vs direct quadrature of the definitions, per configuration the
    worst error over the azimuths relative to the term's largest value there."""
    worst = {"G": 0.0, "Bd": 0.0, "Bs": 0.0}
    for sigma, beta_r, (theta_o, theta_j, lam, n) in itertools.product(ABSORPTIONS[:2], ROUGHNESS[::2], LIGHTS):
        prm = params(sigma, beta_r)
        s = np.asarray(sigma, F32)
        avg = ds.dual_averages({t: ds.lobe_attenuations(t, prm, tabs, F32(theta_j), s) for t in LOBES}, prm)
        t_f, sigma_f2 = ds.forward_scattering(avg, F32(n), prm.d_f)
        twin = {"G": [], "Bd": [], "Bs": []}
        ref = {"G": [], "Bd": [], "Bs": []}
        for dphi in AZIMUTHS:
            twin["G"].append(ds.global_term(prm, tabs, F32(theta_o), F32(dphi), F32(theta_j), F32(0.0), F32(lam),
                                            s, sigma_f2, t_f))
            ref["G"].append(gd.global_reference(prm, theta_o, dphi, theta_j, 0.0, lam, sigma_f2.astype(float)))
        for name, spread in (("Bd", 0.0), ("Bs", sigma_f2)):
            twin[name].append(ds.backscatter_term(avg, F32(theta_o), F32(theta_j), F32(lam), spread))
            ref[name].append(gd.backscatter_reference(avg, theta_o, theta_j, lam, np.asarray(spread, float)))
        for name in worst:
            g, r = np.array(twin[name]), np.array(ref[name])
            assert np.all(np.isfinite(g)) and np.all(g >= 0.0)
            scale = np.max(np.abs(r), axis=0)
            weight = t_f if name == "G" else avg.A_b                  # channels the twin skips as negligible
            live = (scale > 1e-6) & (weight > ds.WEIGHT_REL * weight.max())
            if np.any(live):
                worst[name] = max(worst[name], float(np.max(np.abs(g - r)[:, live] / scale[live])))
    print("worst relative error (twin vs quadrature):", {k: round(v, 4) for k, v in worst.items()})
    assert worst["G"] < 0.12 and worst["Bd"] < 0.04 and worst["Bs"] < 0.04


def test_reference_is_converged(monkeypatch):
    """The global-term reference at its resolution agrees with 2.5x as many nodes in every direction."""
    prm = params((0.1, 0.5, 1.0))
    spread = np.array([0.01, 0.02, 0.03])
    base = gd.global_reference(prm, -0.3, 1.0, 0.5, 0.0, 0.8, spread)
    monkeypatch.setattr(gd, "N_H", 1024)
    monkeypatch.setattr(gd, "N_BOX", 128)
    monkeypatch.setattr(gd, "THETA_PANELS", 40)
    fine = gd.global_reference(prm, -0.3, 1.0, 0.5, 0.0, 0.8, spread)
    assert base == pytest.approx(fine, rel=1e-6)


def test_forward_transmittance_is_the_poisson_average():
    """§7.3 [PROP]: T_f = d_f E[a_f^N | N >= 1], sigma_f^2 = E[N | N >= 1] beta_f^2 for N ~ Poisson(n),
    against the sums over N; n -> 0 is one strand; many strands drive T_f to 0 without underflow."""
    from scipy.stats import poisson
    k = np.arange(1, 4000)
    for a_f, n in itertools.product((1e-6, 0.04, 0.5, 0.9), (0.0, 1e-4, 0.01, 0.5, 1.0, 5.0, 40.0)):
        avg = ds.DualAverages(np.full(3, a_f), np.zeros(3), np.full(3, 0.01), 0, 0, 0)
        t, s = ds.forward_scattering(avg, np.array(n), 0.7)
        if n == 0.0:
            ref_t, ref_n = a_f, 1.0
        else:
            pk = poisson.pmf(k, n)
            ref_t, ref_n = (pk * a_f ** k).sum() / pk.sum(), (pk * k).sum() / pk.sum()
        np.testing.assert_allclose(t, 0.7 * ref_t, rtol=1e-6, atol=1e-35)
        np.testing.assert_allclose(s, 0.01 * ref_n, rtol=1e-6)
    with np.errstate(all="raise"):
        avg = ds.DualAverages(np.zeros(3), np.zeros(3), np.full(3, 0.01), 0, 0, 0)
        t, s = ds.forward_scattering(avg, np.array(500.0), 0.7)
    assert np.all(t < 1e-30) and np.allclose(s, 5.0)


def light_hair_vs_dark_hair(tabs, sigma):
    """Single and multiple scattering of a point deep in a groom lit from behind-ish (V = 0.2, n = 4)."""
    rng = np.random.default_rng(3)
    wo = rng.normal(size=(64, 3)).astype(F32)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    u = np.broadcast_to(np.array([0, 0, 1], F32), wo.shape)
    v = np.broadcast_to(np.array([1, 0, 0], F32), wo.shape)
    lights = SRBFLights(np.array([[0.6, 0.0, 0.8], [0.0, 1.0, 0.0], [-0.7, 0.7, 0.0]], F32),
                        np.array([0.3, 0.8, 0.5], F32), np.ones((3, 3), F32))
    out = ds.shade(HairParams(sigma_a=sigma), tabs, lights, u, v, wo, np.full((64, 3), 0.2, F32),
                   np.full((64, 3), 4.0, F32))
    single = sum(out[t] for t in LOBES)
    return float(np.mean(single)), float(np.mean(out["MS"]))


def test_multiple_scattering_brightens_light_hair_not_dark(tabs):
    """Physical trend: MS adds a lot to light hair (sigma_a 0.1) and very little to dark hair (5)."""
    ss_light, ms_light = light_hair_vs_dark_hair(tabs, (0.1, 0.1, 0.1))
    ss_dark, ms_dark = light_hair_vs_dark_hair(tabs, (5.0, 5.0, 5.0))
    print(f"MS / SS: light {ms_light / ss_light:.2f}, dark {ms_dark / ss_dark:.3f}")
    assert ms_light > 0.5 * ss_light and ms_dark < 0.1 * ss_dark


@pytest.mark.parametrize("d_f,d_b", [(0.0, 0.0), (0.7, 0.7), (1.0, 1.0), (1.0, 0.0), (0.0, 1.0)])
def test_stable_over_the_sweep(tabs, d_f, d_b):
    """Finite, non-negative radiance over absorption, roughness, eta, the density factors, V in [0, 1]
    and hair counts 0 to 500, in float32."""
    rng = np.random.default_rng(11)
    m = 256
    wo = rng.normal(size=(m, 3)).astype(F32)
    wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    u = np.broadcast_to(np.array([0, 0, 1], F32), wo.shape)
    v = np.broadcast_to(np.array([1, 0, 0], F32), wo.shape)
    axes = rng.normal(size=(4, 3))
    axes = (axes / np.linalg.norm(axes, axis=1, keepdims=True)).astype(F32)
    axes[0] = (0.0, 0.0, 1.0)                                          # a light on the tangent pole
    lights = SRBFLights(axes, np.array([0.01, 0.1, 0.8, 2.0], F32), np.ones((4, 3), F32))
    visibility = rng.uniform(0.0, 1.0, (m, 4)).astype(F32)
    count = rng.choice(np.array([0.0, 0.5, 1.0, 10.0, 100.0, 500.0], F32), (m, 4))
    for sigma, beta_r, eta in itertools.product(((0.0, 0.0, 0.0), (0.1, 1.0, 50.0)), (0.5 * DEG, 20.0 * DEG),
                                                (1.05, 1.55, 2.8)):
        prm = HairParams.from_marschner(beta_R=beta_r, sigma_a=sigma, eta=eta, d_f=d_f, d_b=d_b)
        out = ds.shade(prm, tabs, lights, u, v, wo, visibility, count)
        for name, x in out.items():
            assert x.dtype == F32 and np.all(np.isfinite(x)) and np.all(x >= 0.0), (name, sigma, beta_r, eta, x.min())
