"""Issue 7 on the GPU: the GLSL stress sweep (at least 100,000 pixel cases with per-pixel absorption,
roughness, shifts and IOR, lights and views along the tangent, bandwidths 0.001 to 4) and a long
session (parameter, groom and environment edits) with flat object counts, memory and frame time.
``-m stress`` runs the long variants."""
import gc
import statistics
import time
import tracemalloc

import numpy as np
import pytest
from render_support import shade_gbuffer

from hair_lookdev.addon import extract, groom
from hair_lookdev.addon.render.opacity_maps import ShadowSettings
from hair_lookdev.addon.render.renderer import HairRenderer
from hair_lookdev.addon.render.shading import OUTPUTS
from hair_lookdev.precompute.directional import DirectionalLights
from hair_lookdev.precompute.params import HairParams
from hair_lookdev.precompute.srbf import SRBFLights


def unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def stress_gbuffer(rng, h, w, axes):
    """Random frames and views; a tenth of the pixels with the tangent on a light axis, a tenth with the
    view along the tangent; per-pixel absorption 0-50, per-lobe shift scales -2 to 2 and width scales 0
    to 4 (beta clamped to 0.1-60 deg), IOR 1.01-3, eccentricity 0.5-1 (or the look's), glint,
    caustic-width and density scales 0-10."""
    u = unit(rng.normal(size=(h, w, 3)))
    pick = rng.random((h, w))
    u[pick < 0.1] = axes[rng.integers(0, len(axes), np.sum(pick < 0.1))]
    v = unit(np.cross(u, unit(rng.normal(size=(h, w, 3)))))
    wo = unit(rng.normal(size=(h, w, 3)))
    wo[(pick >= 0.1) & (pick < 0.2)] = u[(pick >= 0.1) & (pick < 0.2)]
    sigma = np.zeros((h, w, 4), np.float32)
    sigma[..., :3] = rng.choice(np.array([0.0, 1e-8, 0.1, 1.0, 5.0, 50.0]), (h, w, 3))
    sigma[..., 3] = 1.0
    shift = rng.uniform(-2.0, 2.0, (h, w, 3))
    width = np.where(rng.random((h, w, 3)) < 0.1, 0.0, 10.0 ** rng.uniform(np.log10(0.03), np.log10(4.0), (h, w, 3)))
    optics = np.stack([rng.uniform(1.01, 3.0, (h, w)),
                       np.where(rng.random((h, w)) < 0.3, 0.0, rng.uniform(0.5, 1.0, (h, w)))], -1)
    scatter = rng.choice(np.array([0.0, 0.5, 1.0, 3.0, 10.0], np.float32), (h, w, 4))
    return u, v, wo, dict(sigma=sigma, shift=shift, width=width, optics=optics, scatter=scatter)


def run_gpu_sweep(renderer, draws, h=200, w=256, seed=3):
    rng = np.random.default_rng(seed)
    axes = unit(rng.normal(size=(6, 3)))
    axes[0], axes[1] = (0.0, 0.0, 1.0), (0.0, 0.0, -1.0)
    amp = rng.uniform(0.0, 3.6e4, (6, 3)).astype(np.float32)
    lights = SRBFLights(axes.astype(np.float32), np.array([0.001, 0.01, 0.3, 1.0, 2.0, 4.0], np.float32), amp)
    points = DirectionalLights(axes.astype(np.float32), np.zeros(6, np.float32), amp)
    cases = 0
    for d in range(draws):
        prm = HairParams(ecc=float(rng.uniform(0.5, 1.0)), k_G=float(rng.uniform(0, 10)),
                         d_f=float(rng.choice([0.0, 1.0])), d_b=float(rng.choice([0.0, 1.0])))
        directional = d % 3 == 2                     # every third draw: the same axes as directional lights
        renderer.set_lighting(prm, points if directional else lights, multiple=not directional,
                              shadows=not directional)
        u, v, wo, strands = stress_gbuffer(rng, h, w, axes)
        images = shade_gbuffer(renderer, u, v, wo, **strands)
        for name in OUTPUTS:
            x = images[name][..., :3]
            bad = ~np.isfinite(x) | (x < 0.0)
            assert not bad.any(), (name, d, int(bad.sum()))
        cases += h * w
    return cases


def test_glsl_stress_sweep(renderer):
    cases = run_gpu_sweep(renderer, 3)
    print(f"GLSL: {cases} pixel cases x 6 lights (a third of them directional), 0 NaN/Inf, 0 negative")
    assert cases >= 150_000


@pytest.mark.stress
def test_glsl_stress_sweep_long(renderer):
    cases = run_gpu_sweep(renderer, 21, seed=4)
    print(f"GLSL: {cases} pixel cases x 6 lights (a third of them directional), 0 NaN/Inf, 0 negative")


def soak(tabs, params, grooms, environments):
    """One renderer through many edits; returns (object-count growth, traced memory growth in bytes,
    median frame time of the first and the last tenth of the parameter edits)."""
    rng = np.random.default_rng(0)
    r = HairRenderer(tabs, ShadowSettings(size=32))
    ortho = np.diag([4.0, 4.0, -0.2, 1.0])              # half extent 0.25, depth 0 .. 10
    ortho[2, 3] = -1.0
    vp, eye, pf = extract.view_from_matrices(extract.look_at((0, -0.9, 0), (0, 0, -0.05)), ortho, 32)

    def lights(k):
        axes = unit(np.random.default_rng(k).normal(size=(4, 3)))
        return SRBFLights(axes, np.array([0.1, 0.3, 0.6, 1.0]), np.ones((4, 3)))

    def new_groom(k):
        pos, offsets, radius = groom.head_groom(300, points=8, seed=k)
        r.set_geometry(extract.hair_geometry(pos, offsets, radius), key="soak")

    new_groom(0)
    r.set_lighting(HairParams(), lights(0))
    r.render(vp, eye, 32, 32, pf, key="soak")
    gc.collect()
    tracemalloc.start()
    objects0, memory0 = len(gc.get_objects()), tracemalloc.get_traced_memory()[0]
    times = []
    env = lights(0)
    for i in range(params):
        if environments and i % max(1, params // environments) == 0:
            env = lights(i + 1)
        if grooms and i % max(1, params // grooms) == 0:
            new_groom(i + 1)
        r.set_lighting(HairParams(sigma_a=tuple(rng.uniform(0, 3, 3)), beta_R=float(rng.uniform(0.02, 0.3))), env)
        t0 = time.perf_counter()
        r.render(vp, eye, 32, 32, pf, key="soak")
        times.append(time.perf_counter() - t0)
    gc.collect()
    growth = len(gc.get_objects()) - objects0
    memory = tracemalloc.get_traced_memory()[0] - memory0
    tracemalloc.stop()
    tenth = max(1, params // 10)
    gpu_objects = len(r._grooms) + len(r._maps) + len(r._targets) + len(r._shading.variants)
    return growth, memory, statistics.median(times[:tenth]), statistics.median(times[-tenth:]), gpu_objects


def check_soak(tabs, params, grooms, environments):
    growth, memory, early, late, gpu_objects = soak(tabs, params, grooms, environments)
    print(f"{params} parameter edits, {grooms} groom edits, {environments} environment changes: "
          f"{growth:+d} Python objects, {memory / 1024:+.0f} KiB traced, frame {early * 1e3:.1f} -> {late * 1e3:.1f} ms, "
          f"{gpu_objects} GPU object groups held")
    assert growth < 2000 and memory < 4 * 2 ** 20 and late < 1.5 * early + 0.005 and gpu_objects < 20


def test_long_session_stays_flat(tabs, gpu_context):
    check_soak(tabs, 200, 20, 5)


@pytest.mark.stress
def test_long_session_soak(tabs, gpu_context):
    check_soak(tabs, 1000, 100, 20)
