"""Image output: linear float EXR and display-referred PNG (sRGB "Standard" view), written atomically."""
from __future__ import annotations

import struct
import zlib

import numpy as np

from .cache import atomic_path, write_bytes_atomic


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


def write_exr(path, layers):
    """Float32 EXR with one RGB(A) layer per entry of ``layers`` {name: (H, W, 3|4)}; '' is the main layer."""
    import OpenEXR
    channels = {}
    for name, img in layers.items():
        img = np.ascontiguousarray(img, dtype=np.float32)
        key = "RGBA"[:img.shape[-1]] if name == "" else f"{name}.{'RGBA'[:img.shape[-1]]}"
        channels[key] = img
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    with atomic_path(path, suffix=".exr") as tmp:
        OpenEXR.File(header, channels).write(tmp)
