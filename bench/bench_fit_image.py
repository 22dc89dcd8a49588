"""The fit as the hair sees it (issue 16, docs/fitting.md): the render error of the 40-light fit against the
exact model, before (the map's own objective, seen_width = 0) and after (the map blurred by SEEN_WIDTH).

For each of the 8 bundled HDRIs and three looks (default, blond, dark) at HAIR_FRAMES shading points (strands
hanging as in a groom with views near the horizon, and random strands and views, tests/support.py):
- truth: the exact model (ground_truth.directional_reference) under every texel of the map at TRUTH_SHAPE;
- render: our closed form (closed_form.shade) under the fit, relative RMSE against the truth;
- fit only: the exact model under the fit's lights (SRBFLights.directional_samples), the share of the error
  the fit owns (the rest is the closed form's own error under the same lights).
Relative RMSE: sqrt(mean |ours - truth|^2) / mean(truth) over the points and RGB (bench_error.py's).
Writes bench/results/fit_image.md.  Usage: bench_fit_image.py [--quick]
"""
import os
import sys
import time

import common

common.load_package()
sys.path.insert(0, os.path.join(common.ROOT, "tests"))          # support: the bundled HDRIs, frames
import numpy as np  # noqa: E402

import support  # noqa: E402
from hair_lookdev.precompute import closed_form, ground_truth, srbf, tables  # noqa: E402
from hair_lookdev.precompute.envmap import EnvMap  # noqa: E402
from hair_lookdev.precompute.params import HairParams  # noqa: E402
from hair_lookdev.precompute.principled import melanin_absorption  # noqa: E402

N_LIGHTS = 40
TRUTH_SHAPE = (128, 256)          # 0.15 % from the 256x512 truth on city and forest (docs/fitting.md §4)
HAIR_FRAMES = (64, 32)            # groom-like points, random points
LOOKS = {"default": HairParams(),
         "blond": HairParams(sigma_a=melanin_absorption(0.2, 0.5)),
         "dark": HairParams(sigma_a=melanin_absorption(0.9, 0.3))}
FITS = (("before", 0.0), ("after", srbf.SEEN_WIDTH))


def random_frames(n, seed=7):
    """Hair frames (u, v, wo) with tangents and views uniform on the sphere."""
    rng = np.random.default_rng(seed)
    u, wo = (a / np.linalg.norm(a, axis=-1, keepdims=True) for a in rng.normal(size=(2, n, 3)))
    v = np.cross(u, rng.normal(size=(n, 3)))
    return u, v / np.linalg.norm(v, axis=-1, keepdims=True), wo


def frames(counts=HAIR_FRAMES):
    groom, rand = support.groom_like_frames(counts[0]), random_frames(counts[1])
    return tuple(np.concatenate([a, b]) for a, b in zip(groom, rand))


def relative_rmse(got, ref):
    return float(np.sqrt(np.mean(np.square(got - ref))) / np.mean(ref))


def truth(prm, env, hair):
    small = env.downsample(*TRUTH_SHAPE)
    power = (small.radiance * small.solid_angles[..., None]).reshape(-1, 3)
    return ground_truth.directional_reference(prm, small.directions.reshape(-1, 3), power, *hair)


def errors(prm, tabs, lights, hair, ref):
    """(render rel RMSE, fit-only rel RMSE) of the lights for one look."""
    render = sum(closed_form.shade(prm, tabs, lights, *hair).values())
    exact = ground_truth.directional_reference(prm, *lights.directional_samples(), *hair)
    return relative_rmse(render, ref), relative_rmse(exact, ref)


def measure(name, tabs, hair, looks):
    """One row per fit of one HDRI: (hdri, fit, map rel L2, seen rel L2, fit s, {look: (render, fit only)})."""
    env = EnvMap.from_file(support.hdri_path(name))
    refs = {look: truth(prm, env, hair) for look, prm in looks.items()}
    rows = []
    for fit, width in FITS:
        t0 = time.perf_counter()
        lights, report = srbf.fit_srbf(env, N_LIGHTS, seen_width=width)
        seconds = time.perf_counter() - t0
        errs = {look: errors(prm, tabs, lights, hair, refs[look]) for look, prm in looks.items()}
        rows.append((name, fit, report.rel_l2, report.seen_l2, seconds, errs))
        print(f"{name} {fit}: map {report.rel_l2:.3f} seen {report.seen_l2:.4f} {seconds:.1f} s  " +
              "  ".join(f"{k} {r:.4f} / {f:.4f}" for k, (r, f) in errs.items()), flush=True)
    return rows


def report(rows, looks, n_points):
    md = [f"# The fit as the hair sees it: {N_LIGHTS} lights, render error against the exact model\n",
          f"{n_points} shading points ({HAIR_FRAMES[0]} groom-like, {HAIR_FRAMES[1]} random) per HDRI and look; "
          f"truth: the exact model under the map's {TRUTH_SHAPE[0]}x{TRUTH_SHAPE[1]} texels.  *before*: the "
          f"map's own objective (seen_width 0); *after*: the map as the hair sees it (seen_width "
          f"{srbf.SEEN_WIDTH}).  Cells: render rel RMSE (closed form) / fit only (exact model under the fit's "
          "lights).  docs/fitting.md explains the objective and these columns.\n"]
    header = ("hdri", "fit", "map rel L2", "seen rel L2", "fit s") + tuple(looks)
    body = [(r[0], r[1], f"{r[2]:.3f}", f"{r[3]:.4f}", f"{r[4]:.1f}") +
            tuple(f"{r[5][k][0]:.4f} / {r[5][k][1]:.4f}" for k in looks) for r in rows]
    md.append(common.markdown_table(header, body))
    md.append("\n## Worst and median over the HDRIs and looks\n")
    summary = []
    for fit, _ in FITS:
        sel = [r for r in rows if r[1] == fit]
        render = [r[5][k][0] for r in sel for k in looks]
        only = [r[5][k][1] for r in sel for k in looks]
        summary.append((fit, f"{np.median(render):.4f}", f"{max(render):.4f}", f"{np.median(only):.4f}",
                        f"{max(only):.4f}", f"{np.median([r[4] for r in sel]):.1f}"))
    md.append(common.markdown_table(("fit", "render median", "render worst", "fit only median",
                                     "fit only worst", "fit s median"), summary))
    common.save_text("fit_image.md", "\n".join(md))


def main(quick=False):
    tabs = tables.load_or_bake()[0]
    names = ("forest", "city") if quick else support.HDRI_NAMES
    looks = {"default": LOOKS["default"]} if quick else LOOKS
    hair = frames((16, 8) if quick else HAIR_FRAMES)
    rows = [row for name in names for row in measure(name, tabs, hair, looks)]
    report(rows, looks, len(hair[0]))


if __name__ == "__main__":
    main("--quick" in sys.argv)
