"""Curves as Blender evaluates them: Catmull-Rom and Bezier curves subdivided into ``resolution`` points
per segment, poly curves as they are (docs/hair_geometry.md).

Pure numpy.  Point attributes (radius, absorption, per-strand modifiers) follow the positions with the
same weights, as Blender interpolates attributes onto evaluated points.
"""
from __future__ import annotations

import numpy as np

CATMULL_ROM, POLY, BEZIER, NURBS = 0, 1, 2, 3       # Blender's curve_type attribute values


def catmull_rom_weights(t):
    """(..., 4) weights of the points a, b, c, d at t in [0, 1) between b and c (uniform Catmull-Rom,
    tension 1/2: the curve passes through every control point)."""
    t = np.asarray(t, np.float64)[..., None]
    t2, t3 = t * t, t * t * t
    return np.concatenate([-0.5 * t3 + t2 - 0.5 * t, 1.5 * t3 - 2.5 * t2 + 1.0,
                           -1.5 * t3 + 2.0 * t2 + 0.5 * t, 0.5 * t3 - 0.5 * t2], axis=-1)


def bezier_weights(t):
    """(..., 4) cubic Bernstein weights of (point, its right handle, the next left handle, next point)."""
    t = np.asarray(t, np.float64)[..., None]
    s = 1.0 - t
    return np.concatenate([s ** 3, 3.0 * s * s * t, 3.0 * s * t * t, t ** 3], axis=-1)


def evaluate(offsets, kinds, resolution, columns, handles=None):
    """Evaluated points of curves -> (new offsets (C + 1,) int32, evaluated columns float32).

    ``offsets`` (C + 1,), ``kinds`` (C,) curve types, ``resolution`` (C,) points per segment, ``columns``
    point arrays (P, k), positions first; ``handles`` ((P, 3) left, (P, 3) right) for Bezier curves.  A
    curve of n >= 2 control points gets (n - 1) * resolution + 1 points; poly and NURBS curves (drawn
    through their control points) keep theirs.  Catmull-Rom curves carry their attributes with the
    curve's weights, Bezier curves linearly between control points, as Blender does.
    """
    offsets = np.asarray(offsets, np.int64)
    counts = np.diff(offsets)
    kinds = np.asarray(kinds)
    res = _segment_points(counts, kinds, resolution)
    new_counts = evaluated_counts(offsets, kinds, resolution)
    new_offsets = np.concatenate([[0], np.cumsum(new_counts)])
    c = np.repeat(np.arange(len(counts)), new_counts)                     # curve of each evaluated point
    j = np.arange(new_offsets[-1]) - new_offsets[:-1][c]
    t = (j % res[c]) / res[c]
    s = offsets[:-1][c] + j // res[c]                                     # the segment's first point
    lo, hi = offsets[:-1][c], offsets[1:][c] - 1
    idx = np.stack([np.maximum(s - 1, lo), s, np.minimum(s + 1, hi), np.minimum(s + 2, hi)], -1)
    bezier = kinds[c] == BEZIER
    w = catmull_rom_weights(t)
    w[bezier] = np.stack([0.0 * t, 1.0 - t, t, 0.0 * t], -1)[bezier]
    at_point = t == 0.0                                                   # control points, exactly (even beside a NaN)
    out = []
    for col in columns:
        col = np.asarray(col, np.float64)
        value = np.einsum("nk,nkc->nc", w, col[idx])
        value[at_point] = col[idx[at_point, 1]]
        out.append(value)
    if handles is not None and bezier.any():
        p = np.asarray(columns[0], np.float64)
        left, right = (np.asarray(h, np.float64) for h in handles)
        ctrl = np.stack([p[idx[:, 1]], right[idx[:, 1]], left[idx[:, 2]], p[idx[:, 2]]], 1)
        out[0][bezier] = np.einsum("nk,nkc->nc", bezier_weights(t[bezier]), ctrl[bezier])
    return new_offsets.astype(np.int32), [o.astype(np.float32) for o in out]



def evaluated_counts(offsets, kinds, resolution):
    """Evaluated points per curve (C,), as ``evaluate`` makes them (for a budget check before reading)."""
    counts = np.diff(np.asarray(offsets, np.int64))
    return np.where(counts >= 1, (counts - 1) * _segment_points(counts, kinds, resolution) + 1, 0)


def _segment_points(counts, kinds, resolution):
    """Evaluated points per segment of each curve: its resolution for Catmull-Rom and Bezier curves of
    two points or more, else 1."""
    smooth = np.isin(np.asarray(kinds), (CATMULL_ROM, BEZIER)) & (counts >= 2)
    return np.where(smooth, np.maximum(np.asarray(resolution, np.int64), 1), 1)
