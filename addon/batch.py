"""Batch renders of the look: ``blender -b scene.blend -c hair_lookdev render ...`` or ``python . render``.

Every frame of the range: the scene's hair objects (those with the look enabled, or every Curves
object when none is) are extracted, the scene's meshes hide them, and the frame is rendered through
the scene camera with the same renderer as the viewport.  Each frame is written as one EXR with the
layers R, TT, TRT, MS and beauty (linear, premultiplied) and a PNG (sRGB, Standard view) of the beauty,
each atomically; ``--skip-existing`` resumes an interrupted sequence.
"""
from __future__ import annotations

import argparse
import os
import time

import numpy as np

from ..precompute import images, srbf
from . import extract
from .paths import user_cache
from .opacity_maps import ShadowSettings
from .renderer import HairRenderer, beauty


class BatchError(RuntimeError):
    """A batch render cannot run; the message is the one-line reason printed before exiting."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--frames", default=None, help="frame range START-END or a single frame (default: current)")
    p.add_argument("--camera", default=None, help="camera object name (default: the scene camera)")
    p.add_argument("--resolution", default=None, help="WIDTHxHEIGHT (default: the scene's render size)")
    p.add_argument("--output", default="out/render", help="output folder (default: out/render)")
    p.add_argument("--env", default=None, help="equirectangular EXR to light with instead of the world")
    p.add_argument("--lights", type=int, default=None, help="SRBF lights (default: each object's setting, 30)")
    p.add_argument("--png", action=argparse.BooleanOptionalAction, default=True, help="also write PNGs")
    p.add_argument("--skip-existing", action="store_true", help="keep frames whose EXR already exists")


def frame_range(text, scene):
    if text is None:
        return [scene.frame_current]
    try:
        parts = [int(x) for x in text.split("-", 1)] if "-" in text.lstrip("-") else [int(text)]
    except ValueError:
        raise BatchError(f"bad frame range {text!r}: use START-END or a single frame number") from None
    start, end = parts[0], parts[-1]
    if end < start:
        raise BatchError(f"bad frame range {text!r}: the end frame is before the start frame")
    return list(range(start, end + 1))


def resolution(text, scene):
    if text is None:
        pct = scene.render.resolution_percentage / 100.0
        return max(1, int(scene.render.resolution_x * pct)), max(1, int(scene.render.resolution_y * pct))
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise BatchError(f"bad resolution {text!r}: use WIDTHxHEIGHT, e.g. 512x512") from None
    if not (1 <= w <= 16384 and 1 <= h <= 16384):
        raise BatchError(f"bad resolution {text!r}: each side must be 1 .. 16384 pixels")
    return w, h


def scene_hair(scene):
    curves = [o for o in scene.objects if o.type == 'CURVES' and o.visible_get()]
    looked = [o for o in curves if getattr(getattr(o, "hair_look", None), "enabled", False)]
    if not curves:
        raise BatchError("the scene has no hair (Curves) objects to render")
    return looked or curves


def mesh_triangles(scene, depsgraph):
    """World-space triangles of the scene's visible meshes (they hide the hair)."""
    tris = []
    for obj in scene.objects:
        if obj.type != 'MESH' or not obj.visible_get():
            continue
        mesh = obj.evaluated_get(depsgraph).to_mesh()
        try:
            mesh.calc_loop_triangles()
            n = len(mesh.loop_triangles)
            if n:
                verts = np.empty(len(mesh.vertices) * 3, np.float32)
                mesh.vertices.foreach_get("co", verts)
                idx = np.empty(n * 3, np.int32)
                mesh.loop_triangles.foreach_get("vertices", idx)
                m = np.array(obj.matrix_world)
                world = verts.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
                tris.append(world[idx].reshape(-1, 3, 3))
        finally:
            obj.evaluated_get(depsgraph).to_mesh_clear()
    return np.concatenate(tris) if tris else np.zeros((0, 3, 3), np.float32)


def settings_of(obj):
    look = getattr(obj, "hair_look", None)
    if look is None:
        from ..precompute.params import HairParams
        return (HairParams(), ("R", "TT", "TRT"), (30, 0.0), (1.0, 1.0, 1.0, 1.0), (True, True, False, 0.0, 8),
                ShadowSettings())
    return (look.to_params(), look.lobes(solo=False), (look.n_lights, look.fit_target), look.gains(solo=False),
            (look.multiple(solo=False), look.use_shadows, look.ms_half_rate, look.light_cull, look.segment_cap()),
            look.shadow_settings())


def environment(scene, env_path):
    if env_path is not None:
        if not os.path.isfile(env_path):
            raise BatchError(f"environment file not found: {env_path}")
        return extract.environment_file(env_path), np.eye(3), 1.0
    try:
        return extract.environment_from_world(scene.world)
    except ValueError as e:
        raise BatchError(f"{e} (or pass --env FILE.exr)") from None


def over(front, back):
    return front + back * (1.0 - front[..., 3:4])


def render_frames(scene, args, log=print) -> list:
    """Render the frame range; returns the EXR paths written (or kept with --skip-existing)."""
    import bpy
    cam = scene.objects.get(args.camera) if args.camera else scene.camera
    if cam is None or cam.type != 'CAMERA':
        raise BatchError(f"no camera {args.camera!r} in the scene" if args.camera else
                         "the scene has no camera: set one or pass --camera NAME")
    frames = frame_range(args.frames, scene)
    width, height = resolution(args.resolution, scene)
    os.makedirs(args.output, exist_ok=True)
    env, rotation, strength = environment(scene, args.env)
    renderer = HairRenderer()
    fitted = {}
    written = []
    for i, frame in enumerate(frames):
        path = os.path.join(args.output, f"frame_{frame:04d}.exr")
        if args.skip_existing and os.path.isfile(path):
            log(f"frame {frame} ({i + 1}/{len(frames)}): exists, skipped")
            written.append(path)
            continue
        t0 = time.perf_counter()
        scene.frame_set(frame)
        depsgraph = bpy.context.evaluated_depsgraph_get()
        renderer.set_occluders(mesh_triangles(scene, depsgraph))
        view_proj, eye, pixel = extract.camera_view(cam, width, height)
        total = None
        for obj in scene_hair(scene):
            prm, lobes, fit, gains, switches, renderer.shadow_settings = settings_of(obj)
            multiple, shadows, renderer.ms_half_rate, renderer.cull_fraction, renderer.segment_cap = switches
            n = (args.lights, 0.0) if args.lights else fit           # (light count or the most, target error)
            if n not in fitted:
                lights, _ = srbf.fit_srbf_to_error(env, n[1], n[0], user_cache())
                fitted[n] = lights.rotated(rotation).scaled(strength)
            renderer.set_geometry(extract.hair_from_object(obj, depsgraph), key=obj.name)
            renderer.set_lighting(prm, fitted[n], lobes, multiple, shadows)
            layers = renderer.render(view_proj, eye, width, height, pixel, key=obj.name)
            layers["beauty"] = beauty(layers, gains)
            total = layers if total is None else {k: over(v, total[k]) for k, v in layers.items()}
        images.write_exr(path, total)
        if args.png:
            images.write_png(path[:-4] + ".png", total["beauty"])
        written.append(path)
        log(f"frame {frame} ({i + 1}/{len(frames)}): {time.perf_counter() - t0:.2f} s -> {path}")
    return written
