"""Cost of self-shadowing and multiple scattering (issue 4): frame time of single scattering alone,
plus shadows, plus multiple scattering (half rate, and full rate for comparison) at 10, 20 and 40
SRBF lights of the forest fit, on 10k and 50k strands at 512 px, with the raster floor in the same run;
opacity-map build time per light and map memory; the half-rate MS error against full rate.
Writes bench/results/ms.{csv,md,png}.  Usage: bench_ms.py [--quick]
"""
import statistics
import sys
import time

import common

common.load_package()
import numpy as np  # noqa: E402

from hair_lookdev.addon import extract, groom  # noqa: E402
from hair_lookdev.addon.render.opacity_maps import ShadowSettings  # noqa: E402
from hair_lookdev.addon.render_setup import new_renderer  # noqa: E402
from hair_lookdev.precompute.params import HairParams  # noqa: E402
from hair_lookdev.precompute.srbf import SRBFLights  # noqa: E402
from bench_render import fitted_lights  # noqa: E402

BLOND = HairParams(sigma_a=(0.15, 0.25, 0.45))


def timed(renderer, view, repeats):
    """(median frame seconds, MS image of the last frame)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = renderer.render(*view)
        times.append(time.perf_counter() - t0)
    return statistics.median(times), out["MS"]


def main(quick=False):
    size = 256 if quick else 512
    repeats = 1 if quick else 3
    strand_counts = (10000,) if quick else (10000, 50000)
    light_counts = (10, 40) if quick else (10, 20, 40)
    shadow = ShadowSettings(size=256)
    half, full = new_renderer(shadow_settings=shadow), new_renderer(shadow_settings=shadow, ms_half_rate=False)
    proj = extract.perspective(np.radians(30.0), 1.0, 0.1, 10.0)
    vp, eye, pf = extract.view_from_matrices(extract.look_at((0.62, 0.62, 0.12), (0.0, 0.0, -0.06)), proj, size)
    view = (vp, eye, size, size, pf)
    rows = []
    for strands in strand_counts:
        pos, offsets, radius = groom.head_groom(strands)
        geom = extract.hair_geometry(pos, offsets, radius)
        for r in (half, full):
            r.set_geometry(geom)
        half.set_lighting(BLOND, SRBFLights(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3))), multiple=False, shadows=False)
        half.render(*view)
        floor, _ = timed(half, view, repeats)
        for n in light_counts:
            lights = fitted_lights(n)
            t = {}
            for stage, multiple, shadows in (("single", False, False), ("+ shadows", False, True),
                                             ("+ MS", True, True)):
                half.set_lighting(BLOND, lights, multiple=multiple, shadows=shadows)
                t0 = time.perf_counter()
                half.render(*view)
                first = time.perf_counter() - t0
                t[stage], ms_half = timed(half, view, repeats)
                if stage == "+ shadows":
                    build = first - t["+ shadows"]
            full.set_lighting(BLOND, lights)
            full.render(*view)
            t_full, ms_full = timed(full, view, repeats)
            mask = ms_full[..., 3] > 0.5
            err = float(np.sqrt(np.mean(np.square(ms_half[mask, :3] - ms_full[mask, :3]))) / np.mean(ms_full[mask, :3]))
            maps = half.opacity_maps()
            n_lights = len(lights.lam)
            added = (t["+ MS"] - t["single"]) / t["single"]
            above = (t["+ MS"] - t["single"]) / (t["single"] - floor)
            rows.append((strands, n_lights, floor, t["single"], t["+ shadows"], t["+ MS"], t_full, added, above,
                         build / n_lights, maps.memory_bytes / 2 ** 20, err))
            print(f"{strands} strands, {n_lights} lights: floor {floor * 1e3:.0f} ms, single {t['single'] * 1e3:.0f}, "
                  f"+shadows {t['+ shadows'] * 1e3:.0f}, +MS {t['+ MS'] * 1e3:.0f} (full-rate MS {t_full * 1e3:.0f}); "
                  f"shadows + MS add {added:.2f} x the single-scattering time ({above:.2f} x above the floor); maps "
                  f"{build / n_lights * 1e3:.0f} ms/light, {maps.memory_bytes / 2 ** 20:.0f} MiB; half-rate MS "
                  f"rel. RMSE {err:.3f}", flush=True)
    header = ("strands", "lights", "floor ms", "single ms", "+ shadows ms", "+ MS ms", "+ MS full-rate ms",
              "(shadows + MS) / single", "(shadows + MS) / (single - floor)", "map build ms / light", "map MiB", "half-rate MS rel. RMSE")
    table = [(s, n, *(f"{x * 1e3:.0f}" for x in (f, a, b, c, d)), f"{e:.2f}", f"{e2:.2f}", f"{g * 1e3:.0f}", f"{m:.0f}",
              f"{q:.3f}") for s, n, f, a, b, c, d, e, e2, g, m, q in rows]
    import gpu
    device = gpu.platform.renderer_get()
    common.save_text("ms.csv", "\n".join(",".join(map(str, r)) for r in [header] + table) + "\n")
    common.save_text("ms.md", f"# Shadows and multiple scattering, {size} px, blond ({device})\n\n"
                     + common.markdown_table(header, table)
                     + "\nFloor: the same frame with no lights (rasterisation, G-buffer, read-back).  Opacity maps "
                     "are 256^2 per light; their build time is the first shadowed frame minus the steady one.\n")
    plot(rows, device, size)


def plot(rows, device, size):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(5.5, 3.5))
    for strands, style in zip(sorted({r[0] for r in rows}), ("-", "--")):
        sel = [r for r in rows if r[0] == strands]
        n = [r[1] for r in sel]
        for k, label in ((3, "single"), (4, "+ shadows"), (5, "+ MS (half rate)"), (6, "+ MS (full rate)")):
            ax.plot(n, [r[k] * 1e3 for r in sel], "o" + style, label=f"{label}, {strands // 1000}k")
        ax.axhline(sel[0][2] * 1e3, color="grey", ls=style, lw=0.8)
    ax.set_xlabel("SRBF lights")
    ax.set_ylabel("frame time (ms)")
    ax.set_title(f"{size} px, {device}", fontsize=8)
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(f"{common.RESULTS}/ms.png", dpi=120)


if __name__ == "__main__":
    main("--quick" in sys.argv)
