"""GPU frame time of single scattering (no shadows, no multiple scattering: bench_ms.py adds them)
against SRBF light count and strand count, next to the raster floor (same run).

Lights are the SRBF fit of the bundled forest.exr (what an artist renders with); one row per size
also uses random lights (bandwidths uniform in 0.05 .. 0.8, many of them wide, which are never
culled).  The floor is the same frame with zero lights: the G-buffer, coverage and a trivial shading
pass, plus read-back.  Writes bench/results/render.{csv,md,png}.  Usage: bench_render.py [--quick]
"""
import statistics
import sys
import time

import common

common.load_package()
import numpy as np  # noqa: E402

from hair_lookdev.addon import extract, groom  # noqa: E402
from hair_lookdev.addon.render_setup import new_renderer  # noqa: E402
from hair_lookdev.precompute import srbf  # noqa: E402
from hair_lookdev.precompute.envmap import EnvMap  # noqa: E402
from hair_lookdev.precompute.params import HairParams  # noqa: E402
from hair_lookdev.precompute.srbf import SRBFLights  # noqa: E402


def random_lights(n, rng):
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    return SRBFLights(axes, rng.uniform(0.05, 0.8, n), rng.uniform(0.1, 2.0, (n, 3)))


def fitted_lights(n):
    import bpy
    path = f"{bpy.utils.system_resource('DATAFILES')}/studiolights/world/forest.exr"
    return srbf.fit_srbf_cached(EnvMap.from_file(path), n)[0]


def frame_time(renderer, view, size, repeats):
    vp, eye, pf = view(size)
    renderer.render(vp, eye, size, size, pf)                 # warm-up (target allocation, shader upload)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        renderer.render(vp, eye, size, size, pf)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main(quick=False):
    rng = np.random.default_rng(0)
    renderer = new_renderer()
    proj = extract.perspective(np.radians(30.0), 1.0, 0.1, 10.0)
    camera = extract.look_at((0.62, 0.62, 0.12), (0.0, 0.0, -0.06))

    def view(size):
        return extract.view_from_matrices(camera, proj, size)

    repeats = 1 if quick else 3
    light_counts = (1, 10, 40) if quick else (1, 5, 10, 20, 40, 80)
    strand_counts = (10000,) if quick else (10000, 50000, 100000)
    sizes = (256,) if quick else (512, 1024)
    rows = []
    for strands in strand_counts:
        pos, offsets, radius = groom.head_groom(strands)
        renderer.set_geometry(extract.hair_geometry(pos, offsets, radius))
        for size in sizes:
            renderer.set_lighting(HairParams(), random_lights(0, rng), multiple=False, shadows=False)
            floor = frame_time(renderer, view, size, repeats)
            counts = light_counts if (strands == strand_counts[0] and size == sizes[0]) else (40,)
            runs = [("forest fit", n, fitted_lights(n)) for n in counts] + [("random", 40, random_lights(40, rng))]
            for kind, n, lights in runs:
                renderer.set_lighting(HairParams(), lights, multiple=False, shadows=False)
                t = frame_time(renderer, view, size, repeats)
                rows.append((strands, size, kind, len(lights.lam), floor, t, t / floor))
                print(f"{strands} strands {size}px {kind} {len(lights.lam)} lights: {t * 1e3:.0f} ms "
                      f"(floor {floor * 1e3:.0f} ms, x{t / floor:.1f})", flush=True)
    header = ("strands", "size", "lights", "count", "floor ms", "frame ms", "frame / floor")
    table = [(s, z, k, n, f"{f * 1e3:.0f}", f"{t * 1e3:.0f}", f"{r:.1f}") for s, z, k, n, f, t, r in rows]
    import gpu
    device = gpu.platform.renderer_get()
    common.save_text("render.csv", "\n".join(",".join(map(str, r)) for r in [header] + table) + "\n")
    common.save_text("render.md", f"# Frame time, single scattering ({device})\n\n"
                     + common.markdown_table(header, table))
    plot(rows, device)


def plot(rows, device):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    first = [r for r in rows if r[0] == rows[0][0] and r[1] == rows[0][1] and r[2] == "forest fit"]
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot([r[3] for r in first], [r[5] * 1e3 for r in first], "o-", label="closed form, forest fit")
    ax.axhline(first[0][4] * 1e3, color="grey", ls="--", label="raster floor")
    ax.set_xlabel("SRBF lights")
    ax.set_ylabel("frame time (ms)")
    ax.set_title(f"{rows[0][0]} strands, {rows[0][1]} px, {device}", fontsize=8)
    ax.legend()
    fig.tight_layout()
    fig.savefig(f"{common.RESULTS}/render.png", dpi=120)


if __name__ == "__main__":
    main("--quick" in sys.argv)
