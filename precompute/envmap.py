"""Equirectangular environment maps: EXR loading, sanitising, Blender's lat-long convention, texel
solid angles and area-correct resampling (docs/algorithm.md §4.4, §4.5 step 1; docs/platform.md §5).

Arrays are (H, W, 3) radiance, rows top-down (row 0 is +Z), as the OpenEXR wheel returns them.
Blender's ``Image.pixels`` is bottom-up: the add-on flips it before handing it in.
"""
from __future__ import annotations

import functools
import os
import warnings as _warnings

import numpy as np

from .images import openexr

EXR_MAGIC = b"\x76\x2f\x31\x01"
REC709_LUMA = np.array([0.2126, 0.7152, 0.0722])
# Lossy (DWA) EXRs hold tiny negatives (docs/platform.md §5.1, about -0.002 on the bundled maps): negatives no
# larger than this fraction of the mean radiance are compression noise, clamped without a warning.
NEGATIVE_NOISE = 0.02
HALF_MAX = 65504.0         # the largest finite half float: a brighter sun is stored as +Inf
MIN_HEIGHT = 2


class EnvMapError(ValueError):
    """The environment image cannot be used for lighting; the message names the problem and the fix."""


class EnvMapWarning(UserWarning):
    """Pixels were changed to make the environment usable (NaN/Inf/negative set to 0)."""


# ---------------------------------------------------------------- EXR files

def load_exr(path) -> np.ndarray:
    """Read the RGB channels of an EXR (any size, RGB/RGBA, half/float) -> (H, W, 3) float32, top-down."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise EnvMapError(f"environment file {path!r} does not exist: check the path or re-link the image")
    with open(path, "rb") as f:
        magic = f.read(4)
    if magic != EXR_MAGIC:
        raise EnvMapError(f"{path!r} is not an OpenEXR file (bad magic number): save the HDRI as .exr")
    OpenEXR = openexr()
    try:
        channels = OpenEXR.File(path, separate_channels=True).parts[0].channels
        arrays = {name: ch.pixels for name, ch in channels.items()}
    except Exception as e:                     # the wheel raises RuntimeError/IndexError on bad data
        raise EnvMapError(f"{path!r} is truncated or corrupt ({type(e).__name__}: {e}): "
                          "re-export or re-download the EXR") from e
    return _rgb_from_channels(arrays, path)


def _rgb_from_channels(arrays: dict, path: str) -> np.ndarray:
    """Stack 'R','G','B' (or take grouped 'RGB'/'RGBA') into (H, W, 3) float32; reject integer data."""
    if all(k in arrays for k in "RGB"):
        rgb = [arrays[k] for k in "RGB"]
    elif "RGB" in arrays or "RGBA" in arrays:
        grouped = arrays.get("RGB", arrays.get("RGBA"))
        rgb = [grouped[..., k] for k in range(3)]
    else:
        raise EnvMapError(f"{path!r} has no R, G, B channels (found {sorted(arrays)}): "
                          "export the environment with RGB channels")
    for a in rgb:
        if not np.issubdtype(a.dtype, np.floating):
            raise EnvMapError(f"{path!r} stores integer ({a.dtype}) channels, not radiance: "
                              "export the environment as half or float EXR")
    return np.stack([np.asarray(a, np.float32) for a in rgb], axis=-1)


# ---------------------------------------------------------------- sanitising

def sanitize(env):
    """Check an (H, W, 3|4) radiance array and make it usable -> (float32 (H, W, 3), warnings list).

    Rejected (EnvMapError): not (H, W, 3|4), integer/8-bit data, smaller than 4x2, not 2:1, all zero.
    Sanitised with a warning: a +Inf texel is a sun clipped by a half-float file and is kept at the
    largest finite value around it (at least HALF_MAX); NaN, -Inf and negative texels are set to 0
    (negatives within NEGATIVE_NOISE of the mean are lossy-compression noise and are clamped silently).
    """
    env = np.asarray(env)
    _check_layout(env)
    rgb = env[..., :3].astype(np.float32)
    messages = []
    clipped = rgb == np.inf
    if clipped.any():
        rgb = np.where(clipped, _clipped_sun_value(rgb), rgb)
        messages.append(f"{int(clipped.any(-1).sum())} texels are +Inf: a sun clipped by its file format (half "
                        f"float stores at most {HALF_MAX:g}), kept at the largest finite value around it or "
                        f"{HALF_MAX:g}; the sun's true power is unknown and its light likely too dim: store "
                        "the map as 32-bit float")
    bad = ~np.isfinite(rgb)
    if bad.any():
        messages.append(f"{int(bad.any(-1).sum())} texels held NaN or -Inf and were dropped (set to 0)")
        rgb = np.where(bad, np.float32(0.0), rgb)
    noise = NEGATIVE_NOISE * float(np.abs(rgb).mean())
    strong = rgb < -noise
    if strong.any():
        messages.append(f"{int(strong.any(-1).sum())} texels held negative radiance "
                        f"(down to {float(rgb.min()):.4g}) and were set to 0")
    rgb = np.maximum(rgb, np.float32(0.0))
    if not rgb.any():
        raise EnvMapError("the environment is black (all texels are zero): there is nothing to light "
                          "with; check the image, its path and the Background strength")
    for m in messages:
        _warnings.warn(m, EnvMapWarning, stacklevel=2)
    return rgb, messages


def _clipped_sun_value(rgb):
    """(H, W, 3): per texel the largest finite radiance of its 3x3 neighbourhood (any channel; the map
    wraps around in azimuth), at least HALF_MAX: the stand-in for a +Inf texel."""
    finite = np.where(np.isfinite(rgb), rgb, np.float32(0.0)).max(axis=-1)
    padded = np.pad(finite, ((1, 1), (0, 0)), mode="edge")
    around = np.max([np.roll(padded, dx, axis=1)[1 + dy:padded.shape[0] - 1 + dy]
                     for dy in (-1, 0, 1) for dx in (-1, 0, 1)], axis=0)
    return np.maximum(around, np.float32(HALF_MAX))[..., None]


def _check_layout(env: np.ndarray) -> None:
    """Raise EnvMapError unless env is a float (H, W, 3|4) equirect array, H >= 2, W = 2H (§4.4)."""
    if env.ndim != 3 or env.shape[-1] not in (3, 4):
        raise EnvMapError(f"expected an (H, W, 3) or (H, W, 4) RGB(A) array, got shape {env.shape}: "
                          "pass the colour channels of the environment image")
    if not np.issubdtype(env.dtype, np.floating):
        what = "8-bit" if env.dtype == np.uint8 else f"integer ({env.dtype})"
        raise EnvMapError(f"the environment holds {what} data, which is display-referred, not "
                          "linear radiance: use a float HDR image (EXR or HDR)")
    h, w = env.shape[:2]
    if h < MIN_HEIGHT:
        raise EnvMapError(f"the environment is {w}x{h} texels, too small to light with: use an "
                          "equirectangular map of at least 4x2 texels")
    if w != 2 * h:
        raise EnvMapError(f"the environment is {w}x{h}, not 2:1: an equirectangular (lat-long) map is "
                          "twice as wide as tall; convert mirror-ball or cube-map images to lat-long, "
                          "or resize it to 2:1")


# ---------------------------------------------------------------- Blender's equirect convention §4.4

def uv_to_direction(u, v):
    """(u, v) -> unit direction (..., 3): φ = π - 2πu, ϑ = π - πv (§4.4)."""
    u, v = np.broadcast_arrays(u, v)
    phi = np.pi - 2.0 * np.pi * u
    theta = np.pi - np.pi * v
    s = np.sin(theta)
    return np.stack([s * np.cos(phi), s * np.sin(phi), np.cos(theta)], axis=-1)


def direction_to_uv(d):
    """Unit direction (..., 3) -> (u, v) in [0, 1): u = 0.5 - atan2(y, x)/2π, v = 1 - acos(z)/π (§4.4)."""
    d = np.asarray(d)
    u = 0.5 - np.arctan2(d[..., 1], d[..., 0]) / (2.0 * np.pi)
    v = 1.0 - np.arccos(np.clip(d[..., 2], -1.0, 1.0)) / np.pi
    return u - np.floor(u), v


def row_edges_cos(h: int) -> np.ndarray:
    """cos ϑ at the h+1 row edges, top (+1) to bottom (-1) (§4.4)."""
    return np.cos(np.pi * np.arange(h + 1) / h)


def texel_directions(h: int, w: int) -> np.ndarray:
    """Texel-centre directions (H, W, 3), rows top-down: u = (i+½)/W, v = 1 - (r+½)/H (§4.4)."""
    u = (np.arange(w) + 0.5) / w
    v = 1.0 - (np.arange(h) + 0.5) / h
    return uv_to_direction(u[None, :], v[:, None])


def texel_solid_angles(h: int, w: int) -> np.ndarray:
    """Exact texel solid angles (H, W): (2π/W)(cos ϑ_top - cos ϑ_bottom); they sum to 4π (§4.4)."""
    z = row_edges_cos(h)
    return np.repeat(((2.0 * np.pi / w) * (z[:-1] - z[1:]))[:, None], w, axis=1)


# ---------------------------------------------------------------- area-correct resampling §4.5 step 1

def downsample(env, h2: int, w2: int) -> np.ndarray:
    """Area-correct resampling to (h2, w2): each texel gets ∫L dω / Δω over its footprint (§4.5 step 1).

    Exact for piecewise-constant texels and any sizes (dividing or not), so ∫L dω is preserved.
    """
    env = np.asarray(env)
    return resample_rows(resample_columns(env, w2), h2).astype(env.dtype)


def resample_columns(x, w2: int, chunk_rows: int = 256) -> np.ndarray:
    """Area-correct resampling of the columns of (H, W, C) to (H, w2, C), float64, in row chunks."""
    edges, new_edges = np.linspace(0.0, 1.0, x.shape[1] + 1), np.linspace(0.0, 1.0, w2 + 1)
    return np.concatenate([_interval_means(np.asarray(x[i:i + chunk_rows], np.float64), edges,
                                           new_edges, axis=1)
                           for i in range(0, x.shape[0], chunk_rows)])


def resample_rows(x, h2: int) -> np.ndarray:
    """Area-correct (solid-angle) resampling of the rows of (H, W, C) to (h2, W, C), float64."""
    return _interval_means(np.asarray(x, np.float64), -row_edges_cos(x.shape[0]),
                           -row_edges_cos(h2), axis=0)


def _interval_means(x, edges, new_edges, axis):
    """Means of a piecewise-constant function over new intervals, via its piecewise-linear integral.

    The cumulative integral of a step function is linear between the old edges, so interpolating it
    at the new edges gives the exact overlap integrals.
    """
    x = np.moveaxis(x, axis, 0)
    column = (-1,) + (1,) * (x.ndim - 1)
    cum = np.cumsum(x * np.diff(edges).reshape(column), axis=0)
    cum = np.concatenate([np.zeros_like(cum[:1]), cum])
    k = np.clip(np.searchsorted(edges, new_edges, side="right") - 1, 0, len(edges) - 2)
    t = ((new_edges - edges[k]) / (edges[k + 1] - edges[k])).reshape(column)
    at = cum[k] + t * (cum[k + 1] - cum[k])
    return np.moveaxis(np.diff(at, axis=0) / np.diff(new_edges).reshape(column), 0, axis)


# ---------------------------------------------------------------- the map object

class EnvMap:
    """Sanitised radiance (H, W, 3) float32, top-down, with its texel directions and solid angles."""

    def __init__(self, radiance, warnings=()):
        self.radiance, found = sanitize(radiance)
        self.warnings = list(warnings) + found

    @classmethod
    def from_file(cls, path) -> "EnvMap":
        return cls(load_exr(path))

    @classmethod
    def from_array(cls, arr) -> "EnvMap":
        """From a float32/float64 (H, W, 3|4) array, rows top-down (flip Blender's bottom-up pixels)."""
        return cls(arr)

    @property
    def shape(self):
        return self.radiance.shape[:2]

    @functools.cached_property
    def directions(self) -> np.ndarray:
        return texel_directions(*self.shape)

    @functools.cached_property
    def solid_angles(self) -> np.ndarray:
        return texel_solid_angles(*self.shape)

    def luminance(self) -> np.ndarray:
        """Rec.709 luminance (H, W) of the linear radiance."""
        return self.radiance.astype(np.float64) @ REC709_LUMA

    def power(self) -> np.ndarray:
        """∫L dω per RGB channel, (3,) float64."""
        return np.einsum("hw,hwc->c", self.solid_angles, self.radiance.astype(np.float64))

    def downsample(self, h2: int, w2: int) -> "EnvMap":
        return EnvMap(downsample(self.radiance, h2, w2), self.warnings)
