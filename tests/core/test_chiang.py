"""The Chiang oracle of the parity benchmark (precompute/chiang.py) against quadrature and its identities."""
import dataclasses
import math

import numpy as np
import pytest
from scipy import integrate

from hair_lookdev.precompute import chiang

PRM = chiang.ChiangParams(sigma_a=(0.12, 0.2, 0.4), roughness=0.3, radial_roughness=0.3,
                          offset=math.radians(2.0), ior=1.55)


@pytest.mark.parametrize("v", [0.005, 0.05, 0.4, 2.0])
@pytest.mark.parametrize("theta_o", [0.0, 0.7, -1.3])
def test_longitudinal_lobe_has_unit_integral_against_cos(v, theta_o):
    f = lambda t: float(chiang.longitudinal(np.sin(t), np.cos(t), math.sin(theta_o), math.cos(theta_o), v)) * math.cos(t)
    total, _ = integrate.quad(f, -math.pi / 2, math.pi / 2, points=[-theta_o], limit=200)
    assert total == pytest.approx(1.0, rel=1e-4)


@pytest.mark.parametrize("s", [0.05, 0.3, 1.5])
def test_trimmed_logistic_has_unit_integral(s):
    total, _ = integrate.quad(lambda x: float(chiang.trimmed_logistic(np.array(x), s)), -math.pi, math.pi,
                              points=[0.0], limit=200)
    assert total == pytest.approx(1.0, rel=1e-6)


@pytest.mark.parametrize("theta_o", [0.0, 0.6, 1.2])
def test_clear_fibre_keeps_all_energy(theta_o):
    # f + (1-f)^2 (1 + f + f^2 / (1 - f)) = 1: without absorption the four lobes hold everything
    clear = chiang.ChiangParams((0.0, 0.0, 0.0), 0.3, 0.3, 0.0, 1.55)
    assert chiang.furnace(theta_o, clear).sum(0) == pytest.approx(np.ones(3), abs=1e-12)


@pytest.mark.parametrize("theta_o", [0.0, 0.6, -1.0])
def test_untilted_scattering_integrates_to_the_furnace_albedo(theta_o):
    # with a tilt Cycles' shifted theta_i leaves the lobes' integrals 1 - O(alpha theta_o): 0.97 at 0.6 rad
    n_t, n_p = 400, 720
    x, w = np.polynomial.legendre.leggauss(n_t)
    theta_i, w_t = 0.5 * math.pi * x, 0.5 * math.pi * w
    phi = (np.arange(n_p) + 0.5) / n_p * 2 * math.pi - math.pi
    untilted = dataclasses.replace(PRM, offset=0.0)
    f = chiang.scattering_cos(theta_i[:, None], phi[None, :], theta_o, untilted)
    total = np.einsum("tpc,t->c", f, w_t * np.cos(theta_i)) * (2 * math.pi / n_p)
    assert total == pytest.approx(chiang.furnace(theta_o, untilted).sum(0), rel=3e-3)
