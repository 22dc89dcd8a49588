"""External check of multiple scattering against Cycles (issue 4): the demo groom under forest.exr,
Cycles Principled Hair (Chiang, absorption matched, 64 bounces and direct light only) against our
renders with and without multiple scattering, for light, medium and dark hair.  Relative RMSE and the
worst per-channel error of the mean colour over pixels covered in both.
Writes bench/results/cycles.md.  Usage: bench_cycles.py [--quick]
"""
import os
import sys
import tempfile

import common

common.load_package()
import numpy as np  # noqa: E402

from hair_lookdev.addon import cycles, demo, extract  # noqa: E402
from hair_lookdev.addon.opacity_maps import ShadowSettings  # noqa: E402
from hair_lookdev.addon.renderer import HairRenderer, beauty  # noqa: E402
from hair_lookdev.precompute import srbf  # noqa: E402
from hair_lookdev.precompute.params import HairParams  # noqa: E402

LOOKS = {"blond": (0.15, 0.25, 0.45), "auburn": (0.6, 1.1, 2.0), "dark": (3.0, 4.0, 5.0)}


def compare(reference, ours):
    mask = (reference[..., 3] > 0.5) & (ours[..., 3] > 0.5)
    ref, got = reference[mask, :3], ours[mask, :3]
    return (float(np.sqrt(np.mean(np.square(got - ref))) / np.mean(ref)),
            float(np.max(np.abs(got.mean(axis=0) / ref.mean(axis=0) - 1.0))),
            float(np.mean(got) / np.mean(ref)))


def main(quick=False):
    import bpy
    size, samples, strands = (80, 64, 3000) if quick else (192, 256, 10000)
    rows, gains = [], []
    for look, sigma in LOOKS.items():
        prm = HairParams(sigma_a=sigma)
        scene, hair, cam, head = demo.build_scene(demo.bundled_hdri("forest"), strands)
        hair.data.materials.append(cycles.hair_material("Reference", prm))
        bpy.data.objects["Head"].is_holdout = True
        scene.render.resolution_x = scene.render.resolution_y = size
        with tempfile.TemporaryDirectory() as tmp:
            full = cycles.render_reference(scene, os.path.join(tmp, "full.exr"), samples, 64)
            direct = cycles.render_reference(scene, os.path.join(tmp, "direct.exr"), samples, 0)
        env, rotation, strength = extract.environment_from_world(scene.world)
        lights = srbf.fit_srbf_cached(env, 40)[0].rotated(rotation).scaled(strength)
        renderer = HairRenderer(shadow_settings=ShadowSettings(size=256))
        renderer.set_geometry(extract.hair_from_object(hair, bpy.context.evaluated_depsgraph_get()))
        renderer.set_occluders(head)
        view = extract.camera_view(cam, size, size)
        ours = {}
        for name, multiple in (("single", False), ("single + multiple", True)):
            renderer.set_lighting(prm, lights, multiple=multiple, shadows=True)
            ours[name] = beauty(renderer.render(view[0], view[1], size, size, view[2]))
        rows.append((look, "Cycles direct light", "Cycles 64 bounces", *compare(full, direct)))
        for name, img in ours.items():
            rows.append((look, f"ours, {name}", "Cycles 64 bounces", *compare(full, img)))
        rows.append((look, "ours, single", "Cycles direct light", *compare(direct, ours["single"])))
        mask = (full[..., 3] > 0.5) & (ours["single"][..., 3] > 0.5)
        gains.append((look, *(f"{g:.2f}" for g in full[mask, :3].mean(0) / direct[mask, :3].mean(0)),
                      *(f"{g:.2f}" for g in ours["single + multiple"][mask, :3].mean(0) / ours["single"][mask, :3].mean(0))))
        for r in rows[-4:] + gains[-1:]:
            print(r, flush=True)
    header = ("hair", "image", "against", "relative RMSE", "mean-colour error", "mean ratio")
    table = [(a, b, c, f"{x:.3f}", f"{y:.3f}", f"{z:.2f}") for a, b, c, x, y, z in rows]
    gain_header = ("hair", "Cycles R", "Cycles G", "Cycles B", "ours R", "ours G", "ours B")
    common.save_text("cycles.md", f"# Against Cycles Principled Hair, {size} px, {strands} strands, {samples} spp\n\n"
                     + common.markdown_table(header, table)
                     + "\nMultiple-scattering gain, mean colour with / without it (Cycles: 64 bounces / direct "
                     "light; ours: single + multiple / single):\n\n" + common.markdown_table(gain_header, gains)
                     + "\nThe models differ (Chiang's near-field azimuth, d'Eon lobes and TRRT+ against Marschner "
                     "with dual scattering), so agreement is approximate by design; the gain table compares what "
                     "multiple scattering adds, independently of the single-scattering difference.\n")


if __name__ == "__main__":
    main("--quick" in sys.argv)
