"""Numerical stress (issue 7): a seeded sweep of parameter and direction combinations over the model's
full ranges and beyond, through the numpy twins of single and multiple scattering in float32.  Zero NaN
or Inf, zero negative radiance, and radiance bounded by the light's energy times the model's largest
scattering value.

The bound: over d theta_i d phi_i the hair's integrand is s_M sum_t M_t N_t cos^2 theta_i / cos^2 theta_d
with the ratio <= 4, so L <= 2 c_j S_max P_j (single + multiple), S_max = s_M RATIO_MAX N_max /
(sqrt(2 pi) beta_min) with the azimuthal peak bound N_max = 2 + 1 / (4 (1 - 1/eta)) (TT's peak without
Fresnel loss) + 2 k_G dh_M / (sqrt(2 pi) w_c) (the glints), and P_j = int G dtheta dphi = int G dw / cos
theta the light's area in that chart (scipy quadrature).  P_j is E_j = int G dw over cos theta_j for a
narrow light off the tangent, and sqrt(pi) / lam times E_j on it: a bound in E_j alone fails there (the
closed form and the ground truth reach about 4x it with the light on the tangent and the view
opposite).  A directional light of power c_j (single scattering) gives c_j s_M M_t N_t cos theta_j /
max(cos theta_d, COS_MIN)^2 with cos theta_j <= 2 cos theta_d, so P_j = 2 / (RATIO_MAX COS_MIN) for it.
Each parameter set shades one SRBF and one directional light on the same axis: the default run covers
200,000 combinations; ``-m stress`` runs 2,000,000.  (The far-field model has no
offset h: h = +-1 does not apply.)"""
import math

import numpy as np
import pytest
from scipy import integrate, special

from hair_lookdev.precompute import closed_form, dual_scattering, tables
from hair_lookdev.precompute.directional import DirectionalLights
from hair_lookdev.precompute.params import DEG, LOBES, HairParams
from hair_lookdev.precompute.srbf import SRBFLights

F32 = np.float32
POINTS = 1000               # directions, visibilities and counts per parameter set
DIRECTIONAL_AREA = 2.0 / (closed_form.RATIO_MAX * closed_form.COS_MIN)   # P_j of a directional light (docstring)


def unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def random_params(rng):
    beta = 10.0 ** rng.uniform(math.log10(0.1), math.log10(60.0), 3) * DEG
    return HairParams(alpha_R=rng.uniform(-30, 30) * DEG, alpha_TT=rng.uniform(-30, 30) * DEG,
                      alpha_TRT=rng.uniform(-45, 45) * DEG, beta_R=beta[0], beta_TT=beta[1], beta_TRT=beta[2],
                      eta=rng.uniform(1.01, 3.0), sigma_a=tuple(rng.choice([0.0, 1e-8, 0.1, 1.0, 5.0, 50.0], 3)),
                      ecc=rng.uniform(0.5, 1.0), k_G=rng.uniform(0.0, 10.0), w_c=rng.uniform(1.0, 45.0) * DEG,
                      d_eta_star=rng.uniform(0.01, 1.0), dh_M=rng.uniform(0.0, 1.0),
                      d_f=rng.choice([0.0, rng.uniform(0, 1), 1.0]), d_b=rng.choice([0.0, rng.uniform(0, 1), 1.0]))


def random_points(rng, n):
    """Views and the light's relation to the tangent u = +z: random, along +-u, and grazing."""
    u = np.broadcast_to(np.array([0.0, 0.0, 1.0]), (n, 3))
    v = np.broadcast_to(np.array([1.0, 0.0, 0.0]), (n, 3))
    wo = unit(rng.normal(size=(n, 3)))
    kind = rng.integers(0, 4, n)
    wo[kind == 1] = (0.0, 0.0, 1.0)                          # view along the tangent
    wo[kind == 2] = (0.0, 0.0, -1.0)
    wo[kind == 3] = unit(np.column_stack([rng.normal(size=(np.sum(kind == 3), 2)),
                                          np.full(np.sum(kind == 3), 1e-4)]))   # grazing
    return u.astype(F32), v.astype(F32), wo.astype(F32)


def scattering_bound(prm):
    """S_max of the module docstring."""
    n_max = 2.0 + 1.0 / (4.0 * (1.0 - 1.0 / prm.eta)) + 2.0 * prm.k_G * prm.dh_M / (math.sqrt(2 * math.pi) * prm.w_c)
    beta_min = min(prm.beta_R, prm.beta_TT, prm.beta_TRT)
    return prm.s_M * closed_form.RATIO_MAX * n_max / (math.sqrt(2 * math.pi) * beta_min)


def chart_area(lam, theta_j):
    """P_j = int G dtheta dphi of the module docstring: int g^c(theta; theta_j, lam) 2 pi I0e(2 cos theta
    cos theta_j / lam^2) dtheta over [-pi/2, pi/2] (docs/algorithm.md §4.2's exact separation)."""
    def f(theta):
        g = math.exp(-4.0 * math.sin(0.5 * (theta - theta_j)) ** 2 / lam ** 2)
        return g * 2.0 * math.pi * special.i0e(2.0 * math.cos(theta) * max(math.cos(theta_j), 0.0) / lam ** 2)
    lo, hi = max(-0.5 * math.pi, theta_j - 12.0 * lam), min(0.5 * math.pi, theta_j + 12.0 * lam)
    points = [p for p in theta_j + lam * np.array([-2.0, -1.0, 0.0, 1.0, 2.0]) if lo < p < hi]
    return integrate.quad(f, lo, hi, points=points or None, limit=200, epsabs=0.0, epsrel=1e-8)[0]


def run_sweep(tabs, n_sets, seed=7):
    rng = np.random.default_rng(seed)
    worst, worst_point, combos = 0.0, 0.0, 0
    for _ in range(n_sets):
        prm = random_params(rng).validate()
        axis = unit(rng.normal(size=3))
        axis = rng.choice([axis, np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, -1.0])])   # light along u
        lam = float(10.0 ** rng.uniform(-3, math.log10(4.0)))
        lights = SRBFLights(axis[None].astype(F32), np.array([lam], F32), np.ones((1, 3), F32))
        u, v, wo = random_points(rng, POINTS)
        vis = rng.uniform(0.0, 1.0, (POINTS, 1)).astype(F32)
        count = rng.choice(np.array([0.0, 1e-4, 0.5, 1.0, 10.0, 500.0, 1e4], F32), (POINTS, 1))
        with np.errstate(all="ignore"):
            out = dual_scattering.shade(prm, tabs, lights, u, v, wo, vis, count)
        area = chart_area(lam, math.asin(float(np.clip(axis[2], -1.0, 1.0))))
        for name, x in out.items():
            bad = ~np.isfinite(x) | (x < 0.0)
            assert not bad.any(), (name, prm, lam, int(bad.sum()))
        total = sum(out[t] for t in LOBES + ("MS",))
        worst = max(worst, float(total.max()) / (2.0 * area * scattering_bound(prm)))
        with np.errstate(all="ignore"):
            point = closed_form.shade(prm, tabs, DirectionalLights(axis[None].astype(F32), np.zeros(1, F32),
                                                                   np.ones((1, 3), F32)), u, v, wo)
        for name, x in point.items():
            bad = ~np.isfinite(x) | (x < 0.0)
            assert not bad.any(), ("directional " + name, prm, int(bad.sum()))
        worst_point = max(worst_point, float(sum(point.values()).max()) / (DIRECTIONAL_AREA * scattering_bound(prm)))
        combos += 2 * POINTS
    return combos, worst, worst_point


@pytest.fixture(scope="module")
def tabs():
    return tables.load_or_bake()[0]


def report(combos, worst, worst_point):
    print(f"{combos} combinations: 0 NaN/Inf, 0 negative; max L / (2 c_j S_max P_j) = {worst:.3f} (SRBF), "
          f"{worst_point:.1e} (directional); bound 1")


def test_stress_sweep(tabs):
    combos, worst, worst_point = run_sweep(tabs, 100)
    report(combos, worst, worst_point)
    assert combos >= 200_000 and worst < 1.0 and worst_point < 1.0


@pytest.mark.stress
def test_stress_sweep_long(tabs):
    combos, worst, worst_point = run_sweep(tabs, 1000, seed=8)
    report(combos, worst, worst_point)
    assert worst < 1.0 and worst_point < 1.0
