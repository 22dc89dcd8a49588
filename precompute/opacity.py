"""Numpy twin of the per-light deep opacity maps (ALGORITHM.md §6): map frames, layer ends, blur radii
and the lookup of (optical depth tau_j, hair count n_j) at a point.  ``shaders/opacity.glsl`` and the
opacity passes mirror these functions; the maps themselves are rasterised on the GPU (addon/opacity_maps.py).

Light j's map is an orthographic view along -xi_j of the groom's bounding sphere (centre c, radius R):
x, y = (p - c) . (e1_j, e2_j) / R in [-1, 1], depth z = R - (p - c) . xi_j in [0, 2R] from the light-side
plane.  Per texel: z0, the depth of the first strand, and the cumulative tau and count of all strands
nearer than z0 + D_k for the four layer ends D_k (the last layer takes everything behind it).

The count is the expected number of strands a ray meets, the sum of the fragments' coverages alpha_s
[PROP]; ALGORITHM §6's n = tau / (-ln(1 - alpha_s)) counts the strands in a texel's footprint instead,
which for sub-texel strands (alpha_s ~ 0.03 at 256^2 over a head) is 30x the strands a ray actually
passes and would extinguish the forward scattering of §7.3 after a few millimetres of hair.
"""
from __future__ import annotations

import math

import numpy as np

LAYER_GROWTH = (1.0, 2.0, 4.0, 8.0)   # layer ends D_k = first layer depth x these (Yuksel & Keyser 2008)
EMPTY_DEPTH = 1.0e30                  # z0 of a texel no strand covers


def light_basis(axes):
    """(e1, e2) (N, 3) each: a right-handed frame (e1, e2, xi) per light axis xi (N, 3)."""
    axes = np.asarray(axes, dtype=np.float64)
    helper = np.where(np.abs(axes[:, 2:3]) > 0.9, [[1.0, 0.0, 0.0]], [[0.0, 0.0, 1.0]])
    e1 = np.cross(helper, axes)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    return e1, np.cross(axes, e1)


def layer_ends(first_layer):
    """D_k: the four cumulative layer depths."""
    return first_layer * np.asarray(LAYER_GROWTH)


def blur_sigma_texels(lam, ends, texel):
    """§6 step 2: blur std. dev. r(D_k) = D_k tan(lam / sqrt 2) per layer end, in texels (N, 4)."""
    slope = np.tan(np.minimum(np.asarray(lam, dtype=np.float64) / math.sqrt(2.0), 1.4))
    return slope[:, None] * np.asarray(ends)[None, :] / texel


def light_space(p, centre, radius, e1, e2, xi):
    """(x, y) in [-1, 1] and depth z in [0, 2R] of points p (..., 3) in one light's map."""
    d = np.asarray(p, dtype=np.float64) - centre
    return d @ e1 / radius, d @ e2 / radius, radius - d @ xi


def layer_value(dz, cumulative, ends):
    """Piecewise-linear cumulative value at depth dz behind z0: 0 in front, c_k at D_k, c_4 beyond D_4."""
    dz = np.asarray(dz, dtype=np.float64)[..., None]
    d = np.concatenate([[0.0], ends])
    c = np.concatenate([np.zeros(cumulative.shape[:-1] + (1,)), cumulative], axis=-1)
    t = np.clip((dz - d[:-1]) / (d[1:] - d[:-1]), 0.0, 1.0)
    value = np.sum((c[..., 1:] - c[..., :-1]) * t, axis=-1)
    return np.where(dz[..., 0] <= 0.0, 0.0, value)


def lookup(depth, tau, count, origin, size, x, y, z, ends):
    """(tau, n) at map coordinates (x, y, z) of one light whose tile starts at texel ``origin`` (ox, oy):
    bilinear over the four nearest texels of the per-texel layer values (depth (H, W), tau/count (H, W, 4))."""
    sx = (np.asarray(x) * 0.5 + 0.5) * size - 0.5
    sy = (np.asarray(y) * 0.5 + 0.5) * size - 0.5
    ix, iy = np.floor(sx), np.floor(sy)
    fx, fy = sx - ix, sy - iy
    out_tau = out_n = 0.0
    for dx, dy, w in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        tx = np.clip(ix + dx, 0, size - 1).astype(int) + origin[0]
        ty = np.clip(iy + dy, 0, size - 1).astype(int) + origin[1]
        dz = z - depth[ty, tx]
        out_tau = out_tau + w * layer_value(dz, tau[ty, tx].astype(np.float64), ends)
        out_n = out_n + w * layer_value(dz, count[ty, tx].astype(np.float64), ends)
    return out_tau, out_n
