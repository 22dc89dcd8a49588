"""Where multiple scattering is negligible for a whole object (issue 6): the MS layer's share of the
single scattering against dual_scattering.ms_weight (max over theta of d_f a_f and d_b A_b), over
absorptions from platinum to black and density factors from 0 to 0.7, on the demo groom (forest fit,
shadows on, half-rate MS), with the frame time of each.  The object-level threshold MS_OBJECT_SKIP is
half the largest weight whose MS stays under 1 % of the single scattering (the share per unit weight
differs about tenfold between platinum and black hair).
Writes bench/results/ms_skip.{md,csv}.  Usage: bench_ms_skip.py [--quick]
"""
import sys
import time

import common

common.load_package()

from hair_lookdev.addon import demo, extract, groom  # noqa: E402
from hair_lookdev.addon.render_setup import new_renderer  # noqa: E402
from hair_lookdev.precompute import dual_scattering, srbf  # noqa: E402
from hair_lookdev.precompute.envmap import EnvMap  # noqa: E402
from hair_lookdev.precompute.params import LOBES, HairParams  # noqa: E402

SIGMAS = {"platinum": (0.03, 0.05, 0.1), "blond": (0.15, 0.25, 0.45), "auburn": (0.6, 1.1, 2.0),
          "dark": (3.0, 4.0, 5.0), "black": (8.0, 10.0, 12.0)}
DENSITIES = (0.0, 0.003, 0.01, 0.03, 0.1, 0.3, 0.7)


def main(quick=False):
    size, strands = (96, 2000) if quick else (256, 10000)
    renderer = new_renderer()
    pos, offsets, radius = groom.head_groom(strands)
    renderer.set_geometry(extract.hair_geometry(pos, offsets, radius))
    renderer.set_occluders(demo.sphere_triangles(groom.HEAD_RADIUS))
    lights = srbf.fit_srbf_cached(EnvMap.from_file(demo.bundled_hdri("forest")), 40)[0]
    view = demo.camera_view(size)
    rows = []
    for look, sigma in SIGMAS.items():
        for d in DENSITIES[:3] + DENSITIES[-1:] if quick else DENSITIES:
            prm = HairParams(sigma_a=sigma, d_f=d, d_b=d)
            weight = dual_scattering.ms_weight(prm, renderer._tables)
            times = {}
            for multiple in (False, True):
                renderer.set_lighting(prm, lights, multiple=multiple, shadows=True)
                renderer.render(view[0], view[1], size, size, view[2])           # maps built, variant compiled
                t0 = time.perf_counter()
                images = renderer.render(view[0], view[1], size, size, view[2])
                times[multiple] = time.perf_counter() - t0
            hair = images["R"][..., 3] > 0.5
            single = float(sum(images[t][hair, :3].mean() for t in LOBES))
            ratio = float(images["MS"][hair, :3].mean()) / single
            rows.append((look, d, weight, ratio, times[False], times[True]))
            print(f"{look} d={d}: weight {weight:.4f}, MS/SS {ratio:.4f}, {times[False]:.2f} s -> "
                  f"{times[True]:.2f} s", flush=True)
    under = [r[2] for r in rows if r[3] < 0.01]
    over = [r[2] for r in rows if r[3] >= 0.01]
    threshold = max((w for w in under if not over or w < min(over)), default=0.0)
    header = ("hair", "d_f = d_b", "ms_weight", "MS / SS", "frame without MS s", "frame with MS s")
    table = [(k, d, f"{w:.4f}", f"{r:.4f}", f"{a:.2f}", f"{b:.2f}") for k, d, w, r, a, b in rows]
    common.save_text("ms_skip.csv", "\n".join(",".join(map(str, r)) for r in [header] + table) + "\n")
    common.save_text("ms_skip.md", f"# Multiple scattering per object: weight against its share ({size} px, "
                     f"{strands} strands, 40 forest lights)\n\n" + common.markdown_table(header, table)
                     + f"\nLargest weight with MS under 1 % of the single scattering (below every weight "
                       f"at or above 1 %): {threshold:.4f}; MS_OBJECT_SKIP = "
                       f"{dual_scattering.MS_OBJECT_SKIP} (half of it)\n")


if __name__ == "__main__":
    main("--quick" in sys.argv)
