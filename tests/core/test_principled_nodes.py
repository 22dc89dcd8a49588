"""The Principled Hair node's three colour parametrisations and two models, inverted: the absorption an
exported node renders with (Cycles' formulas, written out here) is the look's, for any absorption."""
import math

import numpy as np
import pytest

from hair_lookdev.precompute import principled
from hair_lookdev.precompute.params import DEG, HairParams

EU, PHEO = np.array((0.506, 0.841, 1.653)), np.array((0.343, 0.733, 1.924))


def cycles_reflectance_sigma(color, x):
    """node_principled_hair_bsdf.osl: sigma_from_reflectance, Horner form."""
    f = (((((0.245 * x) + 5.574) * x - 10.73) * x + 2.532) * x - 0.215) * x + 5.969
    return (np.log(np.asarray(color[:3], float)) / f) ** 2


def cycles_sigma(model, parametrization, inputs):
    """svm_closure.h: the absorption of a node's inputs; Huang's radial roughness is its Roughness."""
    x = inputs["Radial Roughness"] if model == "CHIANG" else inputs["Roughness"]
    if parametrization == "ABSORPTION":
        return np.asarray(inputs["Absorption Coefficient"], float)
    if parametrization == "COLOR":
        return cycles_reflectance_sigma(inputs["Color"], x)
    q = -math.log(max(1.0 - inputs["Melanin"], 1e-4))
    rho = inputs["Melanin Redness"]
    return q * (1 - rho) * EU + q * rho * PHEO + cycles_reflectance_sigma(inputs["Tint"], x)


@pytest.mark.parametrize("model", principled.MODELS)
@pytest.mark.parametrize("parametrization", principled.PARAMETRIZATIONS)
def test_exported_inputs_render_the_looks_absorption(model, parametrization):
    """Any absorption from none to 50 per radius, on or off the melanin curve: the exported inputs are
    inside the node's ranges and Cycles' formulas give the absorption back; the import reads it back."""
    rng = np.random.default_rng(7)
    for sigma in [np.zeros(3), np.array((0.2455, 0.52, 1.365)), *rng.uniform(0.0, 50.0, (40, 3)),
                  *(rng.uniform(0.0, 1.0, (20, 3)) ** 3)]:
        prm = HairParams(sigma_a=tuple(sigma))
        inputs = principled.to_principled(prm, model, parametrization)
        for name in ("Melanin", "Melanin Redness"):
            assert 0.0 <= inputs.get(name, 0.0) <= 1.0
        for name in ("Tint", "Color"):
            assert all(0.0 < c <= 1.0 for c in inputs.get(name, (1.0,)))
        np.testing.assert_allclose(cycles_sigma(model, parametrization, inputs), sigma, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(principled.from_inputs(model, parametrization, inputs)[0].sigma_a, sigma,
                                   rtol=1e-9, atol=1e-12)


def test_melanin_of_a_melanin_absorption_is_exact():
    for m in (0.0, 0.1, 0.25, 0.5, 0.8, 0.95, 0.999):
        for rho in (0.0, 0.3, 0.5, 0.85, 1.0):
            q = -math.log(1.0 - m)
            found = principled.absorption_melanin(q * (1 - rho) * EU + q * rho * PHEO)
            assert found[0] == pytest.approx(m, abs=1e-9)
            if m > 0:
                assert found[1] == pytest.approx(rho, abs=1e-9)
    assert principled.absorption_melanin((0.0, 0.0, 0.0), redness=0.3) == (0.0, 0.3)


def test_nearest_melanin_keeps_the_amounts_non_negative():
    """An absorption no melanin mix gives (red absorbing most) gets the nearest mix with amounts >= 0."""
    melanin, redness = principled.absorption_melanin((2.0, 0.1, 0.1))
    assert 0.0 < melanin < 1.0 and 0.0 <= redness <= 1.0


def test_huang_reads_its_aspect_ratio_and_lobe_factors_and_chiang_its_coat():
    prm = HairParams.from_marschner(alpha_R=-4 * DEG, beta_R=8 * DEG, ecc=0.85)
    huang = principled.to_principled(prm, "HUANG", "ABSORPTION", gains=(0.9, 2.0, 0.5))
    assert "Coat" not in huang and "Radial Roughness" not in huang
    assert (huang["Aspect Ratio"], huang["Reflection"], huang["Transmission"], huang["Secondary Reflection"]) == \
        pytest.approx((0.85, 0.9, 1.0, 0.5))                       # a factor is at most 1 in Cycles
    back, gains = principled.from_inputs("HUANG", "ABSORPTION", huang)
    assert back.ecc == pytest.approx(0.85) and gains == pytest.approx((0.9, 1.0, 0.5))
    for field in ("alpha_R", "alpha_TT", "alpha_TRT", "beta_R", "beta_TT", "beta_TRT", "eta"):
        assert getattr(back, field) == pytest.approx(getattr(prm, field), rel=1e-6), field
    chiang = principled.to_principled(prm, "CHIANG", "ABSORPTION")
    assert "Aspect Ratio" not in chiang and chiang["Radial Roughness"] == principled.RADIAL_ROUGHNESS
    assert principled.from_inputs("CHIANG", "ABSORPTION", chiang)[1] == (1.0, 1.0, 1.0)


def test_unknown_model_is_a_clear_error():
    with pytest.raises(ValueError, match="models CHIANG, HUANG"):
        principled.to_principled(HairParams(), "KAJIYA", "ABSORPTION")
