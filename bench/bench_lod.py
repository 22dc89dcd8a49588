"""Screen-size adaptivity, measured (issue 6): drawing every k-th strand of the 50k demo groom with k
times the radius (the same expected optical depth for strands thinner than a pixel) as the camera
backs away, against all strands, and the Thin Far Hair setting (its own stride rule, every k-th
strand counting k times): frame time and per-pixel relative RMSE of the beauty (single scattering, 40
forest lights, 512 px).  The quadrature nodes are not a screen-size knob: the shading
cost follows covered pixels, so far hair is already cheap there.  Writes bench/results/lod.md.
Usage: bench_lod.py [--quick]
"""
import sys
import time

import common

common.load_package()
import numpy as np  # noqa: E402

from hair_lookdev.addon import demo, extract, groom  # noqa: E402
from hair_lookdev.addon.render.composite import beauty  # noqa: E402
from hair_lookdev.addon.render_setup import new_renderer  # noqa: E402
from hair_lookdev.precompute import srbf  # noqa: E402
from hair_lookdev.precompute.envmap import EnvMap  # noqa: E402
from hair_lookdev.precompute.params import HairParams  # noqa: E402

DISTANCES = (1.0, 3.0, 6.0)            # times the demo camera's distance
STRIDES = (1, 2, 4, 8)


def main(quick=False):
    size, strands = (128, 5000) if quick else (512, 50000)
    renderer = new_renderer()
    lights = srbf.fit_srbf_cached(EnvMap.from_file(demo.bundled_hdri("forest")), 40)[0]
    pos, offsets, radius = groom.head_groom(strands)
    points = int(np.diff(offsets)[0])
    prm = HairParams(sigma_a=(0.15, 0.25, 0.45))
    rows = []
    for distance in DISTANCES:
        view = demo.camera_view(size, distance)
        for k in STRIDES:
            keep = np.repeat(np.arange(len(offsets) - 1) % k == 0, points)
            sub = np.arange(keep.sum() // points + 1) * points
            renderer.set_geometry(extract.hair_geometry(pos[keep], sub, radius[keep] * k), key="lod")
            renderer.set_lighting(prm, lights, multiple=False, shadows=False)
            renderer.render(view[0], view[1], size, size, view[2], key="lod")
            t0 = time.perf_counter()
            img = beauty(renderer.render(view[0], view[1], size, size, view[2], key="lod"))
            seconds = time.perf_counter() - t0
            if k == 1:
                ref, t_ref = img, seconds
                mask = ref[..., 3] > 0.05
            err = float(np.sqrt(np.mean(np.square(img[mask] - ref[mask]))) / np.mean(ref[mask, :3]))
            rows.append((distance, int(mask.sum()), f"{strands / mask.sum():.1f}", k, f"{seconds:.2f}",
                         f"{seconds / t_ref:.2f}", f"{err:.3f}"))
            print(rows[-1], flush=True)
        renderer.set_geometry(extract.hair_geometry(pos, offsets, radius), key="lod")
        renderer.thin_far_hair = True                 # the setting: its own stride rule, optical depth x k
        renderer.render(view[0], view[1], size, size, view[2], key="lod")
        t0 = time.perf_counter()
        img = beauty(renderer.render(view[0], view[1], size, size, view[2], key="lod"))
        seconds = time.perf_counter() - t0
        renderer.thin_far_hair = False
        err = float(np.sqrt(np.mean(np.square(img[mask] - ref[mask]))) / np.mean(ref[mask, :3]))
        rows.append((distance, int(mask.sum()), f"{strands / mask.sum():.1f}",
                     f"Thin Far Hair: {renderer.last_stride}", f"{seconds:.2f}", f"{seconds / t_ref:.2f}", f"{err:.3f}"))
        print(rows[-1], flush=True)
    header = ("distance", "hair pixels", "strands per pixel", "every k-th strand", "frame s", "time ratio",
              "rel RMSE")
    common.save_text("lod.md", f"# Strand decimation against distance ({strands} strands, {size} px)\n\n"
                     + common.markdown_table(header, rows))


if __name__ == "__main__":
    main("--quick" in sys.argv)
