"""Command line of the project: ``python <repo> demo|... [options]``.

``demo`` runs the main job on the embedded default: the bundled ``forest.exr`` is fitted by SRBF
lights, the parameter-free tables are baked (or loaded from the cache), a hair swatch is shaded with
the closed form (numpy twin of the shader), and images plus ``report.md`` are written.
"""
from __future__ import annotations

import argparse
import sys


def _parser():
    p = argparse.ArgumentParser(prog="hair_lookdev", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="fit, bake and shade the embedded default scene")
    d.add_argument("--output", default="out/demo", help="output folder (default: out/demo)")
    d.add_argument("--hdri", default="forest", help="bundled HDRI name or an EXR path (default: forest)")
    d.add_argument("--lights", type=int, default=30, help="number of SRBF lights (default: 30)")
    d.add_argument("--size", type=int, default=128, help="swatch image size in pixels (default: 128)")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "demo":
            from . import demo
            demo.run(args.output, args.hdri, args.lights, args.size)
        return 0
    except (ValueError, OSError) as e:
        print(f"hair_lookdev: error: {e}", file=sys.stderr)
        return 1
