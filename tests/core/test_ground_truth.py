"""Self-checks of the brute-force ground truth (docs/validation.md §3.2).

Oracles: the closed-form SRBF integral, dense midpoint sums of marschner.scattering over the sphere,
marschner.azimuthal_integral (an independent h-quadrature), the pointwise root-sum path, and environment
maps rasterised in this file with their own solid angles.
"""
import math

import numpy as np
import pytest

from hair_lookdev.precompute import ground_truth as gt
from hair_lookdev.precompute import marschner
from hair_lookdev.precompute.params import DEG, LOBES, HairParams

U = np.array([0.0, 0.0, 1.0])      # tangent
V = np.array([1.0, 0.0, 0.0])      # normal; u x v = +y
PRM = HairParams()
LUMA = np.array([0.2126, 0.7152, 0.0722])


def direction(theta, phi):
    """Unit vector with hair-frame angles (theta, phi) for the frame (U, V)."""
    theta, phi = np.broadcast_arrays(np.asarray(theta, float), np.asarray(phi, float))
    return np.stack([np.cos(theta) * np.cos(phi), np.cos(theta) * np.sin(phi), np.sin(theta)], axis=-1)


def srbf_value(w, xi, lam):
    return np.exp(-np.sum((w - xi) ** 2, axis=-1) / lam ** 2)


def latlong_map(h, w):
    """Texel-centre directions (h, w, 3) and exact texel solid angles (h, w) of a lat-long grid."""
    edges = np.linspace(0.0, math.pi, h + 1)                       # polar angle from +Z
    polar = 0.5 * (edges[:-1] + edges[1:])
    azim = (np.arange(w) + 0.5) * 2.0 * math.pi / w
    p, a = np.meshgrid(polar, azim, indexing="ij")
    dirs = np.stack([np.sin(p) * np.cos(a), np.sin(p) * np.sin(a), np.cos(p)], axis=-1)
    area = (2.0 * math.pi / w) * (np.cos(edges[:-1]) - np.cos(edges[1:]))
    return dirs, np.repeat(area[:, None], w, axis=1)


# ---------------------------------------------------------------- the quadrature grids

@pytest.mark.parametrize("lam", [0.01, 0.05, 0.3, 1.0, 5.0])
@pytest.mark.parametrize("theta_j", [-1.4, -0.3, 0.0, 0.9, 0.5 * math.pi])
def test_grid_integrates_the_srbf_alone(lam, theta_j):
    x, wx = gt.theta_rule(0.2, theta_j, lam, 0.0, 10.0, gt.THETA_ORDER << 1)      # beta = 10: no M window
    _, _, n_phi = gt.resolution(gt.azimuthal_width(lam, theta_j, x), 1)
    phi, wp = gt.periodic_trapezoid(0.7, n_phi)
    xi = direction(theta_j, 0.7)
    g = srbf_value(direction(x[:, None], phi[None, :]), xi, lam)
    total = np.einsum("i,ij,j->", wx * np.cos(x), g, wp)
    exact = math.pi * lam ** 2 * -math.expm1(-4.0 / lam ** 2)
    assert abs(total / exact - 1.0) < 1e-9


def test_theta_breaks_bracket_the_lobe_and_the_srbf():
    alpha, beta = PRM.lobe("TT")
    b = gt.theta_breaks(0.3, -0.1, 0.05, alpha, beta)
    assert np.all(np.diff(b) > 0) and b[0] >= -0.5 * math.pi and b[-1] <= 0.5 * math.pi
    assert np.any(np.isclose(b, -0.1)) and np.any(np.isclose(b, 2 * alpha - 0.3))
    assert gt.theta_breaks(0.3, 1.5, 0.01, alpha, beta).size == 0       # SRBF far outside the TT lobe


@pytest.mark.parametrize("p", [0, 1, 2])
def test_h_integral_matches_marschner_azimuthal_integral(p):
    prm = HairParams(eta=1.4, sigma_a=(0.1, 0.6, 2.0))
    theta_d = np.array([-0.9, -0.3, 0.0, 0.4, 1.1])                   # 1.1: eta'' < 1 (p-wave TIR)

    def f(phi):
        return np.exp(2.0 * (np.cos(phi - 0.8) - 1.0)) + 0.3 * np.cos(phi)

    ours = gt.inner_h(p, prm, theta_d, f, 64, 1024)
    theirs = marschner.azimuthal_integral(p, theta_d, f, prm, n_h=400)
    np.testing.assert_allclose(ours, theirs, rtol=3e-7, atol=1e-12)   # theirs: one GL panel, TIR edge at 1.1


# ---------------------------------------------------------------- the SRBF integral

def _midpoint_sphere(prm, xi, lam, wo, lobe, n):
    """Dense midpoint sum of G S cos(theta_i) over the sphere in the hair frame (dω = cos θ dθ dφ)."""
    theta = -0.5 * math.pi + (np.arange(n) + 0.5) * math.pi / n
    phi = -math.pi + (np.arange(2 * n) + 0.5) * math.pi / n
    wi = direction(theta[:, None], phi[None, :])
    s = marschner.scattering(wi, wo, U, V, prm, lobe)
    weight = srbf_value(wi, xi, lam) * np.cos(theta)[:, None] ** 2 * (math.pi / n) ** 2
    return np.einsum("ij,ijc->c", weight, s)


@pytest.mark.parametrize("lobe", LOBES)
@pytest.mark.parametrize("view", [(0.3, 0.4), (-0.9, 2.0)])
def test_wide_srbf_matches_dense_sphere_sum(lobe, view):
    # λ = 50: G within 0.2 % of 1, the constant-environment limit (midpoint error ~1e-5 from N_R's kink at φ = π).
    xi, wo = direction(0.4, -1.0), direction(*view)
    ours = gt.srbf_reference(PRM, xi, 50.0, U, V, wo, lobe)
    brute = _midpoint_sphere(PRM, xi, 50.0, wo, lobe, 360)
    np.testing.assert_allclose(ours, brute, rtol=3e-5)


@pytest.mark.parametrize("lobe,phi_j", [("R", 0.5), ("TT", math.pi - 0.4), ("TRT", 0.5)])
def test_narrow_srbf_matches_dense_sphere_sum(lobe, phi_j):
    # λ = 0.3, SRBF on the lobe: pointwise root-sum N_t on a 300 x 600 grid vs the h-integral path.
    prm = HairParams(sigma_a=(0.0, 0.5, 2.0))
    xi, wo = direction(-0.35, phi_j), direction(0.3, 0.1)
    ours = gt.srbf_reference(prm, xi, 0.3, U, V, wo, lobe)
    brute = _midpoint_sphere(prm, xi, 0.3, wo, lobe, 300)
    np.testing.assert_allclose(ours, brute, rtol=1e-6)


CASES = [  # (lam, theta_j, phi_j, theta_o, lobe, params)
    (0.01, -0.2, 0.3, 0.3, "R", {}),
    (0.01, -0.4, 2.9, 0.6, "TT", {}),
    (0.01, 0.1, 1.0, -0.2, "TRT", {}),
    (0.05, 1.3, 2.0, -1.0, "TT", dict(eta=1.3, sigma_a=(0.0, 0.0, 0.0))),
    (0.1, -0.7, 1.5, 1.05, "R", dict(eta=1.8)),
    (0.3, -1.0, 0.5, 1.05, "TRT", dict(eta=1.3, k_G=3.0)),
    (0.8, 0.0, 3.1, -0.5, "TRT", dict(sigma_a=(8.0, 8.0, 8.0))),
    (0.8, 1.5, 0.0, 1.4, "TT", dict(beta_TT=1.25 * DEG)),
]


@pytest.mark.parametrize("lam,theta_j,phi_j,theta_o,lobe,kw", CASES)
def test_doubling_changes_the_result_by_less_than_tol(lam, theta_j, phi_j, theta_o, lobe, kw):
    prm = HairParams(**kw)
    xi, wo = direction(theta_j, phi_j), direction(theta_o, 0.0)
    first, info = gt.srbf_reference(prm, xi, lam, U, V, wo, lobe, return_info=True)
    assert info[lobe]["converged"] and info[lobe]["rel_change"] < 1e-6
    finer = gt.srbf_reference(prm, xi, lam, U, V, wo, lobe, min_level=info[lobe]["level"])   # one level up
    assert np.max(np.abs(finer - first)) <= 1e-6 * np.max(np.abs(finer)) + 1e-14


@pytest.mark.parametrize("lam,theta_j,phi_j,theta_o,lobe", [
    (0.05, -0.2, 0.3, 0.3, "R"), (0.3, -0.5, 2.8, 0.6, "TT"), (0.3, 0.1, 1.0, -0.2, "TRT"),
    (1.0, -0.2, 0.3, 0.3, "TRT")])
def test_h_integral_and_pointwise_root_sum_agree(lam, theta_j, phi_j, theta_o, lobe):
    xi, wo = direction(theta_j, phi_j), direction(theta_o, 0.2)
    h = gt.srbf_reference(PRM, xi, lam, U, V, wo, lobe, tol=1e-7)
    pointwise = gt.srbf_reference(PRM, xi, lam, U, V, wo, lobe, method="phi", tol=1e-7)
    np.testing.assert_allclose(pointwise, h, rtol=1e-5)


def test_eccentric_trt_uses_the_pointwise_path_and_circular_limit_holds():
    xi, wo = direction(-0.2, 0.3), direction(0.3, 0.0)
    _, info = gt.srbf_reference(HairParams(ecc=0.9), xi, 0.1, U, V, wo, "TRT", return_info=True)
    assert info["TRT"]["method"] == "phi" and info["TRT"]["converged"]
    with pytest.raises(gt.GroundTruthError, match="method='phi'"):
        gt.srbf_reference(HairParams(ecc=0.9), xi, 0.1, U, V, wo, "TRT", method="h")


def test_sum_of_lobes_and_batch():
    xi = np.stack([direction(-0.2, 0.3), direction(0.5, 2.0)])
    wo = direction(0.3, 0.0)
    total = gt.srbf_reference(PRM, xi[0], 0.2, U, V, wo, None)
    parts = sum(gt.srbf_reference(PRM, xi[0], 0.2, U, V, wo, t) for t in LOBES)
    np.testing.assert_allclose(total, parts, rtol=1e-12)
    batch = gt.srbf_reference_batch(PRM, xi, np.array([0.2, 0.05]), U, V, wo, "TT")
    assert batch.shape == (2, 3)
    np.testing.assert_allclose(batch[1], gt.srbf_reference(PRM, xi[1], 0.05, U, V, wo, "TT"), rtol=1e-12)


# ---------------------------------------------------------------- directional lights

def _tilted_frame():
    u = np.array([0.3, -0.2, 0.9])
    u /= np.linalg.norm(u)
    v = np.cross(u, [1.0, 0.0, 0.0])
    return u, v / np.linalg.norm(v)


def test_all_texels_as_directional_lights_match_the_srbf_reference():
    dirs, area = latlong_map(128, 256)
    xi, lam = np.array([0.6, 0.0, 0.8]), 0.5
    radiance = srbf_value(dirs, xi, lam)[..., None] * np.ones(3)
    weights = (radiance * area[..., None]).reshape(-1, 3)
    u, v = _tilted_frame()
    views = np.array([[0.0, 0.6, -0.8], [-0.9, 0.1, 0.42], [0.2, -0.95, 0.24]])
    views /= np.linalg.norm(views, axis=1, keepdims=True)
    for lobe in LOBES:
        lights = gt.directional_reference(PRM, dirs.reshape(-1, 3), weights, u, v, views, lobe)
        ref = np.stack([gt.srbf_reference(PRM, xi, lam, u, v, wo, lobe) for wo in views])
        np.testing.assert_allclose(lights, ref, rtol=3e-3)


def test_directional_reference_is_a_plain_sum_and_chunking_is_invisible():
    rng = np.random.default_rng(3)
    d = rng.normal(size=(50, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    w = rng.random((50, 3))
    u, v = _tilted_frame()
    wo = np.array([0.0, 0.6, -0.8])
    s = marschner.scattering(d, wo, u, v, PRM, "TRT")
    cos = np.sqrt(1.0 - (d @ u) ** 2)
    expected = np.sum(s * w * cos[:, None], axis=0)
    np.testing.assert_allclose(gt.directional_reference(PRM, d, w, u, v, wo, "TRT", chunk=7), expected,
                               rtol=1e-12)


def _test_map():
    dirs, area = latlong_map(64, 128)
    lobes = [(np.array([0.6, 0.0, 0.8]), 0.4, np.array([3.0, 2.0, 1.0])),
             (np.array([-0.5, 0.7, -0.5]) / math.sqrt(0.99), 0.8, np.array([0.2, 0.5, 1.0]))]
    radiance = 0.05 + sum(c * srbf_value(dirs, x, lam)[..., None] for x, lam, c in lobes)
    return radiance, area, dirs


def test_sampled_lights_conserve_power_exactly():
    radiance, area, dirs = _test_map()
    total = np.sum(radiance * area[..., None], axis=(0, 1))
    for n in (1, 10, 240, 1000):
        d, w = gt.sample_directional_lights(radiance, area, dirs, n, seed=5)
        assert d.shape == (n, 3) and w.shape == (n, 3) and np.all(w >= 0)
        np.testing.assert_allclose(w.sum(axis=0), total, rtol=1e-12)
        np.testing.assert_allclose(w @ LUMA, (total @ LUMA) / n, rtol=1e-9)   # equal-power strata
    again = gt.sample_directional_lights(radiance, area, dirs, 40, seed=5)
    np.testing.assert_array_equal(again[0], gt.sample_directional_lights(radiance, area, dirs, 40, seed=5)[0])


def test_sampled_lights_error_shrinks_with_their_number():
    radiance, area, dirs = _test_map()
    u, v = _tilted_frame()
    views = np.array([[0.0, 0.6, -0.8], [-0.9, 0.1, 0.42], [0.2, -0.95, 0.24], [0.7, 0.7, 0.14]])
    views /= np.linalg.norm(views, axis=1, keepdims=True)
    ref = gt.directional_reference(PRM, dirs.reshape(-1, 3), (radiance * area[..., None]).reshape(-1, 3),
                                   u, v, views)
    errors = []
    for n in (10, 40, 240, 1000):
        err = 0.0
        for seed in range(3):
            d, w = gt.sample_directional_lights(radiance, area, dirs, n, seed=seed)
            est = gt.directional_reference(PRM, d, w, u, v, views)
            err += np.sqrt(np.sum((est - ref) ** 2) / np.sum(ref ** 2))
        errors.append(err / 3)
    assert all(a > b for a, b in zip(errors, errors[1:])), errors
    assert errors[-1] < 0.1, errors


# ---------------------------------------------------------------- bad input

def test_bad_input_raises_clear_errors():
    xi, wo = direction(0.1, 0.2), direction(0.3, 0.0)
    with pytest.raises(gt.GroundTruthError, match="unknown lobe"):
        gt.srbf_reference(PRM, xi, 0.1, U, V, wo, "TX")
    with pytest.raises(gt.GroundTruthError, match="lam"):
        gt.srbf_reference(PRM, xi, 0.0, U, V, wo, "R")
    with pytest.raises(gt.GroundTruthError, match="unit"):
        gt.srbf_reference(PRM, 2.0 * xi, 0.1, U, V, wo, "R")
    with pytest.raises(gt.GroundTruthError, match="perpendicular"):
        gt.srbf_reference(PRM, xi, 0.1, U, direction(0.5, 0.0), wo, "R")
    with pytest.raises(gt.GroundTruthError, match="weights"):
        gt.directional_reference(PRM, np.zeros((4, 3)), np.zeros((5, 3)), U, V, wo, "R")
    radiance, area, dirs = _test_map()
    with pytest.raises(gt.GroundTruthError, match=">= 0"):
        gt.sample_directional_lights(-radiance, area, dirs, 10)
    with pytest.raises(gt.GroundTruthError, match="positive integer"):
        gt.sample_directional_lights(radiance, area, dirs, 0)
    with pytest.raises(gt.GroundTruthError, match="no power"):
        gt.sample_directional_lights(0.0 * radiance, area, dirs, 10)
