"""Parity with Cycles, decomposed (docs/validation.md): a small head groom under a rotated HDRI, Cycles'
Principled Hair (Chiang, our absorption) rendered here at two seeds per stage, against our stages on the
hair pixels.  The bounds are the issue's targets plus a multiple of Cycles' own two-seed difference, so
noise cannot fail the test and a model or visibility error of more than the target does.

- visibility (shadowed / unshadowed mean colour): the stage the deep opacity maps and the mesh shadows
  own; before the pixel's visible strands were averaged (docs/shadows.md) ours let through 1.2-2x
  Cycles' light on head grooms;
- shadowed single scattering: mean colour and 4x4-block relative RMSE;
- the multiple-scattering gain (64 bounces / direct light) per channel.
"""
import numpy as np
import pytest

from hair_lookdev.addon import cycles, demo, extract
from hair_lookdev.precompute import image_compare as compare
from hair_lookdev.precompute import srbf
from hair_lookdev.precompute.params import HairParams

SIZE, SAMPLES, STRANDS = 80, 64, 6000
BROWN = HairParams(sigma_a=(0.6, 1.1, 2.0))


@pytest.fixture(scope="module")
def parity(gpu_context, tabs, tmp_path_factory):
    """{stage: (Cycles seed 0, Cycles seed 1, ours)} and the hair mask."""
    tmp = tmp_path_factory.mktemp("parity")
    scene, hair, cam, tris = cycles.head_scene(demo.bundled_hdri("forest"), STRANDS, BROWN, SIZE, 40.0, 1.0,
                                               points=16, seed=5)
    ref = {st: [cycles.render_stage(scene, str(tmp / f"{st}{seed}.exr"), st, SAMPLES, seed) for seed in (0, 1)]
           for st in cycles.STAGES}
    env, rotation, strength = extract.environment_from_world(scene.world)
    lights = srbf.fit_srbf_cached(env, 40)[0].rotated(rotation).scaled(strength)
    ours, mask, _ = cycles.our_stages(hair, cam, tris, BROWN, lights, SIZE, tabs)
    return {st: (*ref[st], ours[st]) for st in cycles.STAGES}, mask


def ratio(images, numerator, denominator, k, mask):
    return compare.mean_ratio(images[numerator][k], images[denominator][k], mask)


def test_visibility_matches_cycles(parity):
    images, mask = parity
    cyc, cyc2, ours = (ratio(images, "shadowed", "unshadowed", k, mask) for k in range(3))
    noise = np.abs(cyc2 / cyc - 1.0)
    print("visibility: Cycles", cyc, "ours", ours, "ours / Cycles", ours / cyc, "noise", noise)
    assert np.all(cyc < 0.8), "the groom and the head shadow the hair"
    assert np.all(np.abs(ours / cyc - 1.0) <= 0.10 + 3.0 * noise)


def test_shadowed_single_scattering_matches_cycles(parity):
    images, mask = parity
    ref, ref2, ours = images["shadowed"]
    colour, colour_noise = compare.mean_ratio(ours, ref, mask), compare.mean_ratio(ref2, ref, mask)
    rmse, floor = compare.block_rmse(ours, ref, mask), compare.block_rmse(ref2, ref, mask)
    print("shadowed: mean colour ours / Cycles", colour, "noise", colour_noise, "block RMSE", rmse, "floor", floor)
    assert np.all(np.abs(colour - 1.0) <= 0.15 + 3.0 * np.abs(colour_noise - 1.0))
    assert rmse <= 2.0 * floor + 0.10


def test_multiple_scattering_gain_matches_cycles(parity):
    images, mask = parity
    cyc, cyc2, ours = (ratio(images, "full", "shadowed", k, mask) for k in range(3))
    print("MS gain: Cycles", cyc, "ours", ours, "noise", np.abs(cyc2 / cyc - 1.0))
    assert np.all(np.abs(ours / cyc - 1.0) <= 0.15 + 3.0 * np.abs(cyc2 / cyc - 1.0))


def test_strand_edges_cover_pixels_as_cycles_box_filter(gpu_context, tabs, tmp_path):
    """Strands at 30 degrees across the image: each pixel's alpha against Cycles' 1 px box filter.  The
    coverage of the pixel's box (coverage_frag.glsl) gives a per-pixel RMS of 0.037 here (0.024 at 64 px
    and 1024 spp in the bench); sampling the pixel centre on a one-pixel ribbon, stair steps, gave 0.11
    (0.18 in the bench), against 0.011 between Cycles' two seeds."""
    size = 32
    scene, hair, cam, tris = cycles.patch_scene(BROWN, 0.0, size, roll_deg=30.0)
    ref, ref2 = (cycles.render_stage(scene, str(tmp_path / f"edges{seed}.exr"), "unshadowed", 256, seed)
                 for seed in (0, 1))
    lights = srbf.fit_srbf(np.ones((16, 32, 3), np.float32), 4)[0]
    ours = cycles.our_stages(hair, cam, tris, BROWN, lights, size, tabs)[0]["unshadowed"]
    rms, noise = (float(np.sqrt(np.mean(np.square(x[..., 3] - ref[..., 3])))) for x in (ours, ref2))
    print(f"per-pixel RMS of alpha: ours {rms:.4f}, Cycles' seeds {noise:.4f}")
    assert rms <= 0.05 + 3.0 * noise
