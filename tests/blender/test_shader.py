"""The GLSL closed form against its numpy twin and against the ground truth (background bpy, llvmpipe).

The shading pass is driven with G-buffers made in numpy (known tangents, axes and view directions per
pixel), so these tests isolate the shader math from rasterisation (docs/validation.md §3.4, §3.9).
"""
import dataclasses

import numpy as np
import pytest
import support
from render_support import shade_gbuffer

from hair_lookdev.addon.render.gpu_util import ShaderCompileError, compile_shader
from hair_lookdev.precompute import closed_form, dual_scattering, envmap, ground_truth, srbf
from hair_lookdev.precompute.params import DEG, LOBES, HairParams
from hair_lookdev.precompute.directional import DirectionalLights
from hair_lookdev.precompute.srbf import SRBFLights

RTOL = 1e-3                    # float32 tolerance where the radiance is not tiny (> 1e-3 of the max)


def unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def random_gbuffer(rng, h, w):
    u = unit(rng.normal(size=(h, w, 3)))
    u[0, :4] = (0.0, 0.0, 1.0)                  # view and lights along the tangent below
    v = unit(np.cross(u, unit(rng.normal(size=(h, w, 3)))))
    wo = unit(rng.normal(size=(h, w, 3)))
    wo[0, 0] = u[0, 0]
    wo[0, 1] = -u[0, 1]
    return u, v, wo


def compare(gpu_images, twin, mask=None):
    worst = {}
    for t in LOBES:
        got = gpu_images[t][..., :3].reshape(-1, 3)
        ref = twin[t].reshape(-1, 3)
        big = np.abs(ref) > 1e-3 * np.abs(ref).max()
        assert np.all(np.isfinite(got)) and np.all(got >= 0.0)
        worst[t] = float(np.max(np.abs(got - ref)[big] / np.abs(ref)[big]))
    return worst


@pytest.mark.parametrize("variant", [dict(), dict(ecc=0.85), dict(eta=1.3, sigma_a=(0.0, 0.05, 3.0)),
                                     dict(beta_R=2 * DEG, beta_TT=1 * DEG, beta_TRT=4 * DEG, k_G=3.0)])
def test_glsl_matches_numpy_twin(renderer, tabs, variant):
    """The test that proves the shader is the math: per pixel, float32 tolerance."""
    rng = np.random.default_rng(11)
    h, w = 24, 32
    u, v, wo = random_gbuffer(rng, h, w)
    n = 12
    axes = unit(rng.normal(size=(n, 3)))
    axes[0] = (0.0, 0.0, 1.0)
    lights = SRBFLights(axes.astype(np.float32), np.geomspace(0.01, 1.5, n).astype(np.float32),
                        rng.uniform(0.1, 3.0, (n, 3)).astype(np.float32))
    prm = HairParams(**variant)
    renderer.set_lighting(prm, lights)
    images = shade_gbuffer(renderer, u, v, wo)
    twin = closed_form.shade(prm, tabs, lights, *(a.reshape(-1, 3) for a in (u, v, wo)))
    worst = compare(images, twin)
    print(f"\n{variant}: GLSL vs numpy twin max rel " + "  ".join(f"{t} {e:.1e}" for t, e in worst.items()))
    assert max(worst.values()) <= RTOL


def test_directional_lights_in_chunks_match_numpy_twin(renderer, tabs):
    """300 directional lights: the point-lobe variant, shaded in three uniform-buffer chunks over one
    G-buffer (alpha from the first only), per pixel against the twin."""
    rng = np.random.default_rng(12)
    h, w = 16, 24
    u, v, wo = random_gbuffer(rng, h, w)
    n = 300
    lights = DirectionalLights(unit(rng.normal(size=(n, 3))).astype(np.float32), np.zeros(n, np.float32),
                               rng.uniform(0.0, 0.05, (n, 3)).astype(np.float32))
    prm = HairParams(ecc=0.9)
    with pytest.raises(ValueError, match="at most 128 SRBF lights"):
        renderer.set_lighting(prm, lights)
    renderer.set_lighting(prm, lights, multiple=False, shadows=False)
    images = shade_gbuffer(renderer, u, v, wo)
    twin = closed_form.shade(prm, tabs, lights, *(a.reshape(-1, 3) for a in (u, v, wo)))
    worst = compare(images, twin)
    print("\ndirectional, 3 chunks: GLSL vs numpy twin max rel " + "  ".join(f"{t} {e:.1e}" for t, e in worst.items()))
    assert max(worst.values()) <= RTOL
    for t in LOBES:
        np.testing.assert_allclose(images[t][..., 3], 1.0)


@pytest.mark.parametrize("cap", (4, 2))
def test_quality_segment_caps_match_numpy_twin(renderer, tabs, cap):
    """The Medium and Draft quality variants (at most 4 / 2 quadrature segments) are the twin's cap."""
    rng = np.random.default_rng(13)
    u, v, wo = random_gbuffer(rng, 16, 24)
    n = 8
    lights = SRBFLights(unit(rng.normal(size=(n, 3))).astype(np.float32), np.geomspace(0.02, 1.2, n).astype(np.float32),
                        rng.uniform(0.1, 3.0, (n, 3)).astype(np.float32))
    renderer.set_lighting(HairParams(), lights, multiple=False, shadows=False)
    renderer.segment_cap = cap
    try:
        images = shade_gbuffer(renderer, u, v, wo)
    finally:
        renderer.segment_cap = 8
    flat = [a.reshape(-1, 3) for a in (u, v, wo)]
    worst = compare(images, closed_form.shade(HairParams(), tabs, lights, *flat, cap=cap))
    full = closed_form.shade(HairParams(), tabs, lights, *flat)
    assert max(worst.values()) <= RTOL
    assert any(not np.allclose(images[t][..., :3].reshape(-1, 3), full[t], rtol=1e-3) for t in LOBES)


def test_mixed_directional_and_srbf_lights_are_refused(renderer):
    lights = SRBFLights(np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0]]), np.array([0.0, 0.3]), np.ones((2, 3)))
    with pytest.raises(ValueError, match="either directional"):
        renderer.set_lighting(HairParams(), lights, multiple=False, shadows=False)


def test_per_pixel_absorption_override(renderer, tabs):
    """Spatially varying absorption reaches the shader per pixel (G-buffer override, weight 1)."""
    rng = np.random.default_rng(5)
    h, w = 8, 16
    u, v, wo = random_gbuffer(rng, h, w)
    sigma = np.zeros((h, w, 4), np.float32)
    sigma[..., :3] = rng.uniform(0.0, 4.0, (h, w, 3))
    sigma[..., 3] = 1.0
    lights = SRBFLights(np.array([[0.3, -0.5, 0.8]], np.float32) / np.float32(np.sqrt(0.98)),
                        np.array([0.4], np.float32), np.ones((1, 3), np.float32))
    prm = HairParams()
    renderer.set_lighting(prm, lights)
    images = shade_gbuffer(renderer, u, v, wo, sigma)
    for t in ("TT", "TRT"):
        got = images[t][..., :3].reshape(-1, 3)
        for i in range(0, h * w, 13):
            p = HairParams(sigma_a=tuple(float(s) for s in sigma.reshape(-1, 4)[i, :3]))
            ref = closed_form.shade(p, tabs, lights, u.reshape(-1, 3)[i:i + 1], v.reshape(-1, 3)[i:i + 1],
                                    wo.reshape(-1, 3)[i:i + 1], (t,))[t][0]
            np.testing.assert_allclose(got[i], ref, rtol=RTOL, atol=1e-6 * max(ref.max(), 1e-30))


def test_per_pixel_strand_parameters(renderer, tabs):
    """Per-strand shift and width scales of each lobe, IOR and eccentricity overrides, glint, caustic width
    and d_b scales reach the shader per pixel: single scattering and multiple scattering (V = 1, n = 0:
    the local backscatter) against the twins run with each pixel's parameters."""
    rng = np.random.default_rng(6)
    h, w = 6, 10
    u, v, wo = random_gbuffer(rng, h, w)
    shift = rng.uniform(-1.5, 1.5, (h, w, 3)).astype(np.float32)
    width = rng.uniform(0.3, 2.5, (h, w, 3)).astype(np.float32)
    optics = np.stack([np.where(rng.random((h, w)) < 0.3, 0.0, rng.uniform(1.3, 2.0, (h, w))),     # 0: the look's
                       np.where(rng.random((h, w)) < 0.2, 0.0, rng.uniform(0.5, 1.0, (h, w)))], -1).astype(np.float32)
    scatter = np.ones((h, w, 4), np.float32)
    scatter[..., 0] = rng.uniform(0.0, 3.0, (h, w))
    scatter[..., 1] = rng.uniform(0.3, 2.0, (h, w))
    scatter[..., 3] = rng.uniform(0.0, 1.2, (h, w))
    lights = SRBFLights(np.array([[0.3, -0.5, 0.8], [-0.6, 0.2, 0.1]], np.float32) /
                        np.linalg.norm([[0.3, -0.5, 0.8], [-0.6, 0.2, 0.1]], axis=1, keepdims=True).astype(np.float32),
                        np.array([0.4, 0.15], np.float32), np.ones((2, 3), np.float32))
    prm = HairParams(ecc=0.9)
    renderer.set_lighting(prm, lights, multiple=True, shadows=False)
    renderer.ms_half_rate = False
    try:
        images = shade_gbuffer(renderer, u, v, wo, shift=shift, width=width, optics=optics, scatter=scatter)
    finally:
        renderer.ms_half_rate = True
    for i in range(0, h * w, 7):
        sh, wd, op, sc = (a.reshape(-1, a.shape[-1])[i].astype(float) for a in (shift, width, optics, scatter))
        lobes = {f"{kind}_{t}": getattr(prm, f"{kind}_{t}") * k
                 for kind, scale in (("alpha", sh), ("beta", wd)) for t, k in zip(LOBES, scale)}
        p = dataclasses.replace(prm, **lobes, eta=op[0] or prm.eta, ecc=op[1] or prm.ecc, k_G=prm.k_G * sc[0],
                                w_c=prm.w_c * sc[1], d_b=min(prm.d_b * sc[3], 1.0))
        frame = [a.reshape(-1, 3)[i:i + 1].astype(np.float64) for a in (u, v, wo)]
        ref = dual_scattering.shade(p, tabs, lights, *frame, np.ones((1, 2)), np.zeros((1, 2)), shadows=False)
        for t in LOBES + ("MS",):
            got = images[t][..., :3].reshape(-1, 3)[i]
            np.testing.assert_allclose(got, ref[t][0], rtol=2e-3, atol=1e-5 * max(float(ref[t].max()), 1e-30),
                                       err_msg=f"{t} at pixel {i}")


@pytest.fixture(scope="module")
def groom_frames():
    return support.groom_like_frames()


@pytest.mark.parametrize("name", ("courtyard", "forest", "city"))
def test_glsl_under_hdris_approaches_ground_truth(renderer, groom_frames, name):
    """GLSL render vs the exact model integrated over the whole map, N = 10, 20, 40 SRBF lights."""
    u, v, wo = groom_frames
    env = envmap.EnvMap.from_file(support.hdri_path(name))
    small = env.downsample(128, 256)
    ref = ground_truth.directional_reference(HairParams(), small.directions.reshape(-1, 3),
                                             (small.radiance * small.solid_angles[..., None]).reshape(-1, 3),
                                             u, v, wo)
    errors = {}
    for n in (10, 20, 40):
        lights, _ = srbf.fit_srbf_cached(env, n)
        renderer.set_lighting(HairParams(), lights)
        images = shade_gbuffer(renderer, *(a.reshape(6, 8, 3) for a in (u, v, wo)))
        got = sum(images[t][..., :3] for t in LOBES).reshape(-1, 3)
        errors[n] = float(np.sqrt(np.sum((got - ref) ** 2) / np.sum(ref ** 2)))
    print(f"\n{name}: GLSL vs ground truth rel RMSE " + "  ".join(f"N={n} {e:.3f}" for n, e in errors.items()))
    assert errors[40] <= 0.10
    assert errors[40] <= errors[10] * 1.02


def test_compile_failure_carries_blenders_log(gpu_context):
    import gpu
    info = gpu.types.GPUShaderCreateInfo()
    info.vertex_in(0, 'VEC2', "a_corner")
    info.fragment_out(0, 'VEC4', "o")
    info.vertex_source("void main() { gl_Position = vec4(a_corner, 0.0, 1.0); }")
    info.fragment_source("void main() { o = vec4(undefined_symbol_xyz); }")
    with pytest.raises(ShaderCompileError) as err:
        compile_shader("broken", info)
    assert "undefined_symbol_xyz" in str(err.value), "the message carries the compiler log"
