"""Run time against error (issue 6): SRBF closed form, directional lights, brute force and Cycles on the
same 512 px frames, timed in one run on one machine.

Scenes: three grooms (the demo head groom, the same groom curled, a straight swatch) at 10k and 50k
strands under four bundled HDRIs; hair only (the head is a holdout), single scattering R + TT + TRT,
no self-shadowing for every method (the same visibility), default look (HairParams()).

- Ground truth: the exact Marschner model (ground_truth.directional_reference) against every texel of
  the map box-filtered to GT_SHAPE (8192 directional lights, radiance x solid angle each), at
  GT_PIXELS random hair pixels of the frame (their tangent, major axis and view from our G-buffer).
  Its frame time is the measured time per pixel times the frame's hair pixels.  How far GT_SHAPE is
  from the full map is measured once (GT_CHECK).
- SRBF: our closed form with the map's fit at N = 5 .. 80 lights; at 40 lights also the Medium and Draft
  quality settings (at most 4 and 2 quadrature segments per lobe and light).
- Directional: N lights drawn from the same GT_SHAPE map on its power strata (the supplement's Fig. 4
  baseline), shaded by the same lobes at a point (closed_form.shade_lobe_directional), in chunks of
  128 lights over one G-buffer.
- Cycles (what an artist renders with today): the demo frame, direct light only (its cheapest setting),
  16 / 64 / 256 samples, error against its own 256-sample render (its model differs from ours).

Error: relative RMSE sqrt(mean |ours - truth|^2) / mean(truth) over the sampled pixels and channels,
radiance un-premultiplied by the hair alpha.  Writes bench/results/error.{csv,md,png}.
Usage: bench_error.py [--quick]
"""
import math
import os
import sys
import tempfile
import time

import common

common.load_package()
import numpy as np  # noqa: E402

from hair_lookdev.addon import demo, extract, groom  # noqa: E402
from hair_lookdev.addon.render_setup import new_renderer  # noqa: E402
from hair_lookdev.precompute import ground_truth, srbf  # noqa: E402
from hair_lookdev.precompute.directional import DirectionalLights  # noqa: E402
from hair_lookdev.precompute.envmap import EnvMap  # noqa: E402
from hair_lookdev.precompute.params import LOBES, HairParams  # noqa: E402

GROOMS = {"demo": lambda n: groom.head_groom(n),
          "curly": lambda n: groom.head_groom(n, curl=0.012, seed=3),
          "straight": lambda n: groom.straight_groom(n)}
HDRIS = ("forest", "city", "courtyard", "sunset")
SRBF_N = (5, 10, 20, 40, 80)
DIRECTIONAL_N = (10, 40, 240, 1000)
CYCLES_SAMPLES = (16, 64, 256)
QUALITIES = (("medium", 4), ("draft", 2))      # the Quality setting's segment caps, at QUALITY_N lights
QUALITY_N = 40
GT_SHAPE = (64, 128)
GT_CHECK = (128, 256)
GT_PIXELS = 600
PRM = HairParams()


def view_of(name, size):
    """(view_proj, eye, pixel_factor): the demo camera for the head grooms, a front view of the swatch."""
    if name == "straight":
        return extract.view_from_matrices(extract.look_at((0.0, -0.45, 0.0), (0.0, 0.0, 0.0)),
                                          extract.perspective(math.radians(32.0), 1.0, 0.05, 10.0), size)
    return demo.camera_view(size)


def hdri(name):
    return EnvMap.from_file(demo.bundled_hdri(name))


def timed_render(renderer, view, size):
    t0 = time.perf_counter()
    images = renderer.render(view[0], view[1], size, size, view[2])
    return time.perf_counter() - t0, images


def sample_pixels(gb, n, rng):
    """Indices (rows, cols) of n random pixels that hold hair in front of the head with alpha > 0.5, and
    the frame's count of hair pixels."""
    tau = gb["coverage"][..., 0]
    hair = (gb["tangent"][..., 3] > 0.5) & (gb["coverage"][..., 1] < 0.5) & (tau > math.log(2.0))
    rows, cols = np.nonzero(hair)
    pick = rng.choice(len(rows), min(n, len(rows)), replace=False)
    return (rows[pick], cols[pick]), int(hair.sum())


def radiance_at(images, pixels, gb):
    """Un-premultiplied R + TT + TRT at the sampled pixels, (n, 3)."""
    alpha = 1.0 - np.exp(-gb["coverage"][..., 0][pixels])
    return sum(images[t][..., :3][pixels] for t in LOBES).astype(np.float64) / alpha[:, None]


def relative_rmse(got, ref):
    return float(np.sqrt(np.mean(np.square(got - ref))) / np.mean(ref))


def truth(env, frames):
    """Brute force at the sampled pixels: (radiance (n, 3), seconds per pixel)."""
    weights = (env.radiance * env.solid_angles[..., None]).reshape(-1, 3)
    t0 = time.perf_counter()
    ref = ground_truth.directional_reference(PRM, env.directions.reshape(-1, 3), weights, *frames)
    return ref, (time.perf_counter() - t0) / len(ref)


def measure_scene(renderer, groom_name, strands, env_name, env, size, pixels_wanted, srbf_n, dir_n, rng):
    """Rows (groom, strands, hdri, method, N, frame s, rel RMSE, floor s) of one scene."""
    view = view_of(groom_name, size)
    small = env.downsample(*GT_SHAPE)
    for lights, cap in [(DirectionalLights.from_envmap(small, dir_n[0]), 8)] + [
            (srbf.fit_srbf_cached(env, srbf_n[0])[0], c) for c in (2, 4, 8)]:
        renderer.set_lighting(PRM, lights, multiple=False, shadows=False)
        renderer.segment_cap = cap
        timed_render(renderer, view_of(groom_name, 16), 16)     # warm-up: every variant compiled
    timed_render(renderer, view, size)
    gb = renderer.read_gbuffer(size, size)
    pixels, hair_pixels = sample_pixels(gb, pixels_wanted, rng)
    frames = tuple(gb[k][..., :3][pixels].astype(np.float64) for k in ("tangent", "normal", "view"))
    ref, per_pixel = truth(small, frames)
    renderer.set_lighting(PRM, DirectionalLights(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3))),
                          multiple=False, shadows=False)
    floor = timed_render(renderer, view, size)[0]
    key = (groom_name, strands, env_name)
    rows = [key + ("brute force", small.radiance.shape[0] * small.radiance.shape[1], per_pixel * hair_pixels,
                   0.0, floor)]
    runs = [("SRBF", n, srbf.fit_srbf_cached(env, n)[0], 8) for n in srbf_n]
    runs += [(f"SRBF {q}", QUALITY_N, srbf.fit_srbf_cached(env, QUALITY_N)[0], cap) for q, cap in QUALITIES]
    runs += [("directional", n, DirectionalLights.from_envmap(small, n, seed=n), 8) for n in dir_n]
    for method, n, lights, cap in runs:
        renderer.set_lighting(PRM, lights, multiple=False, shadows=False)
        renderer.segment_cap = cap
        seconds, images = timed_render(renderer, view, size)
        rows.append(key + (method, n, seconds, relative_rmse(radiance_at(images, pixels, gb), ref), floor))
        print(f"{groom_name} {strands} {env_name} {method} {n}: {seconds * 1e3:.0f} ms, "
              f"rel RMSE {rows[-1][6]:.4f} (floor {floor * 1e3:.0f} ms)", flush=True)
    return rows, (frames, ref)


def truth_resolution_error(env, frames, ref, n):
    """Relative RMSE of the GT_SHAPE ground truth against the GT_CHECK one at n of the pixels."""
    sub = tuple(f[:n] for f in frames)
    return relative_rmse(ref[:n], truth(env.downsample(*GT_CHECK), sub)[0])


def cycles_rows(size, strands):
    """Cycles on the demo frame (forest): (samples, seconds, rel RMSE against its 256-sample render)."""
    import bpy
    from hair_lookdev.addon import cycles
    scene, hair, _, _ = demo.build_scene(demo.bundled_hdri("forest"), strands)
    hair.data.materials.append(cycles.hair_material("Reference", PRM))
    bpy.data.objects["Head"].is_holdout = True
    scene.render.resolution_x = scene.render.resolution_y = size
    renders = {}
    with tempfile.TemporaryDirectory() as tmp:
        for spp in CYCLES_SAMPLES:
            t0 = time.perf_counter()
            renders[spp] = (cycles.render_reference(scene, os.path.join(tmp, f"{spp}.exr"), spp, 0),
                            time.perf_counter() - t0)
            print(f"Cycles {spp} spp: {renders[spp][1]:.1f} s", flush=True)
    best = renders[CYCLES_SAMPLES[-1]][0]
    mask = best[..., 3] > 0.5
    out = []
    for spp, (img, seconds) in renders.items():
        err = relative_rmse(img[mask, :3] / img[mask, 3:4], best[mask, :3] / best[mask, 3:4])
        out.append(("demo", strands, "forest", "Cycles", spp, seconds,
                    err if spp != CYCLES_SAMPLES[-1] else float("nan"), float("nan")))   # no raster floor
    return out


def equal_error_speedup(rows, n_srbf):
    """Directional frame time at the SRBF(n) error (log-log interpolation on the directional curve) over
    the SRBF time: (speedup, bound) with bound '>' when the SRBF error is below every directional one."""
    s = next(r for r in rows if r[3] == "SRBF" and r[4] == n_srbf)
    d = sorted((r for r in rows if r[3] == "directional"), key=lambda r: r[6])
    errs, times = np.log([r[6] for r in d]), np.log([r[5] for r in d])
    if s[6] < d[0][6]:
        return d[0][5] / s[5], ">"
    if s[6] > d[-1][6]:
        return d[-1][5] / s[5], "<"
    return float(np.exp(np.interp(math.log(s[6]), errs, times))) / s[5], "="


def linear_fit(x, y):
    """Least-squares y = a + b x and its R^2."""
    b, a = np.polyfit(x, y, 1)
    pred = a + b * np.asarray(x)
    ss = float(np.sum((np.asarray(y) - np.mean(y)) ** 2))
    return a, b, 1.0 - float(np.sum((np.asarray(y) - pred) ** 2)) / ss if ss > 0 else 1.0


def report(rows, cycles, gt_check, device, size):
    scenes = sorted({r[:3] for r in rows})
    header = ("groom", "strands", "hdri", "method", "N", "frame s", "rel RMSE", "floor s")
    csv = [header] + [r[:5] + (f"{r[5]:.4f}", f"{r[6]:.5f}", f"{r[7]:.4f}") for r in rows + cycles]
    common.save_text("error.csv", "\n".join(",".join(map(str, r)) for r in csv) + "\n")
    md = [f"# Run time against error, {size} px, {device}\n",
          f"{len(scenes)} scenes: {', '.join(sorted({s[0] for s in scenes}))} grooms at "
          f"{', '.join(str(n) for n in sorted({s[1] for s in scenes}))} strands under "
          f"{', '.join(sorted({s[2] for s in scenes}))}; single scattering, no self-shadowing; error against "
          f"the exact model under the map's {GT_SHAPE[0]}x{GT_SHAPE[1]} texels at {GT_PIXELS} hair pixels "
          f"(that truth is {gt_check:.4f} relative RMSE from the {GT_CHECK[0]}x{GT_CHECK[1]} one).\n",
          "## Median over the scenes\n"]
    summary = []
    for strands in sorted({s[1] for s in scenes}):
        for method, ns in (("SRBF", SRBF_N), *((f"SRBF {q}", (QUALITY_N,)) for q, _ in QUALITIES),
                           ("directional", DIRECTIONAL_N), ("brute force", (None,))):
            for n in ns:
                sel = [r for r in rows if r[1] == strands and r[3] == method and (n is None or r[4] == n)]
                if sel:
                    t = float(np.median([r[5] for r in sel]))
                    floor = float(np.median([r[7] for r in sel]))
                    summary.append((strands, method, sel[0][4], f"{t * 1e3:.0f}", f"{t / floor:.1f}",
                                    f"{np.median([r[6] for r in sel]):.4f}" if method != "brute force" else "0"))
    md.append(common.markdown_table(("strands", "method", "N", "frame ms", "frame / floor", "rel RMSE"), summary))
    md.append("\n## SRBF against directional lights at equal error, per scene\n")
    speed = []
    for sc in scenes:
        sel = [r for r in rows if r[:3] == sc]
        cells = []
        for n in (10, 40):
            if n in SRBF_N:
                x, bound = equal_error_speedup(sel, n)
                cells.append(f"{bound if bound != '=' else ''}{x:.1f}x")
        fit_s = linear_fit([r[4] for r in sel if r[3] == "SRBF"], [r[5] for r in sel if r[3] == "SRBF"])
        fit_d = linear_fit([r[4] for r in sel if r[3] == "directional"], [r[5] for r in sel if r[3] == "directional"])
        speed.append(sc + tuple(cells) + (f"{fit_s[1] * 1e3:.1f} (R² {fit_s[2]:.3f})",
                                          f"{fit_d[1] * 1e3:.2f} (R² {fit_d[2]:.3f})"))
    md.append(common.markdown_table(("groom", "strands", "hdri", "speedup at SRBF 10", "speedup at SRBF 40",
                                     "ms per SRBF light", "ms per directional light"), speed))
    md.append("\n'>' : the SRBF error is below that of 1000 directional lights, so the speedup is at least "
              "this (1000 directional lights' time over the SRBF time).\n")
    md.append("\n## Frame time against strands (median over the HDRIs)\n")
    strand_rows = []
    for g in sorted({s[0] for s in scenes}):
        for method, n in (("floor", None), ("SRBF", 40), ("directional", 240)):
            per = []
            for strands in sorted({s[1] for s in scenes if s[0] == g}):
                sel = [r for r in rows if r[0] == g and r[1] == strands and r[3] == (method if n else "SRBF")
                       and (n is None or r[4] == n)]
                per.append((strands, float(np.median([r[7] if n is None else r[5] for r in sel]))))
            if len(per) > 1:
                (s0, t0), (s1, t1) = per[0], per[-1]
                strand_rows.append((g, method if n is None else f"{method} {n}",
                                    ", ".join(f"{s}: {t * 1e3:.0f} ms" for s, t in per),
                                    f"{(t1 - t0) / (s1 - s0) * 1e7:.0f}", f"{t1 / t0:.2f}"))
    md.append(common.markdown_table(("groom", "frame", "time per strand count", "ms per 10k strands",
                                     "time ratio"), strand_rows))
    if cycles:
        ours = [r for r in rows if r[:3] == cycles[0][:3] and r[3] == "SRBF" and r[4] == 40]
        md.append(f"\n## Cycles on the demo frame (forest, {cycles[0][1]} strands, direct light only)\n")
        md.append(common.markdown_table(("samples", "seconds", "rel RMSE against 256 spp", "our SRBF 40 frame s"),
                                        [(c[4], f"{c[5]:.1f}", "-" if math.isnan(c[6]) else f"{c[6]:.4f}",
                                          f"{ours[0][5]:.2f}" if ours else "-") for c in cycles]))
    common.save_text("error.md", "\n".join(md))
    plot(rows, cycles, device, size)


def plot(rows, cycles, device, size):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    counts = sorted({r[1] for r in rows})
    fig, axes = plt.subplots(1, len(counts), figsize=(5 * len(counts), 4), squeeze=False)
    for ax, strands in zip(axes[0], counts):
        for method, ns, style in (("SRBF", SRBF_N, "o-"), ("directional", DIRECTIONAL_N, "s-")):
            pts = [(np.median([r[5] for r in rows if r[1] == strands and r[3] == method and r[4] == n]),
                    np.median([r[6] for r in rows if r[1] == strands and r[3] == method and r[4] == n])) for n in ns]
            ax.loglog([p[0] for p in pts], [p[1] for p in pts], style, label=f"{method} (N = {ns[0]}..{ns[-1]})")
            for n, p in zip(ns, pts):
                ax.annotate(str(n), p, fontsize=7, xytext=(3, 3), textcoords="offset points")
        brute = np.median([r[5] for r in rows if r[1] == strands and r[3] == "brute force"])
        ax.axvline(brute, color="k", ls=":", label=f"brute force ({brute:.0f} s, error 0)")
        mine = [c for c in cycles if c[1] == strands and not math.isnan(c[6])]
        if mine:
            ax.loglog([c[5] for c in mine], [c[6] for c in mine], "^--", label="Cycles vs its 256 spp (demo frame)")
        ax.set_xlabel("frame time (s)")
        ax.set_ylabel("relative RMSE")
        ax.set_title(f"{strands} strands, {size} px, median over scenes", fontsize=9)
        ax.legend(fontsize=7)
    fig.suptitle(device, fontsize=8)
    fig.tight_layout()
    fig.savefig(f"{common.RESULTS}/error.png", dpi=120)


def main(quick=False):
    size = 128 if quick else 512
    grooms = ("demo",) if quick else tuple(GROOMS)
    strand_counts = (2000,) if quick else (10000, 50000)
    hdris = HDRIS[:1] if quick else HDRIS
    srbf_n = SRBF_N[:4] if quick else SRBF_N
    dir_n = DIRECTIONAL_N[:3] if quick else DIRECTIONAL_N
    renderer = new_renderer()
    renderer.set_occluders(demo.sphere_triangles(groom.HEAD_RADIUS))
    envs = {name: hdri(name) for name in hdris}
    rng = np.random.default_rng(0)
    rows, gt_check = [], None
    for g in grooms:
        renderer.set_occluders(demo.sphere_triangles(groom.HEAD_RADIUS) if g != "straight" else np.zeros((0, 3, 3)))
        for strands in strand_counts:
            pos, offsets, radius = GROOMS[g](strands)
            renderer.set_geometry(extract.hair_geometry(pos, offsets, radius))
            for name, env in envs.items():
                scene_rows, (frames, ref) = measure_scene(renderer, g, strands, name, env, size,
                                                          100 if quick else GT_PIXELS, srbf_n, dir_n, rng)
                rows += scene_rows
                if gt_check is None:
                    gt_check = truth_resolution_error(env, frames, ref, 50 if quick else 150)
    cycles = cycles_rows(size, strand_counts[0])
    import gpu
    report(rows, cycles, gt_check, gpu.platform.renderer_get(), size)


if __name__ == "__main__":
    main("--quick" in sys.argv)
