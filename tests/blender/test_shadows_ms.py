"""Self-shadowing (per-light deep opacity maps) and multiple scattering on the GPU: the maps against a
slab of known optical depth, visibility ordering, GLSL against the numpy twins per pixel, physical
trends, stability, and the update schedule (docs/algorithm.md §6-7, §9)."""
import itertools
import math

import numpy as np
import pytest

from hair_lookdev.addon import demo, extract, groom
from hair_lookdev.addon.render.opacity_maps import ShadowSettings
from hair_lookdev.addon.render.renderer import HairRenderer
from hair_lookdev.precompute import dual_scattering, opacity
from hair_lookdev.precompute.params import LOBES, HairParams
from hair_lookdev.precompute.srbf import SRBFLights

SIDE_VIEW = extract.look_at((2.0, 0.0, 0.0), (0.0, 0.0, 0.0))      # from +x, z up in the image


def ortho(half):
    m = np.eye(4)
    m[0, 0] = m[1, 1] = 1.0 / half
    m[2, 2], m[2, 3] = -0.2, -1.0
    return m


def light(axis, lam=0.05, amp=1.0):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return SRBFLights(axis[None], np.array([lam]), np.full((1, 3), amp))


def strands_along_y(xz, half_length, radius, points=2):
    """Straight strands along y through the points (x, z)."""
    xz = np.asarray(xz, float)
    pos = np.zeros((len(xz), points, 3))
    pos[..., 0] = xz[:, 0:1]
    pos[..., 1] = np.linspace(-half_length, half_length, points)[None]
    pos[..., 2] = xz[:, 1:2]
    offsets = np.arange(len(xz) + 1) * points
    return extract.hair_geometry(pos.reshape(-1, 3), offsets, np.full(len(xz) * points, radius))


@pytest.fixture(scope="module")
def small_maps(tabs, gpu_context):
    return HairRenderer(tabs, ShadowSettings(size=64, first_layer=0.01), ms_half_rate=False)


def test_slab_gives_the_expected_counts_and_transmittance(small_maps):
    """Five dense planes of strands facing a light on +z, at depths 0, 1.5, 3, 6, 12 first-layer depths
    behind the first: layer ends D = (1, 2, 4, 8) x 0.01 hold 1, 2, 3 and 5 planes.  Per plane (averaged
    over texels) the count is 2r/s and the optical depth (texel/s)(-ln(1 - 2r/texel))."""
    first = 0.01
    depths = np.array([0.0, 1.5, 3.0, 6.0, 12.0]) * first
    radius, half = 2e-4, 0.1
    r = small_maps
    # texel = 2R/64 with R the bounding radius; spacing s = 0.4 texel keeps every texel covered
    extent = math.sqrt(2 * half ** 2 + (0.5 * depths[-1]) ** 2) + 2 * radius
    texel = 2 * extent / 64
    s = 0.4 * texel
    xs = np.arange(-half, half + 1e-9, s)
    pos, offs = [], [0]
    for d in depths:                        # planes at z = -d, strands along y at x = xs
        for x in xs:
            pos += [(x, -half, -d), (x, half, -d)]
            offs.append(len(pos))
    geom = extract.hair_geometry(np.array(pos), np.array(offs), np.full(len(pos), radius))
    r.set_geometry(geom, key="slab")
    r.set_lighting(HairParams(), light((0, 0, 1), lam=0.01))
    maps = r.opacity_maps("slab")
    texel = maps.frame["texel"]
    assert np.all(maps.frame["ends"] == pytest.approx(first * np.array([1, 2, 4, 8])))
    data = maps.read()
    inner = slice(16, 48)                   # texels well inside the slab
    depth = data["depth"][inner, inner]
    assert np.allclose(depth, depth.mean(), atol=0.2 * first), "z0 is the first plane everywhere"
    count = data["count"][inner, inner].reshape(-1, 4).mean(axis=0)
    tau = data["tau"][inner, inner].reshape(-1, 4).mean(axis=0)
    planes = np.array([1, 2, 3, 5])
    alpha_s = 2 * radius / texel
    expect_count = planes * 2 * radius / s
    expect_tau = planes * (texel / s) * -math.log1p(-alpha_s)
    print("count", count, "expected", expect_count, "| tau", tau, "expected", expect_tau)
    np.testing.assert_allclose(count, expect_count, rtol=0.03)
    np.testing.assert_allclose(tau, expect_tau, rtol=0.03)
    np.testing.assert_allclose(np.exp(-tau), np.exp(-expect_tau), rtol=0.03)
    # the lookup: in front of the slab nothing, behind it all five planes
    grid = np.stack(np.meshgrid(np.linspace(-0.05, 0.05, 16), np.linspace(-0.05, 0.05, 16)), -1).reshape(-1, 2)
    t, n, _ = maps.lookup(0, np.column_stack([grid, np.full(len(grid), 0.02)]))
    assert np.all(t == 0.0) and np.all(n == 0.0)
    t, n, _ = maps.lookup(0, np.column_stack([grid, np.full(len(grid), -0.2)]))
    assert n.mean() == pytest.approx(expect_count[-1], rel=0.03)
    assert t.mean() == pytest.approx(expect_tau[-1], rel=0.03)
    r.drop_geometry("slab")


def test_blur_widens_with_the_light_bandwidth(small_maps):
    """§6 step 2: a thin strand's shadow spreads with D_k tan(lam/sqrt2) (D_4 = 0.08: 5 and 15 texels
    expected for lam = 0.3, 0.8) and keeps its total while the kernel stays inside the tile."""
    r = small_maps
    geom = strands_along_y([(0.0, 0.0), (0.0, -0.08)], 0.1, 2e-4)
    r.set_geometry(geom, key="blur")
    widths, totals = [], []
    for lam in (0.01, 0.3, 0.8):
        r.set_lighting(HairParams(), light((0, 0, 1), lam=lam))
        maps = r.opacity_maps("blur")
        col = maps.read()["tau"][:, 20:44, 3].mean(axis=1)       # last layer across the strand (map y = x)
        x = np.arange(col.size)
        totals.append(col.sum())
        mean = (x * col).sum() / col.sum()
        widths.append(math.sqrt((np.square(x - mean) * col).sum() / col.sum()))
    print("shadow widths (texels)", widths, "totals", totals)
    assert widths[0] < 0.5 and widths[1] == pytest.approx(5.0, rel=0.15) and widths[2] == pytest.approx(15, rel=0.15)
    assert totals[1] == pytest.approx(totals[0], rel=0.01) and totals[2] <= totals[0]
    r.drop_geometry("blur")


def render_side(renderer, lights, prm=HairParams(), shadows=True, multiple=False, size=48, half=0.2):
    renderer.set_lighting(prm, lights, multiple=multiple, shadows=shadows)
    vp, eye, pf = extract.view_from_matrices(SIDE_VIEW, ortho(half), size)
    return renderer.render(vp, eye, size, size, pf, key="pair")


def test_a_strand_behind_another_is_shadowed_only_from_the_front(small_maps):
    """Strands A (z = +0.05) and B (z = -0.05) seen from the side: a light on +z shadows B and not A;
    a light on -z shadows A and not B."""
    r = small_maps
    r.set_geometry(strands_along_y([(0.0, 0.05), (0.0, -0.05)], 0.1, 0.008), key="pair")
    size, half = 48, 0.2
    rows = {"A": int(round((0.5 - 0.05 / (2 * half)) * size - 0.5)), "B": int(round((0.5 + 0.05 / (2 * half)) * size - 0.5))}
    ratio = {}
    for side, axis in (("front", (0, 0.3, 1)), ("back", (0, 0.3, -1))):
        lit = render_side(r, light(axis, lam=0.1), shadows=True)
        free = render_side(r, light(axis, lam=0.1), shadows=False)
        for name, row in rows.items():
            got = sum(lit[t][row, size // 2, :3].sum() for t in LOBES)
            ref = sum(free[t][row, size // 2, :3].sum() for t in LOBES)
            assert ref > 0.0
            ratio[side, name] = got / ref
    print("shadowed / unshadowed:", ratio)
    assert ratio["front", "B"] < 0.2 and ratio["front", "A"] > 0.95
    assert ratio["back", "A"] < 0.2 and ratio["back", "B"] > 0.95
    r.drop_geometry("pair")


def head_scene(renderer, n_strands=4000):
    pos, offsets, radius = groom.head_groom(n_strands, points=12)
    renderer.set_geometry(extract.hair_geometry(pos, offsets, radius), key="head")
    view = extract.look_at((0.0, -0.9, 0.0), (0.0, 0.0, -0.05))
    return extract.view_from_matrices(view, ortho(0.25), 48)


THREE_LIGHTS = SRBFLights(np.array([[0.3, -0.8, 0.52], [-0.6, 0.6, 0.53], [0.0, 0.2, -0.98]]),
                          np.array([0.2, 0.6, 1.1]), np.array([[2.0, 1.8, 1.5], [0.5, 0.6, 0.9], [0.3, 0.3, 0.3]]))


@pytest.mark.parametrize("sigma,d_f,d_b", [((0.1, 0.15, 0.3), 0.7, 0.7), ((0.2455, 0.52, 1.365), 1.0, 0.4)])
def test_glsl_matches_the_numpy_twins_per_pixel(small_maps, tabs, sigma, d_f, d_b):
    """Shadows + multiple scattering at full rate: each hair pixel of a real render against the numpy
    twins fed with the read-back G-buffer and opacity maps (lookup and dual scattering)."""
    r = small_maps
    vp, eye, pf = head_scene(r)
    prm = HairParams(sigma_a=sigma, d_f=d_f, d_b=d_b)
    r.set_lighting(prm, THREE_LIGHTS)
    size = 48
    r.set_occluders(demo.sphere_triangles(groom.HEAD_RADIUS))     # the head shadows the hair
    try:
        images = r.render(vp, eye, size, size, pf, key="head")
        maps = r.opacity_maps("head")
        data = maps.read()
    finally:
        r.set_occluders(np.zeros((0, 3, 3)))
    gb = r.read_gbuffer(size, size)
    hair = gb["tangent"][..., 3] > 0
    u = gb["tangent"][hair, :3]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    n = gb["normal"][hair, :3]
    v = n - np.sum(n * u, axis=1, keepdims=True) * u
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    wo = gb["view"][hair, :3]
    p = gb["position"][hair, :3]
    cover = gb["coverage"][hair]
    front = opacity.view_depth(eye, p)
    depths = opacity.pixel_depths(cover[:, 0], opacity.pixel_mean_behind(cover[:, 0], cover[:, 2], front))
    assert np.median(depths[:, 1]) > 1e-3, "the pixels' hair lies behind their nearest strand"
    vis, count, hair_v, mesh_v = (np.stack(x, -1).astype(np.float32) for x in zip(
        *(maps.pixel_lookup(j, p, -wo, depths, data) for j in range(len(THREE_LIGHTS.lam)))))
    print(f"V in [{vis.min():.3f}, {vis.max():.3f}], n up to {count.max():.2f}, mesh V from {mesh_v.min():.3f}")
    assert hair_v.min() < 0.5 and count.max() > 1.0, "the groom shadows itself"
    assert mesh_v.min() < 0.5 and mesh_v.max() == 1.0, "the head shadows the hair behind it, not the rest"
    behind = opacity.behind_transmittance_around(gb["coverage"])[hair]
    assert behind.min() < 0.1 < 0.9 < behind.max(), "some strands have hair or the head behind them, some not"
    twin = dual_scattering.shade(prm, tabs, THREE_LIGHTS, u.astype(np.float32), v.astype(np.float32),
                                 wo.astype(np.float32), vis, count, hair=hair_v, mesh=mesh_v, behind=behind)
    alpha = 1.0 - np.exp(-gb["coverage"][hair, 0])
    for name in LOBES + ("MS",):
        got = images[name][hair, :3]
        ref = twin[name] * alpha[:, None]
        scale = np.max(ref)
        err = np.abs(got - ref)
        print(name, "max |GLSL - twin| / max", float(err.max() / scale))
        assert np.all(err <= 2e-3 * np.abs(ref) + 2e-4 * scale), name


def test_half_rate_multiple_scattering_is_close_to_full_rate(tabs, gpu_context):
    """The 2x2-block MS pass against the full-rate pass: relative RMSE over the hair pixels."""
    full = HairRenderer(tabs, ShadowSettings(size=64), ms_half_rate=False)
    half = HairRenderer(tabs, ShadowSettings(size=64), ms_half_rate=True)
    out = []
    for r in (full, half):
        vp, eye, pf = head_scene(r, 2000)
        r.set_lighting(HairParams(sigma_a=(0.1, 0.15, 0.3)), THREE_LIGHTS)
        out.append(r.render(vp, eye, 48, 48, pf, key="head")["MS"])
    mask = out[0][..., 3] > 0.5
    rel = float(np.sqrt(np.mean(np.square(out[1][mask, :3] - out[0][mask, :3]))) / np.mean(out[0][mask, :3]))
    print(f"half-rate MS relative RMSE {rel:.3f}")
    assert rel < 0.15


def test_multiple_scattering_brightens_light_hair_much_more_than_dark(small_maps):
    """On a groom: multiple scattering adds over half the (shadowed) single scattering for absorption 0.1,
    and under 15 % for absorption 5 (mostly where the single scattering is shadowed away)."""
    r = small_maps
    vp, eye, pf = head_scene(r)
    ratios = {}
    for sigma in (0.1, 5.0):
        r.set_lighting(HairParams(sigma_a=(sigma,) * 3), THREE_LIGHTS)
        img = r.render(vp, eye, 48, 48, pf, key="head")
        mask = img["R"][..., 3] > 0.5
        ss = sum(img[t][mask, :3].mean() for t in LOBES)
        ratios[sigma] = img["MS"][mask, :3].mean() / ss
    print("MS / SS on the groom:", ratios)
    assert ratios[0.1] > 0.5 and ratios[5.0] < 0.15 and ratios[0.1] > 5 * ratios[5.0]


def test_negligible_multiple_scattering_skips_the_objects_pass(small_maps, monkeypatch):
    """Light hair with densities 0.003: ms_weight is under MS_OBJECT_SKIP, the MS pass is not run (the
    layer is 0) and, forced to run, it gives under 1 % of the single scattering; at 0.7 it runs."""
    r = small_maps
    vp, eye, pf = head_scene(r)
    sigma = (0.1, 0.15, 0.3)
    r.set_lighting(HairParams(sigma_a=sigma, d_f=0.003, d_b=0.003), THREE_LIGHTS)
    img = r.render(vp, eye, 48, 48, pf, key="head")
    assert 0.0 < r.ms_skipped["head"] < dual_scattering.MS_OBJECT_SKIP
    assert np.all(img["MS"][..., :3] == 0.0)
    monkeypatch.setattr(dual_scattering, "MS_OBJECT_SKIP", 0.0)
    forced = r.render(vp, eye, 48, 48, pf, key="head")
    assert "head" not in r.ms_skipped
    mask = forced["R"][..., 3] > 0.5
    share = forced["MS"][mask, :3].mean() / sum(forced[t][mask, :3].mean() for t in LOBES)
    print(f"MS / SS when forced at densities 0.003: {share:.5f}")
    assert share < 0.01
    monkeypatch.undo()
    r.set_lighting(HairParams(sigma_a=sigma), THREE_LIGHTS)
    assert r.render(vp, eye, 48, 48, pf, key="head")["MS"][..., :3].max() > 0.0 and "head" not in r.ms_skipped


@pytest.mark.parametrize("d_f,d_b", list(itertools.product((0.0, 1.0), (0.0, 1.0))))
def test_gpu_radiance_is_finite_and_non_negative(small_maps, d_f, d_b):
    """Density factors at their limits, hair counts up to hundreds (a dense slab, thick strands)."""
    r = small_maps
    xz = [(x, z) for x in np.linspace(-0.1, 0.1, 40) for z in np.linspace(-0.1, 0.1, 150)]
    r.set_geometry(strands_along_y(xz, 0.1, 0.003), key="pair")
    for sigma in ((0.0, 0.0, 0.0), (0.1, 2.0, 50.0)):
        img = render_side(r, THREE_LIGHTS, HairParams(sigma_a=sigma, d_f=d_f, d_b=d_b), multiple=True)
        for name, x in img.items():
            assert np.all(np.isfinite(x)) and np.all(x >= 0.0), name
    maps = r.opacity_maps("pair")
    assert maps.read()["count"][..., 3].max() > 100.0
    r.drop_geometry("pair")


def test_maps_follow_geometry_and_light_directions_only(small_maps):
    """§9: parameter edits, light strengths and camera moves never rebuild the maps; new axes or
    bandwidths and a new groom do."""
    r = small_maps
    vp, eye, pf = head_scene(r)
    r.set_lighting(HairParams(), THREE_LIGHTS)
    r.render(vp, eye, 32, 32, pf, key="head")
    builds = r.counters.shadow_builds
    brighter = SRBFLights(THREE_LIGHTS.axes, THREE_LIGHTS.lam, 3.0 * THREE_LIGHTS.amp)
    for prm, lights in ((HairParams(sigma_a=(1.0, 1.0, 1.0), d_f=0.2), THREE_LIGHTS), (HairParams(), brighter)):
        r.set_lighting(prm, lights)
        r.render(vp, eye, 32, 32, pf, key="head")
    vp2, eye2, pf2 = extract.view_from_matrices(extract.look_at((0.9, 0.0, 0.1), (0, 0, 0)), ortho(0.3), 32)
    r.render(vp2, eye2, 32, 32, pf2, key="head")
    assert r.counters.shadow_builds == builds
    r.set_lighting(HairParams(), THREE_LIGHTS.rotated(np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])))
    r.render(vp, eye, 32, 32, pf, key="head")
    assert r.counters.shadow_builds == builds + 1
    head_scene(r, 300)
    r.render(vp, eye, 32, 32, pf, key="head")
    assert r.counters.shadow_builds == builds + 2


def test_light_culling_error_follows_the_dropped_power(tabs, gpu_context):
    """Culling 1 % / 5 % of the forest fit's power: the image changes by about that share (relative
    RMSE within 3x the dropped fraction), and the maps shrink with the light count."""
    import support
    from hair_lookdev.precompute import srbf
    from hair_lookdev.precompute.envmap import EnvMap
    lights = srbf.fit_srbf_cached(EnvMap.from_file(support.hdri_path("forest")), 40)[0]
    images, kept = {}, {}
    for fraction in (0.0, 0.01, 0.05):
        r = HairRenderer(tabs, ShadowSettings(size=32), cull_fraction=fraction)
        vp, eye, pf = head_scene(r, 2000)
        r.set_lighting(HairParams(sigma_a=(0.15, 0.25, 0.45)), lights)
        images[fraction] = r.render(vp, eye, 48, 48, pf, key="head")
        kept[fraction] = r.light_report
    mask = images[0.0]["R"][..., 3] > 0.5
    full = sum(images[0.0][t][mask, :3] for t in LOBES + ("MS",))
    for fraction in (0.01, 0.05):
        got = sum(images[fraction][t][mask, :3] for t in LOBES + ("MS",))
        rel = float(np.sqrt(np.mean(np.square(got - full))) / np.mean(full))
        n, given, dropped, _ = kept[fraction]
        print(f"cull {fraction}: {n} of {given} lights, {dropped:.4f} of the power dropped, rel. RMSE {rel:.4f}")
        assert n < given and dropped <= fraction and rel <= 3.0 * dropped + 1e-3
