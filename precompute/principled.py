"""Mapping between Blender's Principled Hair BSDF (Chiang and Huang models) and our model (docs/algorithm.md §11).

Approximate by design: the models differ (near-field logistic azimuth, d'Eon lobes, TRRT+ lobe; Huang's
microfacet lobes), so the mapping makes them start from the same look, not the same numbers.  The three
ways the node sets the absorption (Absorption Coefficient, Melanin with Tint, Color) follow Cycles'
``svm_node_closure_bsdf`` exactly and are inverted exactly, up to the ranges the node's inputs allow.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .params import HairParams

EUMELANIN = (0.506, 0.841, 1.653)       # Cycles' per-channel absorption of eumelanin
PHEOMELANIN = (0.343, 0.733, 1.924)     # and of pheomelanin
IOR_RANGE = (1.3, 1.8)
MODELS = ("CHIANG", "HUANG")
PARAMETRIZATIONS = ("ABSORPTION", "MELANIN", "COLOR")
HUANG_LOBES = ("Reflection", "Transmission", "Secondary Reflection")  # Huang's R, TT, TRT factors
RADIAL_ROUGHNESS = 0.3                  # Chiang's azimuthal roughness on export (our model has none)
MAX_MELANIN = -math.log(1e-4)           # Cycles' -ln(max(1 - m, 1e-4)): the most melanin the node holds


def melanin_absorption(melanin, redness, random_color=0.0, xi=0.5):
    """§11: sigma_a (RGB, per radius) of Melanin m, Melanin Redness rho (Cycles' formula)."""
    factor = 1.0 + 2.0 * (xi - 0.5) * random_color
    m = -math.log(max(1.0 - melanin * factor, 1e-4))
    return tuple(m * (1.0 - redness) * e + m * redness * p for e, p in zip(EUMELANIN, PHEOMELANIN))


def absorption_melanin(sigma, redness=0.5):
    """(Melanin, Melanin Redness) whose absorption is nearest ``sigma`` (least squares over the eumelanin
    and pheomelanin amounts, both >= 0): exact for an absorption of Cycles' melanin formula.  Without
    melanin, ``redness`` is kept (any redness gives the same absorption)."""
    basis = np.array([EUMELANIN, PHEOMELANIN], float).T
    s = np.asarray(sigma, float).reshape(3)
    both = np.linalg.lstsq(basis, s, rcond=None)[0]
    candidates = [both] if np.all(both >= 0) else [
        np.where(np.arange(2) == k, max(basis[:, k] @ s / (basis[:, k] @ basis[:, k]), 0.0), 0.0) for k in (0, 1)]
    eu, pheo = min(candidates, key=lambda c: float(np.sum((basis @ c - s) ** 2)))
    total = min(eu + pheo, MAX_MELANIN)
    return 1.0 - math.exp(-total), (pheo / (eu + pheo) if eu + pheo > 0 else redness)


def _reflectance_factor(radial_roughness):
    x = radial_roughness
    return 5.969 - 0.215 * x + 2.532 * x ** 2 - 10.73 * x ** 3 + 5.574 * x ** 4 + 0.245 * x ** 5


def color_absorption(color, radial_roughness):
    """§11 COLOR parametrisation (Cycles' sigma_from_reflectance): sigma = (ln C / f(beta_n))^2 per
    channel; a channel of 0 absorbs without limit."""
    f = _reflectance_factor(radial_roughness)
    return tuple((math.log(c) / f) ** 2 if c > 0 else math.inf for c in color[:3])


def absorption_color(sigma, radial_roughness):
    """The Color whose ``color_absorption`` is ``sigma`` (RGB in (0, 1])."""
    f = _reflectance_factor(radial_roughness)
    return tuple(math.exp(-math.sqrt(max(float(s), 0.0)) * f) for s in np.asarray(sigma, float).reshape(3))


def melanin_tint(sigma, radial_roughness):
    """(Melanin, Melanin Redness, Tint) of Cycles' MELANIN parametrisation that give ``sigma`` exactly: the
    nearest melanin's absorption, scaled down until no channel exceeds ``sigma``; the Tint adds the rest."""
    s = np.asarray(sigma, float).reshape(3)
    melanin, redness = absorption_melanin(s)
    mel = np.asarray(melanin_absorption(melanin, redness))
    scale = min([1.0] + [float(a / m) for a, m in zip(s, mel) if m > 0])
    melanin = 1.0 - (1.0 - melanin) ** scale                  # -ln(1 - m) scales by ``scale``
    rest = np.maximum(s - np.asarray(melanin_absorption(melanin, redness)), 0.0)
    return melanin, redness, absorption_color(rest, radial_roughness)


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
    fields = dict(sigma_a=tuple(min(float(a), 1000.0) for a in absorption), beta_R=b_r, beta_TT=0.5 * b,
                  beta_TRT=2.0 * b, alpha_R=-offset, alpha_TT=0.5 * offset, alpha_TRT=1.5 * offset,
                  eta=min(max(float(ior), IOR_RANGE[0]), IOR_RANGE[1]))
    return HairParams(**{**(vars(base) if base is not None else {}), **fields})


def _check_node(model, parametrization):
    if model not in MODELS or parametrization not in PARAMETRIZATIONS:
        raise ValueError(f"unknown Principled Hair model {model!r} or parametrization {parametrization!r}: "
                         f"models {', '.join(MODELS)}; parametrizations {', '.join(PARAMETRIZATIONS)}")


def _radial_roughness(model, inputs):
    """The azimuthal roughness Cycles converts a Color or Tint with: Huang has none and uses Roughness."""
    return inputs["Radial Roughness"] if model == "CHIANG" else inputs["Roughness"]


def _absorption_inputs(sigma, parametrization, radial_roughness) -> dict:
    if parametrization == "ABSORPTION":
        return {"Absorption Coefficient": tuple(np.asarray(sigma, float).tolist())}
    if parametrization == "MELANIN":
        melanin, redness, tint = melanin_tint(sigma, radial_roughness)
        return {"Melanin": melanin, "Melanin Redness": redness, "Tint": (*tint, 1.0)}
    return {"Color": (*absorption_color(sigma, radial_roughness), 1.0)}


def node_absorption(model, parametrization, inputs) -> tuple:
    """Cycles' absorption of a node's inputs ({socket name: value}) under its parametrisation."""
    _check_node(model, parametrization)
    radial = _radial_roughness(model, inputs)
    if parametrization == "ABSORPTION":
        return tuple(float(a) for a in inputs["Absorption Coefficient"])
    if parametrization == "MELANIN":
        return tuple(m + t for m, t in zip(melanin_absorption(inputs["Melanin"], inputs["Melanin Redness"]),
                                           color_absorption(inputs["Tint"], radial)))
    return color_absorption(inputs["Color"], radial)


def to_principled(prm: HairParams, model="CHIANG", parametrization="ABSORPTION", gains=(1.0, 1.0, 1.0)) -> dict:
    """Principled Hair inputs ({socket name: value}) of ``model`` and ``parametrization`` that start from
    our look (the inputs ``from_inputs`` reads); Huang's R, TT and TRT factors carry the lobe ``gains``
    (at most 1 there)."""
    _check_node(model, parametrization)
    roughness = width_roughness(0.5 * (2.0 * prm.beta_TT + 0.5 * prm.beta_TRT))
    inputs = {"Roughness": roughness, "Offset": -prm.alpha_R, "IOR": prm.eta}
    if model == "CHIANG":
        coat = 1.0 - width_roughness(prm.beta_R) / roughness
        inputs.update({"Coat": min(max(coat, 0.0), 1.0), "Radial Roughness": RADIAL_ROUGHNESS})
    else:
        inputs.update({"Aspect Ratio": prm.ecc, **{name: min(max(float(g), 0.0), 1.0) for name, g in
                                                    zip(HUANG_LOBES, gains)}})
    return {**inputs, **_absorption_inputs(prm.sigma(), parametrization, _radial_roughness(model, inputs))}



def from_inputs(model, parametrization, inputs):
    """(HairParams, lobe gains) of what a node renders, from its inputs: the inverse of ``to_principled``.
    Chiang's fibre is round with every lobe at full strength (ecc 1, gains 1); Huang has no Coat (R takes
    the width of TT and TRT's roughness)."""
    prm = from_principled(node_absorption(model, parametrization, inputs), inputs["Roughness"],
                          inputs.get("Coat", 0.0), inputs["Offset"], inputs["IOR"])
    if model == "CHIANG":
        return prm, (1.0, 1.0, 1.0)
    return (dataclasses.replace(prm, ecc=min(max(float(inputs["Aspect Ratio"]), 0.5), 1.0)),
            tuple(float(inputs[name]) for name in HUANG_LOBES))
