"""The groom as the renderer takes it (``HairGeometry``, what extraction produces), its vertex format and
the geometry budget checked before anything is read or uploaded (docs/hair_geometry.md)."""
from __future__ import annotations

import collections
import dataclasses

import numpy as np

# The ribbon vertex (float32 components): the strand geometry, then the per-strand parameters, uploaded
# only for a groom that has any (HairGeometry.strand_parameters); the others upload the 11 geometry floats
VERTEX_CORE = (("a_pos", 3), ("a_tan", 3), ("a_nrm", 3), ("a_side", 1), ("a_radius", 1))
VERTEX_STRANDS = (("a_sigma", 4), ("a_shift", 3), ("a_width", 3), ("a_optics", 2), ("a_scatter", 4))
VERTEX_FLOATS = sum(n for _, n in VERTEX_CORE + VERTEX_STRANDS)        # the budget assumes the full format
GEOMETRY_BUDGET = 1 << 30           # bytes of vertex and index buffers one groom may take (about 4.5M points)


def geometry_bytes(n_points, n_curves):
    """GPU bytes of a groom: two ribbon vertices per point, two triangles (six int32) per segment."""
    return 2 * n_points * VERTEX_FLOATS * 4 + 6 * max(n_points - n_curves, 0) * 4


class GeometryTooLarge(ValueError):
    """A groom whose buffers would exceed the geometry budget; checked before anything is read or uploaded."""


@dataclasses.dataclass
class HairGeometry:
    """Strands in world space: points (P, 3) with tangents, major axes, radii, per-point absorption
    override (P, 4: rgb, weight 0 = use the global value), shift and width scales per lobe (P, 3 each:
    R, TT, TRT), optics overrides (P, 2: IOR or 0, eccentricity or 0), scattering scales (P, 4: glint,
    caustic width, d_f, d_b) and curve offsets (C + 1,)."""
    positions: np.ndarray
    tangents: np.ndarray
    normals: np.ndarray
    radius: np.ndarray
    sigma: np.ndarray
    shift: np.ndarray
    width: np.ndarray
    optics: np.ndarray
    scatter: np.ndarray
    offsets: np.ndarray

    @property
    def n_curves(self):
        return len(self.offsets) - 1

    @property
    def strand_parameters(self) -> bool:
        """Whether any point overrides or scales a parameter (else the renderer uploads geometry only)."""
        return bool(np.any(self.sigma[:, 3] > 0.0) or np.any(self.shift != 1.0) or np.any(self.width != 1.0)
                    or np.any(self.optics != 0.0) or np.any(self.scatter != 1.0))


class GroomSummary(collections.namedtuple("GroomSummary", "least_sigma d_f_scale d_b_scale eccentric n_curves")):
    """What the frame-level decisions need of a groom: its least absorption per channel among the
    overridden strands (or None), largest d_f and d_b scales, whether a strand is elliptical, its curves."""

    @classmethod
    def of(cls, geom: HairGeometry) -> "GroomSummary":
        overridden = geom.sigma[geom.sigma[:, 3] > 0.0, :3]
        return cls(overridden.min(axis=0) if len(overridden) else None,
                   *(float(geom.scatter[:, c].max(initial=1.0)) for c in (2, 3)),
                   bool(np.any((geom.optics[:, 1] > 0.0) & (geom.optics[:, 1] < 1.0))), geom.n_curves)


NO_GROOM = GroomSummary(None, 1.0, 1.0, False, 0)
