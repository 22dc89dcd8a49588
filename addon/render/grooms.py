"""A groom on the GPU: its ribbon batch (two vertices per point, two triangles per segment), the batches
of every k-th strand for far hair (LOD), its bounds and what the frame-level decisions need of it."""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from .geometry import VERTEX_CORE, VERTEX_STRANDS, GroomSummary, HairGeometry
from .opacity_maps import Bounds

LOD_STRIDES = (4, 2)               # far hair: every k-th strand, k times its optical depth ("Thin Far Hair")
LOD_STRANDS_PER_PIXEL = 8.0        # ... while k x this many strands (estimated) share a pixel (bench/results/lod.md)


def ribbon_indices(offsets: np.ndarray) -> np.ndarray:
    """Two triangles per segment of each curve, over two ribbon vertices per point."""
    starts, ends = offsets[:-1], offsets[1:]
    counts = np.maximum(ends - starts - 1, 0)
    seg = np.repeat(starts, counts) + (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts))
    a, b = 2 * seg, 2 * seg + 2
    return np.stack([a, a + 1, b, a + 1, b + 1, b], -1).reshape(-1, 3).astype(np.int32)


def _vertex_buffer(gpu, geom: HairGeometry, strands: bool):
    """The ribbon vertices: the per-strand parameters only when ``strands``."""
    n = len(geom.positions)
    fmt = gpu.types.GPUVertFormat()
    for name, length in VERTEX_CORE + (VERTEX_STRANDS if strands else ()):
        fmt.attr_add(id=name, comp_type='F32', len=length, fetch_mode='FLOAT')
    vbo = gpu.types.GPUVertBuf(fmt, 2 * n)

    def doubled(a):
        return np.repeat(np.ascontiguousarray(a, np.float32), 2, axis=0)

    vbo.attr_fill("a_pos", doubled(geom.positions))
    vbo.attr_fill("a_tan", doubled(geom.tangents))
    vbo.attr_fill("a_nrm", doubled(geom.normals))
    vbo.attr_fill("a_side", np.tile(np.array([-1.0, 1.0], np.float32), n))
    vbo.attr_fill("a_radius", doubled(geom.radius))
    if strands:
        for name, values in (("a_sigma", geom.sigma), ("a_shift", geom.shift), ("a_width", geom.width),
                             ("a_optics", geom.optics), ("a_scatter", geom.scatter)):
            vbo.attr_fill(name, doubled(values))
    return vbo


@dataclasses.dataclass
class GroomBuffers:
    """batch: every strand (None without a segment); lod: {k: batch of every k-th strand}; strands: whether
    the vertices carry the per-strand parameters; version: unique per upload (the opacity maps follow it)."""
    batch: object
    lod: dict
    bounds: Bounds
    summary: GroomSummary
    strands: bool
    version: int

    @classmethod
    def upload(cls, geom: HairGeometry, version: int) -> "GroomBuffers":
        import gpu
        strands = geom.strand_parameters
        vbo = _vertex_buffer(gpu, geom, strands)
        offsets = np.asarray(geom.offsets, np.int64)
        tris = ribbon_indices(offsets)

        def batch(seq):
            return gpu.types.GPUBatch(type='TRIS', buf=vbo, elem=gpu.types.GPUIndexBuf(type='TRIS', seq=seq))

        curve_of_tri = np.repeat(np.repeat(np.arange(len(offsets) - 1), np.maximum(np.diff(offsets) - 1, 0)), 2)
        lod = {k: batch(tris[curve_of_tri % k == 0]) for k in LOD_STRIDES if np.any(curve_of_tri % k == 0)}
        bounds = Bounds.of(np.asarray(geom.positions, np.float64), np.asarray(geom.radius, np.float64))
        return cls(None if len(tris) == 0 else batch(tris), lod, bounds, GroomSummary.of(geom), strands, version)

    def stride(self, eye, pixel_factor) -> int:
        """The largest k of LOD_STRIDES with k x LOD_STRANDS_PER_PIXEL strands per pixel, estimated as the
        strand count over the area of the groom's bounding disc in pixels (half of it covered)."""
        centre = np.asarray(self.bounds.centre)
        depth = float(np.linalg.norm(np.asarray(eye[:3]) - centre)) if eye[3] > 0.5 else 1.0
        pixel = 2.0 * pixel_factor * max(depth, 1e-6)                  # world size of a pixel at the groom
        covered = 0.5 * math.pi * (self.bounds.radius / pixel) ** 2
        per_pixel = self.summary.n_curves / max(covered, 1.0)
        return next((k for k in LOD_STRIDES if k in self.lod and per_pixel >= k * LOD_STRANDS_PER_PIXEL), 1)

