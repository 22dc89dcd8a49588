"""Hair shaded under the bundled HDRIs: SRBF closed form vs directional lights vs the ground truth.

The ground truth is the exact Marschner model summed over every texel of the map (256x128, area
averaged) as a directional light.  The supplemental document's Fig. 4 claim is that 10 SRBF lights
beat 240 directional lights sampled from the map (on a sky-dominated probe); docs/algorithm.md §15.
Shading points are groom-like: strands hanging within 50 degrees of -Z, views near the horizon.
"""
import numpy as np
import pytest
import support

from hair_lookdev.precompute import closed_form, envmap, ground_truth, srbf, tables
from hair_lookdev.precompute.params import HairParams

PRM = HairParams()
CLAIM_MAPS = ("courtyard", "city")          # sky-dominated / sun-and-sky maps where the claim is asserted


@pytest.fixture(scope="module")
def frames():
    return support.groom_like_frames()


@pytest.fixture(scope="module")
def tabs():
    return tables.load_or_bake()[0]


def rel_l2(got, ref):
    return float(np.sqrt(np.sum((got - ref) ** 2) / np.sum(ref ** 2)))


def shading_errors(name, frames, tabs, n_srbf, n_dir):
    u, v, wo = frames
    env = envmap.EnvMap.from_file(support.hdri_path(name))
    small = env.downsample(128, 256)
    texels = small.radiance * small.solid_angles[..., None]
    ref = ground_truth.directional_reference(PRM, small.directions.reshape(-1, 3), texels.reshape(-1, 3),
                                             u, v, wo)
    errors = {}
    for n in n_srbf:
        lights, _ = srbf.fit_srbf_cached(env, n)
        errors[f"srbf{n}"] = rel_l2(sum(closed_form.shade(PRM, tabs, lights, u, v, wo).values()), ref)
    for n in n_dir:
        d, w = ground_truth.sample_directional_lights(small.radiance, small.solid_angles, small.directions, n)
        errors[f"dir{n}"] = rel_l2(ground_truth.directional_reference(PRM, d, w, u, v, wo), ref)
    print(f"\n{name}: " + "  ".join(f"{k} {e:.3f}" for k, e in errors.items()))
    return errors


@pytest.mark.parametrize("name", support.HDRI_NAMES)
def test_srbf_shading_converges_and_beats_few_directional_lights(name, frames, tabs):
    e = shading_errors(name, frames, tabs, (8, 32), (40,))
    assert e["srbf32"] < e["dir40"], "32 SRBF lights should beat 40 directional lights"
    assert e["srbf32"] <= e["srbf8"] * 1.05, "the shaded error should not grow with N"
    assert e["srbf32"] <= 0.12


@pytest.mark.parametrize("name", CLAIM_MAPS)
def test_ten_srbf_lights_beat_240_directional_lights(name, frames, tabs):
    """Supplemental document Fig. 4: 10 SRBFs are more accurate than 240 directional lights."""
    e = shading_errors(name, frames, tabs, (10,), (240,))
    assert e["srbf10"] < e["dir240"]
