"""SRBF fit: time for N = 10, 40, 80 lights on a 1024x512 map, and the fit error against N on the
8 bundled HDRIs (targets: 40 lights < 2 s, 80 reasonable, on this 2-core machine).

Writes bench/results/fit.{csv,md,png}.  Usage: bench_fit.py [--quick]
"""
import os
import statistics
import sys
import time

import common

common.load_package()
sys.path.insert(0, os.path.join(common.ROOT, "tests"))          # support: the bundled HDRIs
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

import support  # noqa: E402
from hair_lookdev.precompute import srbf  # noqa: E402
from hair_lookdev.precompute.envmap import EnvMap  # noqa: E402

TIME_N = (10, 40, 80)
ERROR_N = (8, 16, 32, 64, 128)


def fit_times(env, repeats):
    """Median wall-clock seconds of fit_srbf (file already loaded; the cache not used)."""
    srbf.fit_srbf(env, 4)                                     # warm-up: FFT atoms of the fit grid
    rows = []
    for n in TIME_N:
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            lights, report = srbf.fit_srbf(env, n)
            times.append(time.perf_counter() - t0)
        rows.append((n, len(lights), statistics.median(times), report.rel_l2))
    return rows


def fit_errors(ns):
    rows = []
    for name in support.HDRI_NAMES:
        env = EnvMap.from_file(support.hdri_path(name))
        for n in ns:
            lights, r = srbf.fit_srbf(env, n)
            rows.append((name, n, len(lights), r.rel_l2, r.log_rmse, r.power_ratio, r.seconds))
            print(f"{name:10s} N={n:3d}  lights {len(lights):3d}  rel-L2 {r.rel_l2:.4f}  "
                  f"log-RMSE {r.log_rmse:.4f}  power {r.power_ratio:.4f}  {r.seconds:.2f} s", flush=True)
    return rows


def plot(times, errors, path):
    fig, (a, b, c) = plt.subplots(1, 3, figsize=(15, 4.2))
    a.plot([r[0] for r in times], [r[2] for r in times], "o-")
    a.axhline(2.0, color="grey", ls="--", lw=0.8)
    a.set(xlabel="requested lights N", ylabel="fit time [s]", title="fit time, forest 1024x512")
    for name in support.HDRI_NAMES:
        rows = [r for r in errors if r[0] == name]
        b.loglog([r[1] for r in rows], [r[3] for r in rows], "o-", label=name)
        c.loglog([r[1] for r in rows], [r[4] for r in rows], "o-", label=name)
    b.set(xlabel="N", ylabel="solid-angle weighted rel. L2", title="radiance error (128x64 grid)")
    c.set(xlabel="N", ylabel="log(1+L) RMSE", title="log-radiance error")
    c.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(quick=False):
    env = EnvMap.from_file(support.hdri_path("forest"))
    times = fit_times(env, 1 if quick else 3)
    errors = fit_errors(ERROR_N[:3] if quick else ERROR_N)
    csv = ["table,map,n_requested,n_lights,seconds,rel_l2,log_rmse,power_ratio"]
    csv += [f"time,forest,{n},{k},{t:.4f},{e:.6f},," for n, k, t, e in times]
    csv += [f"error,{m},{n},{k},{t:.4f},{e:.6f},{lg:.6f},{p:.6f}" for m, n, k, e, lg, p, t in errors]
    common.save_text("fit.csv", "\n".join(csv) + "\n")
    md = "# SRBF fit\n\nFit time on forest.exr (1024x512), median of 3, this machine:\n\n"
    md += common.markdown_table(("N requested", "lights returned", "time", "rel-L2", "target"),
                                [(n, k, f"{t:.2f} s", f"{e:.4f}", "< 2 s" if n == 40 else "")
                                 for n, k, t, e in times])
    md += "\nFit error on the 128x64 fit grid (rel-L2 / log-RMSE; power ratio within 1e-3):\n\n"
    ns = sorted({r[1] for r in errors})
    md += common.markdown_table(("map",) + tuple(f"N={n}" for n in ns), [
        (m,) + tuple(f"{r[3]:.4f} / {r[4]:.3f}" for r in errors if r[0] == m)
        for m in support.HDRI_NAMES])
    common.save_text("fit.md", md)
    plot(times, errors, f"{common.RESULTS}/fit.png")


if __name__ == "__main__":
    main("--quick" in sys.argv)
