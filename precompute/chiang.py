"""Cycles' Principled Hair (Chiang) far-field fibre, averaged over the offset h: the oracle that splits a
difference against Cycles into the model's part and the renderer's part (docs/validation.md §4.3).

Written from the published model (Chiang et al. 2016, d'Eon et al. 2011) with Cycles' choices
(docs/validation.md §4.5): the tilt on theta_i, in our frame (tangent root to tip) R at theta_i + 2 o for the
node's Offset o, TT at theta_i - o, TRT at theta_i - 4 o, TRRT+ untilted (the sign that reproduces Cycles
on the head grooms), Fresnel at cos(theta_o) cos(gamma_o), a trimmed logistic in azimuth and a
uniform TRRT+ lobe.  Never used to render; numpy only, float64.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .gaussians import i0e, wrap
from .marschner import fresnel

N_OFFSETS = 32              # midpoint nodes over h in [-1, 1]: the mean over a strand's projected width
TILTS = (2.0, -1.0, -4.0, 0.0)   # theta_i + TILTS[p] Offset per lobe p = R, TT, TRT, TRRT+


@dataclasses.dataclass(frozen=True)
class ChiangParams:
    """The node's inputs in Cycles' units: absorption per unit radius, roughness in [0, 1], radians."""
    sigma_a: tuple
    roughness: float
    radial_roughness: float
    offset: float
    ior: float
    coat: float = 0.0

    @classmethod
    def from_inputs(cls, inputs: dict) -> "ChiangParams":
        """From Principled Hair inputs ({socket: value}, principled.to_principled, Absorption Coefficient)."""
        return cls(tuple(inputs["Absorption Coefficient"]), inputs["Roughness"], inputs["Radial Roughness"],
                   inputs["Offset"], inputs["IOR"], inputs.get("Coat", 0.0))

    def variances(self):
        """v_p of d'Eon's lobes: v = (0.726 r + 0.812 r^2 + 3.7 r^20)^2, R from (1 - coat) r, TT v/4, TRT v 4."""
        def v(r):
            r = max(r, 1e-3)
            return (0.726 * r + 0.812 * r * r + 3.7 * r ** 20) ** 2
        base = v(self.roughness)
        return v((1.0 - self.coat) * self.roughness), 0.25 * base, 4.0 * base, 4.0 * base

    def logistic_scale(self):
        """s = sqrt(pi/8) (0.265 b + 1.194 b^2 + 5.372 b^22) of the radial roughness b."""
        b = self.radial_roughness
        return math.sqrt(math.pi / 8.0) * (0.265 * b + 1.194 * b * b + 5.372 * b ** 22)


def longitudinal(sin_i, cos_i, sin_o, cos_o, v):
    """d'Eon's M_p = csch(1/v) / (2v) exp(-sin_i sin_o / v) I0(cos_i cos_o / v), unit integral against cos_i."""
    a = cos_i * cos_o / v
    log_norm = math.log(1.0 / v) - 1.0 / v - math.log1p(-math.exp(-2.0 / v))     # log(csch(1/v) / (2v))
    return np.exp(np.log(i0e(np.maximum(a, 0.0))) + np.maximum(a, 0.0) - sin_i * sin_o / v + log_norm)


def trimmed_logistic(x, s):
    """The logistic of scale s on [-pi, pi], renormalised to unit integral there."""
    e = np.exp(-np.abs(x) / s)
    cdf_span = 1.0 / (1.0 + math.exp(-math.pi / s)) - 1.0 / (1.0 + math.exp(math.pi / s))
    return e / (s * np.square(1.0 + e)) / cdf_span


def offsets():
    """The N_OFFSETS midpoints h over [-1, 1]."""
    return (np.arange(N_OFFSETS) + 0.5) / N_OFFSETS * 2.0 - 1.0


def attenuations(theta_o, h, prm: ChiangParams):
    """A_p(h) for p = R, TT, TRT, TRRT+ ((N, 3) each) and the refracted offsets gamma_t (N,), at theta_o."""
    sin_o, cos_o = math.sin(theta_o), math.cos(theta_o)
    cos_t = math.sqrt(1.0 - (sin_o / prm.ior) ** 2)
    eta_p = math.sqrt(prm.ior ** 2 - sin_o ** 2) / cos_o
    gamma_t = np.arcsin(h / eta_p)
    T = np.exp(-np.asarray(prm.sigma_a, float)[None] * (2.0 * np.cos(gamma_t) / cos_t)[:, None])
    f = fresnel(prm.ior, prm.ior, np.arccos(cos_o * np.sqrt(1.0 - h * h)))[:, None]   # at cos(theta_o) cos(gamma_o)
    a_r, a_tt = np.broadcast_to(f, T.shape), np.square(1.0 - f) * T
    a_trt = a_tt * T * f
    return (a_r, a_tt, a_trt, a_trt * f * T / (1.0 - T * f)), gamma_t


def scattering_cos(theta_i, phi, theta_o, prm: ChiangParams, lobes=(0, 1, 2, 3)):
    """f(w_i, w_o) |cos theta_i| = sum_p M_p A_p N_p averaged over h, (..., 3); phi = phi_i - phi_o."""
    theta_i, phi = np.broadcast_arrays(np.asarray(theta_i, float), np.asarray(phi, float))
    h = offsets()
    gamma_o = np.arcsin(h)
    atten, gamma_t = attenuations(theta_o, h, prm)
    v, s = prm.variances(), prm.logistic_scale()
    sin_o, cos_o = math.sin(theta_o), math.cos(theta_o)
    out = np.zeros(theta_i.shape + (3,))
    for p in lobes:
        tilted = theta_i + TILTS[p] * prm.offset
        m = longitudinal(np.sin(tilted), np.cos(tilted), sin_o, cos_o, v[p])
        if p == 3:
            out += m[..., None] * atten[3].mean(0) / (2.0 * math.pi)
            continue
        exit_phi = 2.0 * p * gamma_t - 2.0 * gamma_o + p * math.pi
        n = trimmed_logistic(wrap(phi[..., None] - exit_phi), s)
        out += m[..., None] * np.einsum("...h,hc->...c", n, atten[p]) / N_OFFSETS
    return out


def furnace(theta_o, prm: ChiangParams):
    """The fibre's albedo at theta_o per lobe ((4, 3): mean_h A_p), what a white furnace shows (M_p and N_p
    integrate to 1)."""
    return np.stack([a.mean(0) for a in attenuations(theta_o, offsets(), prm)[0]])
