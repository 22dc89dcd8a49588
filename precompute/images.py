"""Image files, written atomically: a frame's linear float EXR in the standard multi-layer form (and
reading one back whole), and a PNG through the plain sRGB curve (the demo's figures; batch renders
write their PNGs through Blender's colour management, addon/batch.py).

The OpenEXR wheel is imported only when an EXR is read or written (``openexr``), so everything else
works without it.
"""
from __future__ import annotations

import struct
import zlib

import numpy as np

from .cache import atomic_path, write_bytes_atomic

OPENEXR_PIN = "OpenEXR==3.5.3"


class OpenEXRMissing(RuntimeError):
    """The OpenEXR wheel is not installed: EXR files can be neither read nor written."""


class ExrError(ValueError):
    """An EXR file that cannot be read whole (missing, truncated, not an EXR)."""


def openexr():
    """The OpenEXR module, or OpenEXRMissing naming the wheel and how to install it."""
    try:
        import OpenEXR
    except ImportError as e:
        raise OpenEXRMissing(
            f"reading or writing EXR files needs the OpenEXR Python wheel ({OPENEXR_PIN}), which is not "
            f"installed: reinstall the extension from its platform zip (it bundles the wheel), or run "
            f"'python -m pip install {OPENEXR_PIN}' with Blender's Python") from e
    return OpenEXR


def srgb_encode(linear):
    """IEC 61966-2-1 sRGB transfer function of linear values clipped to [0, 1] (Blender's Standard view)."""
    x = np.clip(np.nan_to_num(np.asarray(linear, dtype=np.float64), nan=0.0), 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


def png_bytes(rgb8):
    """A PNG file (8-bit RGB or RGBA, rows top-down) as bytes."""
    h, w, c = rgb8.shape
    color_type = {3: 2, 4: 6}[c]
    raw = b"".join(b"\0" + np.ascontiguousarray(row, dtype=np.uint8).tobytes() for row in rgb8)

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data))

    header = struct.pack(">IIBBBBB", w, h, 8, color_type, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 6))
            + chunk(b"IEND", b""))


def write_png(path, linear, exposure=0.0):
    """Linear RGB(A) (H, W, 3|4), rows top-down, to an sRGB PNG with 2^exposure scaling."""
    rgb = np.asarray(linear, dtype=np.float64)
    out = rgb.copy()
    out[..., :3] = srgb_encode(rgb[..., :3] * 2.0 ** exposure)
    if rgb.shape[-1] == 4:
        out[..., 3] = np.clip(rgb[..., 3], 0.0, 1.0)
    write_bytes_atomic(path, png_bytes(np.round(out * 255.0).astype(np.uint8)))


def write_exr(path, layers, attributes=None):
    """Float32 EXR of ``layers`` {name: (H, W, 3|4)}, rows top-down, in the standard multi-layer form:
    '' is the main layer, channels R, G, B, A (what viewers show and take alpha from); every other name
    a layer of channels <name>.R, <name>.G, <name>.B, <name>.A.  ``attributes`` {name: str or (4, 4)
    float32 matrix} go into the header (string and m44f attributes)."""
    OpenEXR = openexr()
    # the binding names the channels of an (H, W, C) array under 'RGBA' (or 'RGB') R, G, B, A, and
    # under any other key X: X.R, X.G, X.B, X.A
    channels = {name or "RGBA"[:np.shape(img)[-1]]: np.ascontiguousarray(img, dtype=np.float32)
                for name, img in layers.items()}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    for name, value in (attributes or {}).items():      # the binding reads a matrix's memory as C order
        header[name] = value if isinstance(value, str) else np.ascontiguousarray(value, dtype=np.float32)
    with atomic_path(path, suffix=".exr") as tmp:
        OpenEXR.File(header, channels).write(tmp)


def read_exr(path):
    """{layer: (H, W, C) float32} of every pixel of an EXR written by write_exr ('' the main layer), or
    ExrError if the file does not read back whole."""
    OpenEXR = openexr()
    try:
        parts = OpenEXR.File(path).parts
    except RuntimeError as e:
        raise ExrError(f"cannot read {path}: {e}") from e
    if not parts:                   # the binding drops a part whose pixels it could not read
        raise ExrError(f"{path} is truncated or corrupt: its pixels do not read back")
    return {"" if name in ("RGB", "RGBA") else name: ch.pixels for name, ch in parts[0].channels.items()}
