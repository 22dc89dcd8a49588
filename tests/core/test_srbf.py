"""SRBF lights and the environment fit (docs/algorithm.md §4, §15 "SRBF lighting"; docs/validation.md §6).

The bundled-HDRI fits (8 maps x N in {8, 16, 32, 64}) are made once per session and cached under
.cache/ keyed by the source of precompute/ (any code change refits).
"""
import hashlib
import math
import os

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from scipy import integrate, optimize
from scipy.spatial.transform import Rotation

import support
from hair_lookdev.precompute import envmap, srbf
from hair_lookdev.precompute.envmap import EnvMap
from hair_lookdev.precompute.srbf import SRBFLights

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
RNG = np.random.default_rng(11)
LUMA = np.array([0.2126, 0.7152, 0.0722])
N_TABLE = (8, 16, 32, 64)
TEXEL = math.pi / 64                       # one texel of the 128x64 fit grid


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _gc(d, lam):
    """Circular Gaussian g^c = exp(-4 sin²(d/2)/λ²), written independently of the package."""
    return np.exp(-4.0 * np.sin(d / 2.0) ** 2 / lam ** 2)


def _integral(lam):
    return math.pi * lam ** 2 * (1.0 - math.exp(-4.0 / lam ** 2))


# ---------------------------------------------------------------- kernel identities §4.1, §4.2

def test_separation_in_hair_frame_is_exact():
    n = 20000
    u = _unit(RNG.normal(size=(n, 3)))
    v = _unit(np.cross(u, RNG.normal(size=(n, 3))))
    w = np.cross(u, v)
    lam = np.exp(RNG.uniform(math.log(0.01), math.log(1.5), n))
    xi = _unit(RNG.normal(size=(n, 3)))
    omega = _unit(xi + RNG.normal(size=(n, 3)) * lam[:, None] * RNG.uniform(0, 1.5, (n, 1)))

    def angles(d):
        return (np.arcsin(np.clip(np.sum(d * u, -1), -1, 1)),
                np.arctan2(np.sum(d * w, -1), np.sum(d * v, -1)))

    th, ph = angles(omega)
    thj, phj = angles(xi)
    keep = (np.abs(th) < 1.5) & (np.abs(thj) < 1.5)
    lam_p = lam / np.sqrt(np.cos(th) * np.cos(thj))
    separated = _gc(th - thj, lam) * _gc(ph - phj, lam_p)
    G = srbf.srbf(omega, xi, lam)
    assert (G[keep] > 1e-6).mean() > 0.5                       # most samples are inside the lobe
    assert np.abs(G - separated)[keep].max() < 1e-12


@pytest.mark.parametrize("lam", [0.01, 0.05, 0.3, 0.8, 1.5])
def test_integral_matches_quadrature(lam):
    f = lambda g: 2 * math.pi * math.sin(g) * float(                       # noqa: E731
        srbf.srbf(np.array([math.sin(g), 0.0, math.cos(g)]), np.array([0.0, 0.0, 1.0]), lam))
    value = sum(integrate.quad(f, a, b, epsabs=1e-14, epsrel=1e-12, limit=200)[0]
                for a, b in [(0, min(10 * lam, math.pi)), (min(10 * lam, math.pi), math.pi)])
    assert float(srbf.srbf_integral(lam)) == pytest.approx(value, rel=1e-6)
    assert float(srbf.srbf_integral(lam)) == pytest.approx(_integral(lam), rel=1e-12)


def test_srbf_keeps_float32():
    d = np.array([[0.0, 0.0, 1.0]], np.float32)
    assert srbf.srbf(d, d, np.float32(0.01)).dtype == np.float32


# ---------------------------------------------------------------- light set: rotation, strength

def _random_lights(n=6):
    return SRBFLights(_unit(RNG.normal(size=(n, 3))), RNG.uniform(0.05, 1.0, n),
                      RNG.uniform(0.0, 5.0, (n, 3)))


def test_mapping_rotation_maps_axes_by_R_transpose():
    """Blender's Mapping (POINT) looks up d_img = R d_world, so ξ_world = Rᵀ ξ_img (§4.4)."""
    lights = _random_lights()
    R = Rotation.from_euler("xyz", [0.3, -1.1, 2.4]).as_matrix()       # Euler 'XYZ'.to_matrix()
    world = lights.rotated(R)
    assert np.allclose(world.axes, (R.T @ lights.axes.T).T, atol=1e-14)
    d_world = _unit(RNG.normal(size=(500, 3)))
    assert np.allclose(world.radiance(d_world), lights.radiance(d_world @ R.T), rtol=1e-10)
    assert np.allclose(world.power(), lights.power()) and world.lam is lights.lam


def test_strength_scales_amplitudes_only():
    lights = _random_lights()
    assert np.allclose(lights.scaled(2.5).amp, 2.5 * lights.amp)
    assert np.allclose(lights.scaled([1, 2, 3]).amp, lights.amp * [1, 2, 3])
    assert lights.scaled(2.5).axes is lights.axes
    assert np.allclose(lights.power(), [sum(a * _integral(l) for a, l in zip(lights.amp[:, c],
                                                                            lights.lam))
                                        for c in range(3)])


# ---------------------------------------------------------------- NNLS

@pytest.mark.parametrize("seed", range(5))
def test_nnls_matches_scipy(seed):
    rng = np.random.default_rng(seed)
    M = rng.normal(size=(80, 25)) + 0.5 * rng.normal(size=(1, 25))
    y = rng.normal(size=80)
    ref, _ = optimize.nnls(M, y)
    cold = srbf.nnls_gram(M.T @ M, M.T @ y)
    warm = srbf.nnls_gram(M.T @ M, M.T @ y, np.abs(rng.normal(size=25)))
    assert np.abs(cold - ref).max() < 1e-9 and np.abs(warm - ref).max() < 1e-9


# ---------------------------------------------------------------- synthetic recovery

@pytest.mark.parametrize("seen_width, tol", [(0.0, 1e-3), (srbf.SEEN_WIDTH, 3e-3)])
def test_synthetic_recovery(seen_width, tol):
    """A map made of K known SGs is fitted back with K lobes (docs/validation.md §6): exactly by the map's
    own objective, within the SRBF convolution's approximation when fitted as the hair sees it
    (docs/fitting.md §2: blurred, then sharpened)."""
    axes = _unit(np.array([[0.3, 0.2, 0.93], [-0.7, 0.6, 0.2], [0.5, -0.8, -0.3],
                           [-0.2, -0.3, -0.93]]))
    lam = np.array([0.25, 0.4, 0.6, 0.3])
    amp = np.random.default_rng(11).uniform(1.0, 3.0, (4, 3))
    img = SRBFLights(axes, lam, amp).radiance(envmap.texel_directions(64, 128))
    lights, report = srbf.fit_srbf(img, 4, iterations=200, seen_width=seen_width)
    assert len(lights) == 4 and report.rel_l2 < tol and report.seen_l2 < tol
    for a in axes:
        assert np.degrees(np.arccos(min(1.0, (lights.axes @ a).max()))) < 0.5
    assert np.allclose(np.sort(lights.lam), np.sort(lam), rtol=tol)
    assert report.power_ratio == pytest.approx(1.0, abs=1e-3)


def test_fit_is_deterministic():
    env = EnvMap.from_file(support.hdri_path("studio"))
    a, _ = srbf.fit_srbf(env, 10, iterations=30)
    b, _ = srbf.fit_srbf(env, 10, iterations=30)
    for k in ("axes", "lam", "amp"):
        assert getattr(a, k).tobytes() == getattr(b, k).tobytes()


def test_fit_returns_unit_axes_non_negative_amplitudes_at_most_n():
    env = EnvMap.from_file(support.hdri_path("sunrise"))
    for n in (1, 2, 5):
        lights, report = srbf.fit_srbf(env, n, iterations=20)
        assert 1 <= len(lights) <= n and report.n_lights == len(lights)
        assert np.allclose(np.linalg.norm(lights.axes, axis=1), 1.0)
        assert (lights.amp >= 0).all() and (lights.lam > 0).all() and (lights.lam <= 1.5).all()
        assert np.all(np.diff(lights.amp.sum(axis=1) * srbf.srbf_integral(lights.lam)) <= 0)


@pytest.mark.parametrize("n", [0, 129, 2.5, "8"])
def test_fit_rejects_bad_light_counts(n):
    with pytest.raises(srbf.FitError, match="n_lights"):
        srbf.fit_srbf(np.ones((8, 16, 3), np.float32), n)


def test_fit_rejects_bad_settings():
    with pytest.raises(srbf.FitError, match="fit_height"):
        srbf.fit_srbf(np.ones((8, 16, 3), np.float32), 4, fit_height=3)
    with pytest.raises(srbf.FitError, match="unknown fit settings"):
        srbf.fit_srbf_cached(np.ones((8, 16, 3), np.float32), 4, colour="red")


# ---------------------------------------------------------------- cache

def test_cache_hit_corrupt_and_stale(tmp_path):
    env = EnvMap.from_file(support.hdri_path("courtyard"))
    first, r1 = srbf.fit_srbf_cached(env, 6, cache=str(tmp_path), iterations=10)
    again, r2 = srbf.fit_srbf_cached(env, 6, cache=str(tmp_path), iterations=10)
    assert not r1.cache_hit and r2.cache_hit and r2.rel_l2 == r1.rel_l2
    assert again.amp.tobytes() == first.amp.tobytes()
    path = srbf.cache_path(env, 6, cache=str(tmp_path), iterations=10)
    assert os.path.isfile(path) and len(os.listdir(tmp_path)) == 1      # atomic: no temp left

    with open(path, "wb") as f:                                         # corrupt -> refit
        f.write(b"PK\x03\x04 garbage")
    lights, r3 = srbf.fit_srbf_cached(env, 6, cache=str(tmp_path), iterations=10)
    assert not r3.cache_hit and lights.amp.tobytes() == first.amp.tobytes()
    assert srbf.fit_srbf_cached(env, 6, cache=str(tmp_path), iterations=10)[1].cache_hit

    with np.load(path) as z:                                            # stale version -> refit
        fields = dict(z)
    fields["version"] = np.array(srbf.FIT_VERSION - 1)
    with open(path, "wb") as f:
        np.savez(f, **fields)
    assert not srbf.fit_srbf_cached(env, 6, cache=str(tmp_path), iterations=10)[1].cache_hit
    assert srbf.fit_srbf_cached(env, 6, cache=str(tmp_path), iterations=10)[1].cache_hit

    other = srbf.cache_path(env, 7, cache=str(tmp_path), iterations=10)
    assert other != path != srbf.cache_path(env, 6, cache=str(tmp_path), iterations=11)
    assert srbf.cache_path(env, 6, cache=str(tmp_path)) == srbf.cache_path(
        env, 6, cache=str(tmp_path), iterations=100)                    # defaults are completed


def test_cache_key_follows_content():
    img = RNG.uniform(0.5, 1.5, (16, 32, 3)).astype(np.float32)
    a = srbf.cache_path(img, 4)
    img2 = img.copy()
    img2[3, 4, 1] += 0.25
    assert srbf.cache_path(img2, 4) != a and srbf.cache_path(img.copy(), 4) == a


# ---------------------------------------------------------------- bundled HDRIs

def _source_hash():
    h = hashlib.sha256()
    for name in ("envmap.py", "srbf.py", "cache.py"):
        h.update(open(os.path.join(ROOT, "precompute", name), "rb").read())
    return h.hexdigest()[:16]


@pytest.fixture(scope="module")
def hdri_fits():
    cache = os.path.join(ROOT, ".cache", "srbf_test_fits", _source_hash())
    fits = {}
    for name in support.HDRI_NAMES:
        env = EnvMap.from_file(support.hdri_path(name))
        fits[name] = (env, {n: srbf.fit_srbf_cached(env, n, cache=cache) for n in N_TABLE})
    print("\nSRBF fit of the bundled HDRIs (128x64 grid): rel-L2 / log-RMSE / power ratio / s")
    print("map        " + "".join(f"{'N=%d' % n:>27}" for n in N_TABLE))
    for name, (_, by_n) in fits.items():
        print(f"{name:10s} " + "".join(f"  {r.rel_l2:.4f} {r.log_rmse:.3f} {r.power_ratio:.3f}"
                                       f" {r.seconds:4.1f}" for _, r in by_n.values()))
    return fits


def _brightest_fit_texels(env, within=0.05):
    """Directions of the 128x64 texels (8x8 blocks, solid-angle weights) whose luminance is within
    5 % of the brightest: one texel on sun maps, the plateau of the open sky on courtyard."""
    h, w = env.radiance.shape[:2]
    z = np.cos(np.pi * np.arange(h + 1) / h)
    omega = (z[:-1] - z[1:])[:, None, None]
    lum = (env.radiance.astype(np.float64) * omega) @ LUMA
    f = h // 64
    blocks = lum.reshape(64, f, 128, f).sum(axis=(1, 3)) / omega.reshape(64, f).sum(axis=1)[:, None]
    r, c = np.nonzero(blocks >= (1.0 - within) * blocks.max())
    return envmap.uv_to_direction((c + 0.5) / 128, 1 - (r + 0.5) / 64)


@pytest.mark.parametrize("name", support.HDRI_NAMES)
def test_the_fit_is_brightest_where_the_map_is(hdri_fits, name):
    """The fitted map's brightest direction (among a grid of a quarter texel and the lobes' axes, so that
    no narrow lobe falls between grid points) lies within two fit texels of the map's brightest texels.
    (The brightest single lobe need not: the fit as a hair sees it sharpens the lobes of an extended sky,
    docs/fitting.md §2, and a narrow one of modest power can have the largest amplitude.)"""
    env, by_n = hdri_fits[name]
    targets = _brightest_fit_texels(env)
    grid = envmap.texel_directions(256, 512).reshape(-1, 3)
    for n, (lights, _) in by_n.items():
        dirs = np.concatenate([grid, lights.axes])
        peak = dirs[int(np.argmax(lights.radiance(dirs) @ LUMA))]
        angle = math.acos(min(1.0, float((targets @ peak).max())))
        assert angle <= 2 * TEXEL, (name, n, math.degrees(angle))


@pytest.mark.parametrize("name", support.HDRI_NAMES)
def test_power_is_preserved(hdri_fits, name):
    env, by_n = hdri_fits[name]
    h, w = env.radiance.shape[:2]
    z = np.cos(np.pi * np.arange(h + 1) / h)
    map_power = np.einsum("h,hwc->", (2 * math.pi / w) * (z[:-1] - z[1:]),
                          env.radiance.astype(np.float64))
    for n, (lights, report) in by_n.items():
        fit_power = sum(float(a.sum()) * _integral(l) for a, l in zip(lights.amp, lights.lam))
        assert fit_power / map_power == pytest.approx(1.0, abs=0.05), (name, n)
        assert report.power_ratio == pytest.approx(fit_power / map_power, rel=1e-6)


@pytest.mark.parametrize("name", support.HDRI_NAMES)
def test_error_decreases_with_n(hdri_fits, name):
    reports = [r for _, r in hdri_fits[name][1].values()]
    for a, b in zip(reports, reports[1:]):
        assert b.rel_l2 < a.rel_l2 and b.log_rmse < a.log_rmse, (name, a, b)
    assert all(len(lights) <= n for n, (lights, _) in hdri_fits[name][1].items())


def test_cached_fits_hit(hdri_fits):
    env, by_n = hdri_fits["forest"]
    cache = os.path.join(ROOT, ".cache", "srbf_test_fits", _source_hash())
    lights, report = srbf.fit_srbf_cached(env, 8, cache=cache)
    assert report.cache_hit and lights.amp.tobytes() == by_n[8][0].amp.tobytes()


IMAGE_BUDGET = 0.045                        # fit-only rel. RMSE of the hair at 40 lights, forest at 64x128


def test_fit_as_the_hair_sees_it_lowers_the_image_error():
    """Issue 16 (docs/fitting.md §4): the exact model under the 40-light fit of forest against the exact
    model under the map, at groom-like shading points: fitting the map as the hair sees it (blurred by
    SEEN_WIDTH) keeps the error under IMAGE_BUDGET, which the map's own objective exceeds (about 0.07
    against 0.03 here); both keep the power."""
    from hair_lookdev.precompute import ground_truth
    from hair_lookdev.precompute.params import HairParams
    prm, (u, v, wo) = HairParams(), support.groom_like_frames(32)
    env = EnvMap.from_file(support.hdri_path("forest")).downsample(64, 128)
    power = (env.radiance * env.solid_angles[..., None]).reshape(-1, 3)
    ref = ground_truth.directional_reference(prm, env.directions.reshape(-1, 3), power, u, v, wo)

    def image_error(seen_width):
        lights, report = srbf.fit_srbf(env, 40, seen_width=seen_width)
        assert report.power_ratio == pytest.approx(1.0, abs=1e-3)
        got = ground_truth.directional_reference(prm, *lights.directional_samples(), u, v, wo)
        return float(np.sqrt(np.mean((got - ref) ** 2)) / np.mean(ref)), report

    new, report = image_error(srbf.SEEN_WIDTH)
    old, old_report = image_error(0.0)
    print(f"forest, 40 lights: image error {old:.4f} (map objective) -> {new:.4f} (as the hair sees it); "
          f"seen rel L2 {old_report.seen_l2:.4f} -> {report.seen_l2:.4f}")
    assert new < IMAGE_BUDGET < old and report.seen_l2 < old_report.seen_l2


def test_seen_blur_keeps_the_power_and_constants():
    """The blur of docs/fitting.md §2 spreads each texel's power: ∫ seen dω = ∫ L dω for any map, and a
    constant map stays constant within 1 % (the spread per row varies near the poles)."""
    w = envmap.texel_solid_angles(32, 64).reshape(-1)
    img = np.random.default_rng(2).uniform(0.0, 1.0, (32 * 64, 3)) ** 8
    out = srbf.seen(img, (32, 64), srbf.SEEN_WIDTH)
    np.testing.assert_allclose(w @ out, w @ img, rtol=1e-12)
    np.testing.assert_allclose(srbf.seen(np.ones((32 * 64, 1)), (32, 64), 0.3), 1.0, rtol=1e-2)


def test_culling_drops_only_the_weakest_lights():
    """SRBFLights.culled: the kept lights keep their order, the dropped power is the smallest lights'
    and within the fraction; 0 keeps all; a bad fraction is a clear error."""
    rng = np.random.default_rng(5)
    axes = rng.normal(size=(20, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    lights = SRBFLights(axes, rng.uniform(0.05, 1.0, 20), rng.uniform(0.0, 2.0, (20, 3)) ** 4)
    power = (lights.amp @ np.array([0.2126, 0.7152, 0.0722])) * srbf.srbf_integral(lights.lam)
    for fraction in (0.0, 0.01, 0.05, 0.2):
        kept, dropped = lights.culled(fraction)
        assert dropped <= fraction + 1e-12
        mask = np.isin(lights.lam, kept.lam)
        assert np.array_equal(kept.axes, lights.axes[mask])
        if (~mask).any():
            assert power[~mask].max() <= power[mask].min()
            assert dropped == pytest.approx(power[~mask].sum() / power.sum())
    assert len(lights.culled(0.0)[0].lam) == 20
    with pytest.raises(ValueError, match="cull fraction"):
        lights.culled(1.5)


def test_fit_to_a_target_error_takes_the_fewest_lights(tmp_path):
    """The smallest count of the ladder whose fit meets the target (its error as the hair sees it,
    FitReport.seen_l2), the most when none does; 0 = fixed."""
    env = EnvMap.from_file(support.hdri_path("courtyard")).downsample(64, 128)
    errors = {n: srbf.fit_srbf_cached(env, n, cache=str(tmp_path), iterations=20)[1].seen_l2
              for n in srbf.FIT_LADDER + (40,)}
    target = 0.5 * (errors[16] + errors[32])                 # between the 16- and the 32-light fits
    assert errors[16] > target >= errors[32]
    lights, report = srbf.fit_srbf_to_error(env, target, 40, cache=str(tmp_path), iterations=20)
    assert report.n_requested == 32 and report.seen_l2 <= target
    _, report = srbf.fit_srbf_to_error(env, 1e-6, 40, cache=str(tmp_path), iterations=20)
    assert report.n_requested == 40                          # unreachable: the most lights allowed
    _, report = srbf.fit_srbf_to_error(env, 0.0, 12, cache=str(tmp_path), iterations=20)
    assert report.n_requested == 12                          # no target: exactly the count asked for
    with pytest.raises(ValueError, match="target fit error"):
        srbf.fit_srbf_to_error(env, -0.1, 40)


def test_full_cache_disk_costs_a_warning_and_leaves_no_partial_file(tmp_path, monkeypatch):
    """ENOSPC while the fit cache is written: the fit is returned, a warning says why, no file is left."""
    import errno
    env = EnvMap.from_file(support.hdri_path("city")).downsample(32, 64)

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")
    monkeypatch.setattr(os, "replace", full)
    with pytest.warns(RuntimeWarning, match="No space left"):
        lights, report = srbf.fit_srbf_cached(env, 6, cache=str(tmp_path), iterations=10)
    assert len(lights.lam) > 0 and not report.cache_hit
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("height", [
    2048, pytest.param(8192, marks=pytest.mark.stress)])     # 4096 x 2048 by default; 16384 x 8192 with -m stress
def test_huge_map_with_a_bright_sun_fits(height):
    """A large map (16K with -m stress, about 1.6 GB as float32) with a sun of 100,000: the fit runs on
    its area-correct downsampled grid, keeps the power and puts a light on the sun."""
    env = np.full((height, 2 * height, 3), 0.5, np.float16)
    sun = envmap.direction_to_uv(np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81]))
    r, c = int((1.0 - sun[1]) * height), int(sun[0] * 2 * height)
    env[r - 2:r + 2, c - 2:c + 2] = 65000.0                  # float16's largest finite values ...
    env = EnvMap.from_array(env.astype(np.float32) * np.float32(100000.0 / 65000.0))   # ... scaled to 100,000
    lights, report = srbf.fit_srbf(env, 12)
    print(f"{2 * height}x{height}: {report.seconds:.1f} s, rel L2 {report.rel_l2:.3f}, power {report.power_ratio:.4f}")
    assert np.all(np.isfinite(lights.amp)) and abs(report.power_ratio - 1.0) < 0.02
    brightest = lights.axes[np.argmax(lights.amp.sum(-1))]
    assert brightest @ (np.array([0.3, -0.5, 0.81]) / np.linalg.norm([0.3, -0.5, 0.81])) > 0.99


@settings(max_examples=12, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(1, 3), st.integers(0, 2 ** 31 - 1), st.floats(0.0, 10.0), st.integers(1, 12))
def test_prop_fit_of_any_positive_map(k, seed, floor, n):
    """Property: any map of k random SGs over a constant floor fits to unit axes, amplitudes >= 0,
    bandwidths in range, at most n lights, a finite error no worse than no light at all (NNLS may keep 0)
    and the power kept within 5 %."""
    rng = np.random.default_rng(seed)
    truth = SRBFLights(_unit(rng.normal(size=(k, 3))), rng.uniform(0.05, 1.0, k), rng.uniform(0.1, 1e4, (k, 3)))
    img = (truth.radiance(envmap.texel_directions(16, 32)) + floor).astype(np.float32)
    lights, report = srbf.fit_srbf(img, n, iterations=15)
    assert 1 <= len(lights) <= n and np.allclose(np.linalg.norm(lights.axes, axis=1), 1.0, atol=1e-5)
    assert np.all(lights.amp >= 0) and np.all((lights.lam > 0) & (lights.lam <= 1.5))
    assert np.isfinite(report.rel_l2) and report.rel_l2 <= 1.0 + 1e-6
    assert report.power_ratio == pytest.approx(1.0, abs=0.05)


def test_near_duplicate_lights_merge_and_keep_their_power():
    """Five near copies (axes 0.05 lam apart, bandwidths 5 % off) of twenty lights merge away; power is
    kept exactly and the radiance field moves by well under 1 %; distinct lights are left alone."""
    rng = np.random.default_rng(4)
    axes = rng.normal(size=(20, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    base = SRBFLights(axes, rng.uniform(0.1, 0.5, 20), rng.uniform(0.5, 2.0, (20, 3)))
    assert base.merged()[1] == 0
    pick = np.arange(5)
    side = np.cross(axes[pick], [0.0, 0.0, 1.0])
    side /= np.linalg.norm(side, axis=1, keepdims=True)
    near = axes[pick] + 0.05 * base.lam[pick, None] * side
    copies = SRBFLights(near / np.linalg.norm(near, axis=1, keepdims=True), 1.05 * base.lam[pick],
                        0.5 * base.amp[pick])
    both = SRBFLights(*(np.concatenate([getattr(base, k), getattr(copies, k)]) for k in ("axes", "lam", "amp")))
    merged, count = both.merged()
    assert count == 5 and len(merged) == 20
    np.testing.assert_allclose(merged.power(), both.power(), rtol=1e-12)
    dirs = envmap.texel_directions(64, 128).reshape(-1, 3)
    w = envmap.texel_solid_angles(64, 128).reshape(-1)[:, None]
    a, b = both.radiance(dirs), merged.radiance(dirs)
    rel = float(np.sqrt(np.sum(w * (a - b) ** 2) / np.sum(w * a ** 2)))
    print(f"merging 5 near-duplicates moves the radiance by {rel:.4f} relative L2")
    assert rel < 0.01


def test_directional_duplicates_merge_exactly():
    from hair_lookdev.precompute.directional import DirectionalLights
    axes = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    lights = DirectionalLights(axes, np.zeros(3), np.array([[1.0, 1.0, 1.0], [2.0, 0.0, 0.0], [0.5, 0.5, 0.5]]))
    merged, count = lights.merged()
    assert count == 1 and isinstance(merged, DirectionalLights)
    np.testing.assert_allclose(merged.amp[0], [1.5, 1.5, 1.5])
    np.testing.assert_allclose(merged.axes[0], [0.0, 0.0, 1.0])


def _hot_texel_map(seed, exponent, floor, height=64):
    """A 2:1 map of floor radiance with one texel of 10^exponent at a random place (a point-like sun)."""
    rng = np.random.default_rng(seed)
    img = np.full((height, 2 * height, 3), floor, np.float32)
    img[rng.integers(1, height - 1), rng.integers(0, 2 * height)] = np.float32(10.0 ** exponent)
    return img


@pytest.mark.parametrize("floor,exponent,n", [(0.0, 3, 8), (0.1, 10, 8), (0.0, 30, 2), (0.0, 7, 16)])
def test_a_single_hot_texel_fits(floor, exponent, n):
    """A black map with one lamp texel, or a dim one whose power is 99.99 % in a texel of 1e10: the
    rest of the map is negligible, its lobes are all dropped, and the fit returns the source's light
    (before, the final solve of no lobes divided by zero)."""
    lights, report = srbf.fit_srbf(_hot_texel_map(0, exponent, floor), n)
    assert 1 <= len(lights) <= n and np.all(np.isfinite(lights.amp)) and np.all(np.isfinite(lights.axes))
    assert report.power_ratio == pytest.approx(1.0, abs=2e-3)


@pytest.mark.parametrize("examples", [12, pytest.param(1000, marks=pytest.mark.stress)])
def test_prop_hot_texel_maps_never_fail(examples):
    """Property over hostile maps: one texel of 1e2-1e30 on a floor of 0-1 (a sun stored at any
    intensity), any light count 1-16: no exception, finite lights, the power kept within 2e-3."""
    @settings(max_examples=examples, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow])
    @given(st.integers(0, 2 ** 31 - 1), st.floats(2.0, 30.0), st.sampled_from([0.0, 1e-3, 0.1, 1.0]),
           st.integers(1, 16))
    def check(seed, exponent, floor, n):
        lights, report = srbf.fit_srbf(_hot_texel_map(seed, exponent, floor, 32), n, iterations=15)
        assert 1 <= len(lights) <= n and np.all(np.isfinite(lights.amp))
        assert report.power_ratio == pytest.approx(1.0, abs=2e-3)
    check()
