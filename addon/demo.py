"""The README's main job on the embedded default: bundled HDRI -> SRBF fit -> tables -> shaded swatch.

Writes into the output folder: ``env.png`` (the map), ``env_srbf.png`` (its SRBF fit), one PNG per
table texture under ``tables/``, ``swatch.exr`` (beauty + R/TT/TRT layers) with PNGs of each, and
``report.md`` with timings and errors.
"""
from __future__ import annotations

import os
import time

import numpy as np

from ..precompute import closed_form, envmap, images, srbf, tables
from ..precompute.params import HairParams


def bundled_hdri(name: str) -> str:
    """Path of one of Blender's bundled studio-light HDRIs, or ``name`` itself if it is a file."""
    if os.path.isfile(name):
        return name
    import bpy
    path = os.path.join(bpy.utils.system_resource('DATAFILES'), "studiolights", "world", name + ".exr")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no bundled HDRI named {name!r} ({path}); pass an EXR path instead")
    return path


def hair_ball(size: int):
    """Orthographic view (from -Y) of a sphere combed along its meridians: tangents, normals, mask."""
    c = (np.arange(size) + 0.5) / size * 2.0 - 1.0
    x, z = np.meshgrid(c, -c)                       # rows top-down
    r2 = x * x + z * z
    n = np.stack([x, -np.sqrt(np.maximum(1.0 - r2, 0.0)), z], -1)
    down = n[..., 2:3] * n - np.array([0.0, 0.0, 1.0])     # meridian direction, root (crown) -> tip
    length = np.linalg.norm(down, axis=-1)
    mask = (r2 < 1.0) & (length > 1e-3)
    u = down / np.maximum(length, 1e-12)[..., None]
    return u[mask], n[mask], mask


def write_table_images(tabs: tables.Tables, folder: str) -> None:
    os.makedirs(folder, exist_ok=True)
    for name, layout in tabs.texture_layout().items():
        tex = layout["array"]
        scale = np.maximum(np.abs(tex).max(axis=(0, 1)), 1e-30)
        tiles = [np.repeat((np.abs(tex[::-1, :, c]) / scale[c])[..., None], 3, -1)
                 for c, meaning in enumerate(layout["channels"]) if meaning != "-"]
        images.write_png(os.path.join(folder, name + ".png"), np.concatenate(tiles, axis=1))


def run(output: str, hdri: str, n_lights: int, size: int) -> None:
    os.makedirs(output, exist_ok=True)
    t0 = time.perf_counter()
    env = envmap.EnvMap.from_file(bundled_hdri(hdri))
    t_load = time.perf_counter() - t0
    lights, fit = srbf.fit_srbf_cached(env, n_lights)
    tabs, tinfo = tables.load_or_bake()
    write_table_images(tabs, os.path.join(output, "tables"))

    preview = env.downsample(256, 512)
    exposure = -float(np.log2(max(np.percentile(preview.luminance(), 99), 1e-6)))
    images.write_png(os.path.join(output, "env.png"), preview.radiance, exposure)
    images.write_png(os.path.join(output, "env_srbf.png"), lights.radiance(preview.directions), exposure)

    u, n, mask = hair_ball(size)
    view = np.broadcast_to(np.array([0.0, -1.0, 0.0]), u.shape)
    t1 = time.perf_counter()
    lobes = closed_form.shade(HairParams(), tabs, lights, u, n, view)
    t_shade = time.perf_counter() - t1
    layers = {}
    for name, rgb in lobes.items():
        img = np.zeros(mask.shape + (3,), np.float32)
        img[mask] = rgb
        layers[name] = img
    layers[""] = sum(layers.values())
    images.write_exr(os.path.join(output, "swatch.exr"), layers)
    beauty_exposure = -float(np.log2(max(np.percentile(layers[""][mask].max(-1), 99), 1e-6)))
    for name, img in layers.items():
        images.write_png(os.path.join(output, f"swatch{'_' + name if name else ''}.png"), img,
                         beauty_exposure)

    report = f"""# hair_lookdev demo

| item | value |
|---|---|
| HDRI | `{os.path.basename(bundled_hdri(hdri))}` {env.shape[1]}x{env.shape[0]}, load {t_load * 1e3:.0f} ms |
| SRBF lights | {fit.n_lights} of {fit.n_requested} requested, fit {fit.seconds:.2f} s (cache {'hit' if fit.cache_hit else 'miss'}) |
| fit error | relative L2 {fit.rel_l2:.3f}, log-RMSE {fit.log_rmse:.3f}, power ratio {fit.power_ratio:.3f} |
| tables | {'loaded from cache' if tinfo['cache_hit'] else 'baked'} in {tinfo['seconds'] * 1e3:.0f} ms |
| swatch | {size}x{size}, {int(mask.sum())} hair pixels, numpy closed form {t_shade:.2f} s |

Images: `env.png` (map), `env_srbf.png` (fit), `swatch.png` (R+TT+TRT), `swatch_R.png`,
`swatch_TT.png`, `swatch_TRT.png`, `swatch.exr` (linear, one layer per lobe), `tables/*.png`.
"""
    from ..precompute.cache import write_bytes_atomic
    write_bytes_atomic(os.path.join(output, "report.md"), report.encode())
    print(report)
