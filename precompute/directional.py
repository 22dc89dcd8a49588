"""Directional lights sampled from an environment map: the supplement's Fig. 4 baseline that the SRBF
lights are benchmarked against (bench/bench_error.py).  Each light is the λ -> 0 limit of an SRBF that
keeps its power, shaded by the closed form's lobes at a point (closed_form.shade_lobe_directional,
shaders/closed_form.glsl)."""
from __future__ import annotations

import dataclasses

import numpy as np

from .envmap import EnvMap
from .ground_truth import sample_directional_lights
from .srbf import SRBFLights


@dataclasses.dataclass(frozen=True, eq=False)
class DirectionalLights(SRBFLights):
    """N directional lights: unit directions ``axes`` (N, 3), ``lam`` zeros, ``amp`` the RGB power
    (radiance x solid angle) each carries."""

    def light_power(self) -> np.ndarray:
        return self.amp

    @staticmethod
    def amplitudes(power, lam) -> np.ndarray:
        return power

    @classmethod
    def from_envmap(cls, env: EnvMap, n: int, seed: int = 0) -> "DirectionalLights":
        """n lights on the map's luminance-power strata (ground_truth.sample_directional_lights)."""
        dirs, power = sample_directional_lights(env.radiance, env.solid_angles, env.directions, n, seed)
        return cls(dirs, np.zeros(n), power)
