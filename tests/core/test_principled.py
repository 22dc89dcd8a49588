"""The Principled Hair mapping (docs/algorithm.md §11) against Cycles' published formulas."""
import math

import pytest

from hair_lookdev.precompute import principled
from hair_lookdev.precompute.params import HairParams


def test_melanin_matches_cycles_formula():
    # intern/cycles/kernel/closure/bsdf_principled_hair_chiang.h: m <- -ln(max(1 - m, 1e-4)),
    # sigma = m (1 - rho) (0.506, 0.841, 1.653) + m rho (0.343, 0.733, 1.924)
    for m, rho in ((0.0, 0.0), (0.25, 1.0), (0.8, 1.0), (0.5, 0.3), (1.0, 0.0)):
        mt = -math.log(max(1 - m, 1e-4))
        expect = [mt * (1 - rho) * a + mt * rho * b for a, b in zip((0.506, 0.841, 1.653), (0.343, 0.733, 1.924))]
        assert principled.melanin_absorption(m, rho) == pytest.approx(expect, abs=1e-9)


def test_roughness_width_inverse():
    for r in (0.001, 0.05, 0.2, 0.3, 0.6, 0.9, 1.0):
        assert principled.width_roughness(principled.roughness_width(r)) == pytest.approx(r, abs=1e-9)
    assert principled.roughness_width(0.3) == pytest.approx(0.5 * (0.726 * 0.3 + 0.812 * 0.09 + 3.7 * 0.3 ** 20))


def test_round_trip_and_tilt_sign():
    prm = principled.from_principled((0.3, 0.5, 1.0), roughness=0.25, coat=0.2, offset=math.radians(3), ior=1.5)
    assert prm.alpha_R == pytest.approx(-math.radians(3))            # R towards the root, as Cycles
    assert prm.alpha_TT == pytest.approx(math.radians(1.5)) and prm.alpha_TRT == pytest.approx(math.radians(4.5))
    back = principled.to_principled(prm)
    assert back["Roughness"] == pytest.approx(0.25, abs=1e-6)
    assert back["Coat"] == pytest.approx(0.2, abs=1e-6)
    assert back["Offset"] == pytest.approx(math.radians(3))
    assert principled.from_principled((1, 1, 1), 0.3, ior=2.5).eta == 1.8      # clamped to the table range
    HairParams(**vars(prm)).validate()
