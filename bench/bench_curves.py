"""Curves drawn as Blender evaluates them (docs/hair_geometry.md): our unshadowed image of a curly groom
with its Catmull-Rom strands evaluated at 1 (the control polyline), 2, 4 and 12 (Blender's default
resolution) points per segment, against Cycles' THICK curves (its own cubic Catmull-Rom of the control
points) and THICK_LINEAR (the control polyline), direct light, hair visible to camera rays only.

Figures: the 4x4-block relative RMSE against Cycles THICK over the hair pixels, Cycles' two-seed floor,
the mean ratio, the alpha's RMS difference and ratio (coverage alone, whatever the BSDF), the points
uploaded and our frame time (ratios in one run).  Writes
bench/results/curves.md.  Usage: bench_curves.py [--size PX] [--samples N]
"""
import argparse
import os
import tempfile
import time

import common

common.load_package()
import bpy  # noqa: E402
import numpy as np  # noqa: E402

from hair_lookdev.addon import cycles, demo, extract  # noqa: E402
from hair_lookdev.addon.render.composite import beauty  # noqa: E402
from hair_lookdev.addon.render_setup import ensure_gpu_context, new_renderer  # noqa: E402
from hair_lookdev.precompute import image_compare as compare, srbf  # noqa: E402
from hair_lookdev.precompute.params import HairParams  # noqa: E402

RESOLUTIONS = (1, 2, 4, 12)
STRANDS = 3000
GROOM = dict(length=0.24, curl=0.02, points=12, seed=12)    # Quick Fur's 12 control points a strand


def cycles_image(scene, shape, samples, seed, folder):
    for obj in scene.objects:
        if obj.type in {'CURVES', 'MESH'}:
            for ray in ("shadow", "diffuse", "glossy", "transmission", "volume_scatter"):
                setattr(obj, "visible_" + ray, False)
    return cycles.render_reference(scene, os.path.join(folder, f"{shape}_{seed}.exr"), samples, 0, seed=seed,
                                   shape=shape, box_filter=True)


def metrics(image, ref, mask):
    """(block RMSE of the colour, mean colour ratio, alpha RMS over the image, mean alpha ratio)."""
    alpha_rms = float(np.sqrt(np.mean((image[..., 3] - ref[..., 3]) ** 2)))
    return (compare.block_rmse(image, ref, mask), compare.mean_ratio(image, ref, mask), alpha_rms,
            float(image[..., 3].sum() / ref[..., 3].sum()))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--samples", type=int, default=256)
    args = ap.parse_args()
    ensure_gpu_context()
    prm = HairParams(sigma_a=(0.12, 0.2, 0.4))
    scene, hair, cam, _ = cycles.head_scene(demo.bundled_hdri("city"), STRANDS, prm, args.size, 120.0, 1.3, **GROOM)
    folder = tempfile.mkdtemp(prefix="bench_curves_")
    thick, thick2 = (cycles_image(scene, 'THICK', args.samples, s, folder) for s in (0, 1))
    linear = cycles_image(scene, 'THICK_LINEAR', args.samples, 0, folder)
    env, rotation, strength = extract.environment_from_world(scene.world)
    lights = srbf.fit_srbf_to_error(env, 0.0, 40)[0].rotated(rotation).scaled(strength)
    r = new_renderer()
    view = extract.camera_view(cam, args.size, args.size)
    mask = thick[..., 3] > 0.5
    rows = [("Cycles THICK seed 1 (floor)", *metrics(thick2, thick, mask), "", ""),
            ("Cycles THICK_LINEAR", *metrics(linear, thick, mask), "", "")]
    for res in RESOLUTIONS:
        geometry = extract.hair_from_object(hair, bpy.context.evaluated_depsgraph_get(), max_resolution=res)
        r.set_geometry(geometry)
        r.set_lighting(prm, lights, multiple=False, shadows=False)
        ours = beauty(r.render(view[0], view[1], args.size, args.size, view[2]))
        t0 = time.perf_counter()
        for _ in range(3):
            r.render(view[0], view[1], args.size, args.size, view[2])
        ms = (time.perf_counter() - t0) / 3 * 1e3
        rows.append((f"ours, {res} points a segment", *metrics(ours, thick, mask), len(geometry.positions),
                     f"{ms:.0f}"))
    lines = ["# Curves as Blender evaluates them", "",
             f"Curly blond groom ({STRANDS} strands of {GROOM['points']} control points), city HDRI, "
             f"{args.size} px, Cycles {args.samples} spp, direct light, unshadowed; against Cycles THICK.", "",
             "| image | block RMSE | mean ratio R G B | alpha RMS | alpha ratio | points | frame ms |",
             "|---|---|---|---|---|---|---|"]
    for name, rmse, ratio, alpha_rms, alpha_ratio, points, ms in rows:
        lines.append(f"| {name} | {rmse:.3f} | {' '.join(f'{x:.3f}' for x in ratio)} | {alpha_rms:.3f} | "
                     f"{alpha_ratio:.3f} | {points} | {ms} |")
    common.save_text("curves.md", "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
