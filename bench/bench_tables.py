"""Table bake time, cold and from the cache (targets: < 5 s cold, < 50 ms cached, on this 2-core machine)."""
import statistics
import tempfile
import time

import common

common.load_package()
from hair_lookdev.precompute import tables  # noqa: E402


def main():
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        cold = []
        for _ in range(3):
            t0 = time.perf_counter(); tables.bake_tables(); cold.append(time.perf_counter() - t0)
        tables.load_or_bake(cache)
        warm = []
        for _ in range(20):
            t0 = time.perf_counter(); _, info = tables.load_or_bake(cache); warm.append(time.perf_counter() - t0)
            assert info["cache_hit"]
    rows.append(("bake (cold), median of 3", f"{statistics.median(cold):.2f} s", "< 5 s"))
    rows.append(("load from cache, median of 20", f"{statistics.median(warm) * 1e3:.1f} ms", "< 50 ms"))
    size = sum(t.nbytes for t in tables.bake_tables().textures.values())
    rows.append(("texture memory (RGBA32F)", f"{size / 1024:.0f} KiB", "< 1 MiB"))
    common.save_text("tables.md", "# Table bake\n\n" + common.markdown_table(("step", "time", "target"), rows))


if __name__ == "__main__":
    main()
