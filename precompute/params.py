"""Marschner hair parameters in model units (radians, absorption per unit fibre radius).

docs/algorithm.md §2.9 gives the defaults and ranges.  Artist units (degrees,
melanin) are converted in the add-on, once, at the boundary.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

DEG = math.pi / 180.0


class ParameterError(ValueError):
    """A hair parameter is outside the range the model supports."""


@dataclasses.dataclass(frozen=True)
class HairParams:
    alpha_R: float = -7.5 * DEG          # longitudinal shifts (radians)
    alpha_TT: float = 3.75 * DEG         # -alpha_R / 2
    alpha_TRT: float = 11.25 * DEG       # -3 alpha_R / 2
    beta_R: float = 7.5 * DEG            # longitudinal widths (std. dev. in theta_h)
    beta_TT: float = 3.75 * DEG          # beta_R / 2
    beta_TRT: float = 15.0 * DEG         # 2 beta_R
    eta: float = 1.55                    # index of refraction
    sigma_a: tuple = (0.2455, 0.52, 1.365)  # RGB absorption per unit radius
    ecc: float = 1.0                     # minor/major axis ratio a
    k_G: float = 1.0                     # glint scale
    w_c: float = 15.0 * DEG              # caustic width
    d_eta_star: float = 0.3              # caustic fade range
    dh_M: float = 0.5                    # caustic intensity limit
    d_f: float = 0.7                     # forward density factor
    d_b: float = 0.7                     # backward density factor
    s_M: float = 0.5                     # longitudinal normalisation

    # (name, hard minimum, hard maximum): the model's own limits; the UI ranges are narrower.
    LIMITS = (
        ("alpha_R", -30 * DEG, 30 * DEG), ("alpha_TT", -30 * DEG, 30 * DEG),
        ("alpha_TRT", -45 * DEG, 45 * DEG),
        ("beta_R", 0.1 * DEG, 60 * DEG), ("beta_TT", 0.1 * DEG, 60 * DEG),
        ("beta_TRT", 0.1 * DEG, 60 * DEG),
        ("eta", 1.01, 3.0), ("ecc", 0.5, 1.0), ("k_G", 0.0, 10.0),
        ("w_c", 1.0 * DEG, 45 * DEG), ("d_eta_star", 0.01, 1.0), ("dh_M", 0.0, 1.0),
        ("d_f", 0.0, 1.0), ("d_b", 0.0, 1.0), ("s_M", 0.0, 1.0),
    )

    @classmethod
    def from_marschner(cls, alpha_R=-7.5 * DEG, beta_R=7.5 * DEG, **kw) -> "HairParams":
        """Derive TT and TRT shifts and widths from R as in Marschner's Table 1."""
        return cls(alpha_R=alpha_R, alpha_TT=-alpha_R / 2, alpha_TRT=-1.5 * alpha_R,
                   beta_R=beta_R, beta_TT=beta_R / 2, beta_TRT=2 * beta_R, **kw)

    def sigma(self) -> np.ndarray:
        return np.asarray(self.sigma_a, dtype=np.float64).reshape(3)

    def validate(self) -> "HairParams":
        """Raise ParameterError naming each bad value and its allowed range."""
        problems = []
        for name, lo, hi in self.LIMITS:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                problems.append(f"{name}={v!r} (allowed {lo:.4g} .. {hi:.4g})")
        s = np.asarray(self.sigma_a, dtype=np.float64)
        if s.shape != (3,) or not np.all(np.isfinite(s)) or np.any(s < 0) or np.any(s > 1e3):
            problems.append(f"sigma_a={self.sigma_a!r} (three finite values in 0 .. 1000)")
        if problems:
            raise ParameterError("invalid hair parameters: " + "; ".join(problems)
                                 + ". Set them inside the allowed ranges.")
        return self

    def lobe(self, t: str) -> tuple[float, float]:
        """(alpha_t, beta_t) of lobe 'R', 'TT' or 'TRT'."""
        return getattr(self, "alpha_" + t), getattr(self, "beta_" + t)


LOBES = ("R", "TT", "TRT")
