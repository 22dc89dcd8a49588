"""Numpy twin of the per-light deep opacity maps (docs/algorithm.md §6): map frames, layer ends, blur radii
and the lookup of (optical depth tau_j, hair count n_j) at a point.  ``shaders/opacity.glsl`` and the
opacity passes mirror these functions; the maps themselves are rasterised on the GPU (addon/render/opacity_maps.py).

Light j's map is an orthographic view along -xi_j of the groom's bounding sphere (centre c, radius R):
x, y = (p - c) . (e1_j, e2_j) / R in [-1, 1], depth z = R - (p - c) . xi_j in [0, 2R] from the light-side
plane.  Per texel: z0, the depth of the first strand, and the cumulative tau and count of all strands
nearer than z0 + D_k for the four layer ends D_k (the last layer takes everything behind it).

The count is the expected number of strands a ray meets, the sum of the fragments' coverages alpha_s
[PROP]; docs/algorithm.md §6's n = tau / (-ln(1 - alpha_s)) counts the strands in a texel's footprint instead,
which for sub-texel strands (alpha_s ~ 0.03 at 256^2 over a head) is 30x the strands a ray actually
passes and would extinguish the forward scattering of §7.3 after a few millimetres of hair.
"""
from __future__ import annotations

import math

import numpy as np

LAYER_GROWTH = (1.0, 2.0, 4.0, 8.0)  # layer ends D_k = first layer depth x these (docs/shadows.md)
EMPTY_DEPTH = 1.0e30                  # z0 of a texel no strand covers
MESH_PENUMBRA_DEPTH = 8.0             # mesh-to-hair distance of the mesh shadows' blur, in first layers
MESH_STEP = 4.0                       # width of the mesh shadow's depth step, in texels
MESH_COVERAGE_MIN = 1.0e-6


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


def blur_depths(first_layer):
    """The depths whose cone widths blur the maps: the four layer ends, then the typical distance from an
    occluding mesh to the hair it shadows (MESH_PENUMBRA_DEPTH first layers; docs/shadows.md)."""
    return np.append(layer_ends(first_layer), MESH_PENUMBRA_DEPTH * first_layer)


def blur_sigma_texels(lam, depths, texel):
    """§6 step 2: blur std. dev. r(D) = D tan(lam / sqrt 2) per depth D, in texels (N, len(depths))."""
    slope = np.tan(np.minimum(np.asarray(lam, dtype=np.float64) / math.sqrt(2.0), 1.4))
    return slope[:, None] * np.asarray(depths)[None, :] / texel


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


def mesh_visibility(coverage_depth, z, texel):
    """The meshes' visibility at depth z from the filtered mesh coverage c and coverage-weighted depth c z_m
    (..., 2): the covered fraction shadows where z lies behind the mean mesh depth, with a soft step
    MESH_STEP texels wide (docs/shadows.md: mesh shadows)."""
    c, cz = coverage_depth[..., 0], coverage_depth[..., 1]
    mean_depth = cz / np.maximum(c, MESH_COVERAGE_MIN)
    behind = np.clip((np.asarray(z, np.float64) - mean_depth) / (MESH_STEP * texel) + 0.5, 0.0, 1.0)
    return 1.0 - np.minimum(c, 1.0) * behind


def opacity_lookup(maps, origin, size, x, y, z, ends, texel):
    """(tau, n, mesh visibility) at map coordinates (x, y, z) of one light whose tile starts at texel
    ``origin`` (ox, oy): bilinear over the four nearest texels of the per-texel layer values and of the
    mesh coverage and coverage-weighted depth (maps: depth (H, W), tau, count, mesh (H, W, 4))."""
    sx = (np.asarray(x) * 0.5 + 0.5) * size - 0.5
    sy = (np.asarray(y) * 0.5 + 0.5) * size - 0.5
    ix, iy = np.floor(sx), np.floor(sy)
    fx, fy = sx - ix, sy - iy
    out_tau = out_n = mesh = 0.0
    for dx, dy, w in ((0, 0, (1 - fx) * (1 - fy)), (1, 0, fx * (1 - fy)), (0, 1, (1 - fx) * fy), (1, 1, fx * fy)):
        tx = np.clip(ix + dx, 0, size - 1).astype(int) + origin[0]
        ty = np.clip(iy + dy, 0, size - 1).astype(int) + origin[1]
        dz = z - maps["depth"][ty, tx]
        out_tau = out_tau + w * layer_value(dz, maps["tau"][ty, tx].astype(np.float64), ends)
        out_n = out_n + w * layer_value(dz, maps["count"][ty, tx].astype(np.float64), ends)
        mesh = mesh + np.asarray(w)[..., None] * maps["mesh"][ty, tx, :2].astype(np.float64)
    return out_tau, out_n, mesh_visibility(mesh, z, texel)


PIXEL_QUANTILES = ((3.0 - 3.0 ** 0.5) / 6.0, (3.0 + 3.0 ** 0.5) / 6.0)  # Gauss-Legendre nodes of the first hit
PIXEL_TAU_SMALL = 1.0e-3        # below it the first hit follows the density alone
PIXEL_SHARE_MAX = 0.999


def pixel_depths(tau, mean):
    """(..., 2) depths behind a pixel's nearest strand at which its visible strands lie, for the pixel's
    optical depth tau spread behind it with the density exp(-s / mean), ``mean`` its tau-weighted mean
    depth behind the nearest strand (docs/shadows.md): the two Gauss-Legendre nodes q of the first hit's
    distribution, whose optical depth in front is -ln(1 - q (1 - exp(-tau)))."""
    tau = np.asarray(tau, np.float64)[..., None]
    q = np.asarray(PIXEL_QUANTILES)
    safe = np.maximum(tau, PIXEL_TAU_SMALL)
    share = np.where(tau < PIXEL_TAU_SMALL, q, -np.log1p(-q * -np.expm1(-safe)) / safe)
    return -np.asarray(mean, np.float64)[..., None] * np.log1p(-np.minimum(share, PIXEL_SHARE_MAX))


def pixel_mean_behind(tau, depth_moment, front_depth):
    """A pixel's tau-weighted mean hair depth (the coverage pass's depth moment over its optical depth)
    behind its nearest strand, at least 0."""
    tau = np.asarray(tau, np.float64)
    mean = np.asarray(depth_moment, np.float64) / np.maximum(tau, 1e-30)
    return np.maximum(mean - np.asarray(front_depth, np.float64), 0.0)


def pixel_behind_transmittance(tau, odds):
    """The view ray's transmittance behind a pixel's visible strand, averaged over which strand is visible:
    with coverages a_i, sum_i a_i prod_(j != i) (1 - a_j) / (1 - prod_j (1 - a_j)) from the summed optical
    depth tau and coverage odds sum_i a_i / (1 - a_i); 1 for a single strand, and where nothing is."""
    tau = np.asarray(tau, np.float64)
    transmitted = np.exp(-tau)
    safe = np.where(tau < PIXEL_TAU_SMALL, 1.0, -np.expm1(-tau))
    behind = np.clip(transmitted * np.asarray(odds, np.float64) / safe, 0.0, 1.0)
    return np.where(tau < PIXEL_TAU_SMALL, 1.0, behind)


OCCLUDED_STEP_DIVISOR = 64     # behind_transmittance_around's tap spacing: the image height / this


def behind_transmittance_around(coverage):
    """(H, W): per pixel the mean over the hair and mesh pixels of its 5 x 5 neighbourhood (taps
    max(1, H // 64) apart, clamped to the image) of each one's transmittance behind its strands, 0 where
    the occluder pass marked a mesh (coverage: the coverage pass's (H, W, 4) image; gbuffer_read.glsl)."""
    c = np.asarray(coverage, np.float64)
    counts = ((c[..., 0] >= PIXEL_TAU_SMALL) | (c[..., 1] > 0.5)).astype(np.float64)
    tap = np.stack([counts * pixel_behind_transmittance(c[..., 0], c[..., 3]) * (1.0 - c[..., 1]), counts], -1)
    h, w = counts.shape
    step = max(1, h // OCCLUDED_STEP_DIVISOR)
    rows, cols = np.arange(h), np.arange(w)
    out = np.zeros_like(tap)
    for dy in range(-2, 3):
        for dx in range(-2, 3):
            out += tap[np.clip(rows + dy * step, 0, h - 1)][:, np.clip(cols + dx * step, 0, w - 1)]
    return out[..., 0] / np.maximum(out[..., 1], 1.0)


def view_depth(eye, p):
    """Distance of points p (..., 3) along the view ray: eye = (camera position, 1) or (direction towards an
    orthographic camera, 0) (shaders/view_depth.glsl)."""
    eye, p = np.asarray(eye, np.float64), np.asarray(p, np.float64)
    return np.linalg.norm(eye[:3] - p, axis=-1) if eye[3] > 0.5 else -p @ eye[:3]
