"""Command line of the project: ``python <repo> demo|... [options]``.

``demo`` runs the main job on the embedded default: a procedural groom on a head under the bundled
``forest.exr``, rendered with the GLSL closed form; images and ``report.md`` are written.
"""
from __future__ import annotations

import argparse
import sys


def _parser():
    p = argparse.ArgumentParser(prog="hair_lookdev", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    d = sub.add_parser("demo", help="render the embedded default scene")
    d.add_argument("--output", default="out/demo", help="output folder (default: out/demo)")
    d.add_argument("--hdri", default="forest", help="bundled HDRI name or an EXR path (default: forest)")
    d.add_argument("--lights", type=int, default=30, help="number of SRBF lights (default: 30)")
    d.add_argument("--size", type=int, default=512, help="image size in pixels (default: 512)")
    d.add_argument("--strands", type=int, default=10000, help="number of strands (default: 10000)")
    return p


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "demo":
            from . import demo
            demo.run(args.output, args.hdri, args.lights, args.size, args.strands)
        return 0
    except (ValueError, OSError) as e:
        print(f"hair_lookdev: error: {e}", file=sys.stderr)
        return 1
