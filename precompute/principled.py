"""Mapping between Blender's Principled Hair BSDF (Chiang) inputs and our model (ALGORITHM.md §11).

Approximate by design: the two models differ (near-field logistic azimuth, d'Eon lobes, TRRT+ lobe),
so the mapping makes the two start from the same look, not the same numbers.
"""
from __future__ import annotations

import math

import numpy as np

from .params import HairParams

EUMELANIN = (0.506, 0.841, 1.653)       # Cycles' per-channel absorption of eumelanin
PHEOMELANIN = (0.343, 0.733, 1.924)     # and of pheomelanin
IOR_RANGE = (1.3, 1.8)


def melanin_absorption(melanin, redness, random_color=0.0, xi=0.5):
    """§11: sigma_a (RGB, per radius) of Melanin m, Melanin Redness rho (Cycles' formula)."""
    factor = 1.0 + 2.0 * (xi - 0.5) * random_color
    m = -math.log(max(1.0 - melanin * factor, 1e-4))
    return tuple(m * (1.0 - redness) * e + m * redness * p for e, p in zip(EUMELANIN, PHEOMELANIN))


def roughness_width(r):
    """§11: longitudinal width b(r) = (0.726 r + 0.812 r^2 + 3.7 r^20) / 2 of Cycles' Roughness r."""
    r = min(max(float(r), 0.001), 1.0)
    return 0.5 * (0.726 * r + 0.812 * r * r + 3.7 * r ** 20)


def width_roughness(beta):
    """Inverse of ``roughness_width`` (monotone on [0.001, 1]) by bisection, clamped to that range."""
    lo, hi = 0.001, 1.0
    if beta <= roughness_width(lo):
        return lo
    if beta >= roughness_width(hi):
        return hi
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if roughness_width(mid) < beta else (lo, mid)
    return 0.5 * (lo + hi)


def from_principled(absorption, roughness, coat=0.0, offset=math.radians(2.0), ior=1.55, base=None):
    """HairParams from Principled Hair inputs (Absorption Coefficient parametrisation, radians offset)."""
    b = roughness_width(roughness)
    b_r = roughness_width(min(max((1.0 - coat) * roughness, 0.001), 1.0))
    fields = dict(sigma_a=tuple(float(a) for a in absorption), beta_R=b_r, beta_TT=0.5 * b, beta_TRT=2.0 * b,
                  alpha_R=-offset, alpha_TT=0.5 * offset, alpha_TRT=1.5 * offset,
                  eta=min(max(float(ior), IOR_RANGE[0]), IOR_RANGE[1]))
    return HairParams(**{**(vars(base) if base is not None else {}), **fields})


def to_principled(prm: HairParams) -> dict:
    """Principled Hair inputs (Absorption Coefficient parametrisation) that start from our look."""
    roughness = width_roughness(0.5 * (2.0 * prm.beta_TT + 0.5 * prm.beta_TRT))
    coat = 1.0 - width_roughness(prm.beta_R) / roughness if roughness > 0 else 0.0
    return {"Absorption Coefficient": tuple(np.asarray(prm.sigma_a, float).tolist()), "Roughness": roughness,
            "Coat": min(max(coat, 0.0), 1.0), "Offset": -prm.alpha_R, "IOR": prm.eta, "Radial Roughness": 0.3,
            "Random Roughness": 0.0}
