"""The shader's numpy twin (precompute/closed_form.py) against the brute-force ground truth.

docs/algorithm.md §15 "Lobe representation and single scattering" and "Robustness, precision":
closed form vs float64 sphere quadrature of the exact Marschner model under single SRBF lights,
float32 conditioning, the wide/narrow SRBF switch, per-node lambda', and stability sweeps.
"""
import itertools
import math

import numpy as np
import pytest

from hair_lookdev.precompute import closed_form, envmap, ground_truth, srbf, tables
from hair_lookdev.precompute.directional import DirectionalLights
from hair_lookdev.precompute.params import DEG, LOBES, HairParams
from hair_lookdev.precompute.srbf import SRBFLights

PRM = HairParams()
U = np.array([0.0, 0.0, 1.0])
V = np.array([1.0, 0.0, 0.0])
BANDWIDTHS = (0.01, 0.05, 0.1, 0.3, 0.8)

# (theta_o, theta_j, phi_o - phi_j): views and lights over the sphere with |theta_d| <= 0.8 on the
# specular cone, plus the grazing and pole cases (theta_o = 1.3, xi near +-u) reported separately.
REGULAR = [(-0.6, 0.5, 0.3), (-0.6, -0.3, 2.9), (-0.2, 0.1, 1.7), (0.0, 0.0, 3.1), (0.0, 0.4, 0.4),
           (0.2, -0.5, 2.4), (0.4, -0.2, 1.2), (0.5, 0.1, 2.9), (0.6, -0.6, 0.2), (0.3, 0.6, 2.0)]
GRAZING = [(1.3, -1.45, 0.4), (1.3, -0.6, 3.0), (0.2, 1.48, 1.0), (-0.4, -1.48, 2.5), (1.45, 1.45, 0.0),
           (-1.2, 1.3, 3.1)]
# rel-L2 budgets per lobe over the REGULAR set, by bandwidth (docs/algorithm.md §12: TT <= 8-14 %, TRT 2-15 %,
# R < 0.5 % representation + quadrature; narrow SRBFs see the representation pointwise).
BUDGET = {"R": 0.03, "TT": 0.06, "TRT": 0.15}
GRAZING_BUDGET = {"R": 0.25, "TT": 0.25, "TRT": 0.4}
# measured: cap 4 gives R 5.4 %, TRT 7.2 % at lambda 0.8 (the full rule 1.6 %, 1.5 %); cap 2 R 8.7 %, TT 6.4 %,
# TRT 17.9 % there; at lambda <= 0.3 both stay within 1.5 points of the full rule
QUALITY_BUDGET = {4: {"R": 0.07, "TT": 0.05, "TRT": 0.09}, 2: {"R": 0.11, "TT": 0.08, "TRT": 0.22}}


def direction(theta, phi):
    return np.array([math.cos(theta) * math.cos(phi), math.cos(theta) * math.sin(phi), math.sin(theta)])


@pytest.fixture(scope="module")
def tabs():
    return tables.load_or_bake()[0]


def closed_form_single(tabs, theta_o, theta_j, dphi, lam, prm=PRM, lobes=LOBES, dtype=np.float64, cap=8):
    wo, xi = direction(theta_o, 0.0), direction(theta_j, -dphi)
    lights = SRBFLights(xi[None].astype(dtype), np.array([lam], dtype), np.ones((1, 3), dtype))
    out = closed_form.shade(prm, tabs, lights, U[None].astype(dtype), V[None].astype(dtype),
                            wo[None].astype(dtype), lobes, cap)
    return {t: out[t][0] for t in lobes}


def reference_single(theta_o, theta_j, dphi, lam, lobe, prm=PRM):
    return ground_truth.srbf_reference(prm, direction(theta_j, -dphi), lam, U, V, direction(theta_o, 0.0), lobe)


def sweep_errors(tabs, configs, lam, cap=8):
    """{lobe: (rel L2 over the configs and channels, worst relative error where ref > 1 % of the max)}."""
    cf = [closed_form_single(tabs, *c, lam, cap=cap) for c in configs]
    out = {}
    for t in LOBES:
        got = np.array([c[t] for c in cf])
        ref = np.array([reference_single(*c, lam, t) for c in configs])
        big = ref > 1e-2 * ref.max()
        out[t] = (float(np.sqrt(np.sum((got - ref) ** 2) / np.sum(ref ** 2))),
                  float(np.max(np.abs(got - ref)[big] / ref[big])))
    return out


@pytest.mark.parametrize("lam", BANDWIDTHS)
def test_single_srbf_matches_ground_truth(tabs, lam):
    errors = sweep_errors(tabs, REGULAR, lam)
    print(f"\nlambda={lam}: " + "  ".join(f"{t} relL2 {e[0]:.3f} max {e[1]:.3f}" for t, e in errors.items()))
    for t, (rel_l2, _) in errors.items():
        assert rel_l2 <= BUDGET[t], f"{t} at lambda={lam}: rel L2 {rel_l2:.3f} > {BUDGET[t]}"


@pytest.mark.parametrize("cap", (4, 2))
def test_quality_caps_error_against_ground_truth(tabs, cap):
    """The Medium / Draft quality settings (at most 4 / 2 segments) against the ground truth, where the cap
    bites (bandwidths of 4 and 8 segments): within QUALITY_BUDGET, which the setting's description quotes."""
    for lam in (0.1, 0.3, 0.8):
        errors = sweep_errors(tabs, REGULAR, lam, cap)
        print(f"\ncap {cap}, lambda={lam}: " + "  ".join(f"{t} relL2 {e[0]:.3f}" for t, e in errors.items()))
        for t, (rel_l2, _) in errors.items():
            assert rel_l2 <= QUALITY_BUDGET[cap][t], f"{t} at lambda={lam}, cap {cap}: rel L2 {rel_l2:.3f}"


@pytest.mark.parametrize("lam", (0.05, 0.3))
def test_grazing_and_pole_cases_stay_bounded(tabs, lam):
    errors = sweep_errors(tabs, GRAZING, lam)
    print(f"\ngrazing lambda={lam}: " + "  ".join(f"{t} relL2 {e[0]:.3f}" for t, e in errors.items()))
    for t, (rel_l2, _) in errors.items():
        assert rel_l2 <= GRAZING_BUDGET[t]


def test_light_on_the_tangent_with_the_view_opposite(tabs):
    """The double pole (issue 7): a narrow light exactly along the tangent, the view 0, 1 and 10 mrad from
    the opposite direction, in float32 like the shader.  There cos theta_i and cos theta_d vanish together
    and the SRBF's azimuthal factor turns uniform; the summed lobes stay within -15 % / +10 % of the
    ground truth (before the pole handling of srbf_azimuthal_kappa, cosine_ratio, quadrature_window and
    the table range they were 0.31-0.48x)."""
    ratios = {}
    for lam, eps in itertools.product((0.003, 0.03), (0.0, 1e-3, 1e-2)):
        theta_o = -0.5 * math.pi + eps
        got = sum(closed_form_single(tabs, theta_o, 0.5 * math.pi, 0.0, lam, dtype=np.float32).values())
        ref = sum(reference_single(theta_o, 0.5 * math.pi, 0.0, lam, t) for t in LOBES)
        ratios[lam, eps] = float(got[0] / ref[0])
    print("\nclosed form / ground truth at the double pole: "
          + "  ".join(f"lam {lam} view {eps * 1e3:.0f} mrad: {r:.3f}" for (lam, eps), r in ratios.items()))
    assert all(0.85 <= r <= 1.1 for r in ratios.values()), ratios


def test_wide_and_narrow_paths_agree_at_the_switch(tabs):
    """§15: the wide-SRBF path (lambda > 0.5) and the narrow path agree within 3 % at lambda = 0.5."""
    below, above = 0.5, math.nextafter(0.5, 1.0)
    narrow = [closed_form_single(tabs, *c, below) for c in REGULAR + GRAZING]
    wide = [closed_form_single(tabs, *c, above) for c in REGULAR + GRAZING]
    for t in LOBES:
        a, b = np.array([n[t] for n in narrow]), np.array([w[t] for w in wide])
        rel_l2 = float(np.sqrt(np.sum((a - b) ** 2) / np.sum(b ** 2)))
        print(f"\n{t}: wide vs narrow path at lambda=0.5: rel L2 {rel_l2:.4f}")
        assert rel_l2 <= 0.03


def test_lambda_prime_per_node_beats_frozen(tabs, monkeypatch):
    """§15 (reported): lambda' at every node vs lambda' frozen at theta_j, for |theta_j| >= 1."""
    configs = [(0.3, 1.1, 0.5), (-0.2, -1.2, 2.6), (0.5, 1.3, 1.5), (0.0, -1.0, 3.0), (-1.0, 1.1, 3.0),
               (1.1, -1.0, 2.8)]
    lam = 0.3
    per_node = sweep_errors(tabs, configs, lam)
    frozen_kappa = closed_form.srbf_azimuthal_kappa

    def frozen(lam_j, cos_theta_i, cos_theta_j):
        return frozen_kappa(lam_j, np.broadcast_to(cos_theta_j, np.shape(cos_theta_i)), cos_theta_j)

    monkeypatch.setattr(closed_form, "srbf_azimuthal_kappa", frozen)
    frozen_err = sweep_errors(tabs, configs, lam)
    print("\nlambda' per node vs frozen at theta_j (rel L2): "
          + "  ".join(f"{t} {per_node[t][0]:.3f}/{frozen_err[t][0]:.3f}" for t in LOBES))
    total = sum(per_node[t][0] for t in LOBES)
    assert total <= sum(frozen_err[t][0] for t in LOBES)


def test_float32_twin_matches_float64(tabs):
    """§15: a float32 evaluation (the shader's precision) is within 1e-3 of float64, lambda in [0.01, 1.5]."""
    rng = np.random.default_rng(7)
    n = 512
    u = rng.normal(size=(n, 3)); u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(u, rng.normal(size=(n, 3))); v /= np.linalg.norm(v, axis=1, keepdims=True)
    wo = rng.normal(size=(n, 3)); wo /= np.linalg.norm(wo, axis=1, keepdims=True)
    lam = np.geomspace(0.01, 1.5, 8)
    axes = rng.normal(size=(8, 3)); axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    lights = SRBFLights(axes, lam, np.ones((8, 3)))
    hi = closed_form.shade(PRM, tabs, lights, u, v, wo)
    lo = closed_form.shade(PRM, tabs, SRBFLights(axes.astype(np.float32), lam.astype(np.float32),
                                                 np.ones((8, 3), np.float32)),
                           u.astype(np.float32), v.astype(np.float32), wo.astype(np.float32))
    for t in LOBES:
        assert lo[t].dtype == np.float32
        ref = hi[t]
        floor = 1e-4 * np.abs(ref).max()
        rel = np.abs(lo[t] - ref) / (np.abs(ref) + floor)
        print(f"\n{t}: float32 vs float64 max rel {rel.max():.2e}")
        assert rel.max() <= 1e-3


STRESS_AXES = dict(
    theta_o=(-math.pi / 2, -1.5, -0.3, 0.0, 0.7, 1.5707, math.pi / 2),
    theta_j=(-math.pi / 2, -1.0, 0.0, 0.4, 1.4, math.pi / 2),
    dphi=(0.0, 1e-6, 1.0, math.pi - 1e-6, math.pi, 7 * math.pi),
    lam=(0.005, 0.01, 0.3, 0.5, 0.51, 2.0),
)


@pytest.mark.parametrize("variant", [
    dict(), dict(sigma_a=(0.0, 0.0, 0.0)), dict(sigma_a=(20.0, 50.0, 1e-8)),
    dict(eta=1.3), dict(eta=2.0), dict(eta=1.8, ecc=0.8), dict(beta_R=0.5 * DEG, beta_TT=0.5 * DEG,
                                                             beta_TRT=0.5 * DEG),
    dict(beta_R=30 * DEG, beta_TT=30 * DEG, beta_TRT=30 * DEG), dict(k_G=5.0, w_c=10 * DEG),
])
def test_stability_sweep_finite_and_non_negative(tabs, variant):
    """§15 robustness: tangent parallel to wo or wi, grazing, extreme absorption/roughness/eta/ecc/bandwidth."""
    prm = HairParams(**variant)
    grid = np.array(list(itertools.product(*STRESS_AXES.values())))
    wo = np.stack([direction(a, 0.0) for a in grid[:, 0]])
    xi = np.stack([direction(b, -c) for b, c in grid[:, 1:3]])
    rng = np.random.default_rng(0)
    v = np.broadcast_to(V, wo.shape)
    with np.errstate(all="ignore"):
        for lam in STRESS_AXES["lam"]:
            pick = grid[:, 3] == lam
            for j in rng.choice(np.flatnonzero(pick), 8, replace=False):
                lights = SRBFLights(xi[j:j + 1], np.array([lam]), np.ones((1, 3)))
                out = closed_form.shade(prm, tabs, lights, np.broadcast_to(U, wo[pick].shape),
                                        v[pick], wo[pick])
                for t, rgb in out.items():
                    assert np.all(np.isfinite(rgb)), f"{t}: non-finite radiance for {variant}"
                    assert np.all(rgb >= 0.0), f"{t}: negative radiance for {variant}"


def directional_single(tabs, theta_o, theta_j, dphi, prm=PRM, lobes=LOBES):
    wo, d = direction(theta_o, 0.0), direction(theta_j, -dphi)
    out = closed_form.shade(prm, tabs, DirectionalLights(d[None], np.zeros(1), np.ones((1, 3))), U[None], V[None],
                            wo[None], lobes)
    return {t: out[t][0] for t in lobes}


def test_directional_light_is_the_narrow_srbf_limit(tabs):
    """A directional light of unit power equals an SRBF of unit power as lam -> 0 (same lobes)."""
    lam = 0.002
    for c in REGULAR:
        point = directional_single(tabs, *c)
        narrow = closed_form_single(tabs, *c, lam)
        for t in LOBES:
            np.testing.assert_allclose(point[t], narrow[t] / srbf.srbf_integral(lam), rtol=2e-3,
                                       atol=1e-6 * max(1.0, float(np.max(point[t]))))


def test_directional_light_matches_the_exact_model(tabs):
    """Against the exact Marschner model at the same direction (ground_truth.directional_reference): only
    the lobe representation differs, so the SRBF budgets hold pointwise."""
    got = {t: np.array([directional_single(tabs, *c)[t] for c in REGULAR]) for t in LOBES}
    for t in LOBES:
        ref = np.array([ground_truth.directional_reference(PRM, direction(th_j, -dphi)[None], np.ones(1), U, V,
                                                           direction(th_o, 0.0), t) for th_o, th_j, dphi in REGULAR])
        rel_l2 = float(np.sqrt(np.sum((got[t] - ref) ** 2) / np.sum(ref ** 2)))
        print(f"directional {t}: rel L2 {rel_l2:.3f}")
        assert rel_l2 <= BUDGET[t]


def test_directional_lights_from_a_map_keep_its_power():
    rng = np.random.default_rng(2)
    env = envmap.EnvMap(rng.gamma(0.5, 1.0, (16, 32, 3)).astype(np.float32))
    lights = DirectionalLights.from_envmap(env, 40, seed=3)
    assert len(lights) == 40 and np.all(lights.lam == 0.0)
    np.testing.assert_allclose(lights.power(), env.power(), rtol=1e-9)
    kept, dropped = lights.culled(0.2)
    assert isinstance(kept, DirectionalLights) and 0.0 < dropped <= 0.2
    np.testing.assert_allclose(kept.power() @ envmap.REC709_LUMA, (1 - dropped) * (env.power() @ envmap.REC709_LUMA))


# Backscatter views where exact TT is 0 (|phi| < 2 asin(1/eta'): 1.4 rad for eta 1.55, 0.9 for 2.2): blond
# (no absorption) and a high IOR, the light 0-0.55 rad from the view in azimuth.  One circular Gaussian at
# pi left 3.3-4.3 % (blond) and 32-40 % (eta 2.2) of the exact sum there as TT; the window leaves under 3 %
# and 7.5-8.5 % (docs/closed_form.md).
BACKSCATTER = [(0.2, -0.1, d) for d in (0.0, 0.2, 0.4, 0.55)]
LEAK_BUDGET = {"blond": 0.03, "eta 2.2": 0.10}


@pytest.mark.parametrize("name, prm", [("blond", HairParams(sigma_a=(0.0, 0.0, 0.0))),
                                       ("eta 2.2", HairParams(sigma_a=(0.0, 0.0, 0.0), eta=2.2))])
@pytest.mark.parametrize("lam", (0.05, 0.2))
def test_tt_does_not_leak_into_backscatter(tabs, name, prm, lam):
    tt = sum(closed_form_single(tabs, *c, lam, prm=prm)["TT"] for c in BACKSCATTER)
    exact = sum(reference_single(*c, lam, t, prm=prm) for c in BACKSCATTER for t in LOBES)
    assert np.all(tt <= LEAK_BUDGET[name] * exact), (tt / exact)
