"""Command line of the project.

``python <repo> demo`` renders the embedded default scene (a procedural groom on a head under the
bundled ``forest.exr``) and writes images and ``report.md``.  ``python <repo> render SCENE.blend ...``
and, inside Blender, ``blender -b SCENE.blend -c hair_lookdev render ...`` render a frame range of a
scene with the look (see ``addon/batch.py``).  Exit status 0 on success, 1 with a one-line reason.
"""
from __future__ import annotations

import argparse
import os
import sys


def _parser(with_blend_file: bool):
    p = argparse.ArgumentParser(prog="hair_lookdev", description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="command", required=True)
    if with_blend_file:
        d = sub.add_parser("demo", help="render the embedded default scene")
        d.add_argument("--output", default="out/demo", help="output folder (default: out/demo)")
        d.add_argument("--hdri", default="forest", help="bundled HDRI name or an EXR path (default: forest)")
        d.add_argument("--lights", type=int, default=30, help="number of SRBF lights (default: 30)")
        d.add_argument("--size", type=int, default=512, help="image size in pixels (default: 512)")
        d.add_argument("--strands", type=int, default=10000, help="number of strands (default: 10000)")
    from . import batch
    r = sub.add_parser("render", help="render a frame range of a scene with the hair look")
    if with_blend_file:
        r.add_argument("blend", help="the .blend file to render")
    batch.add_arguments(r)
    return p


def _frames_attached(argv):
    """argv with the value of --frames attached to it (--frames=-5--2): argparse takes a separate value
    that starts with '-' for an option unless it reads as one negative number (Blender's negative frame
    ranges, addon/batch.py frame_range)."""
    out, args = [], iter(argv)
    for arg in args:
        out.append(f"{arg}={next(args, '')}" if arg == "--frames" else arg)
    return out


def main(argv=None, with_blend_file=True) -> int:
    """Entry point of ``python <repo>`` (with_blend_file) and of Blender's ``-c hair_lookdev``."""
    try:
        args = _parser(with_blend_file).parse_args(_frames_attached(sys.argv[1:] if argv is None else argv))
    except SystemExit as e:                       # --help or a usage error: argparse printed it
        return int(e.code or 0)
    try:
        if args.command == "demo":
            from . import demo
            demo.run(args.output, args.hdri, args.lights, args.size, args.strands)
        else:
            _render(args, with_blend_file)
        return 0
    except (ValueError, OSError, RuntimeError) as e:
        print(f"hair_lookdev: error: {str(e).splitlines()[0]}", file=sys.stderr)
        return 1


def _render(args, with_blend_file):
    import bpy
    from . import batch
    if with_blend_file:
        if not os.path.isfile(args.blend):
            raise batch.BatchError(f"blend file not found: {args.blend}")
        bpy.ops.wm.open_mainfile(filepath=args.blend)
        from .. import register
        if not hasattr(bpy.types.Object, "hair_look"):
            register()                            # the look settings stored in the file become readable
    batch.render_frames(bpy.context.scene, args)


def blender_command(argv) -> int:
    """``blender -b scene.blend -c hair_lookdev ...`` (registered with bpy.utils.register_cli_command)."""
    return main(list(argv), with_blend_file=False)


_cli_handle = None


def register():
    import bpy
    global _cli_handle
    if hasattr(bpy.utils, "register_cli_command"):
        _cli_handle = bpy.utils.register_cli_command("hair_lookdev", blender_command)


def unregister():
    import bpy
    global _cli_handle
    if _cli_handle is not None:
        bpy.utils.unregister_cli_command(_cli_handle)
        _cli_handle = None
