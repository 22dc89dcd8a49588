"""Batch renders of the look: ``blender -b scene.blend -c hair_lookdev render ...`` or ``python . render``.

Every frame of the range: the scene's hair objects (those with the look enabled, or every Curves
object when none is) are extracted, the scene's meshes are holdouts (they hide the hair; colour and
alpha 0 there), and the frame is rendered through the scene camera with the same renderer as the
viewport.  Each frame is written atomically as one EXR, linear and premultiplied, in the standard
multi-layer form (the beauty as the main layer R, G, B, A; layers R, TT, TRT and MS as <layer>.R ..
<layer>.A; the camera's worldToCamera and worldToNDC matrices and each object's look in the header),
and a PNG of the beauty through the scene's colour management, as Blender writes its render output.
``--output`` follows Blender's output paths (``//`` is the .blend file's folder, the last run of ``#``
in the file name the frame number); ``--skip-existing`` resumes an interrupted sequence.
"""
from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import os
import re
import time

import numpy as np

from ..precompute import images, srbf
from ..precompute.cache import atomic_path
from . import extract
from .paths import user_cache
from .render.opacity_maps import ShadowSettings
from .render.composite import beauty
from .render.shading import OUTPUTS
from .render_setup import new_renderer

FRAME_RANGE = re.compile(r"\s*(-?\d+)\s*(?:-\s*(-?\d+)\s*)?")
DEFAULT_NAME = "frame_####"             # the file name pattern in an --output folder without '#'
LAYERS = ("",) + OUTPUTS                # the EXR's layers: '' is the beauty (the main layer)
# OpenEXR's standard camera attributes (row vectors, p' = p M, as Imath multiplies): worldToCamera maps
# into a left-handed camera space, +z the view direction (Blender's camera looks down -z);
# worldToNDC maps onto the image, (0, 0) its top-left and (1, 1) its bottom-right corner, after the
# divide by w (clip space has y up and runs -1 .. 1)
CAMERA_FROM_VIEW = np.diag([1.0, 1.0, -1.0, 1.0])
NDC_FROM_CLIP = np.array([[0.5, 0.0, 0.0, 0.5], [0.0, -0.5, 0.0, 0.5], [0.0, 0.0, 1.0, 0.0],
                          [0.0, 0.0, 0.0, 1.0]])
# the PNG as Blender's render output writes it; the scene's own output settings are restored after
PNG_SETTINGS = (("media_type", 'IMAGE'), ("file_format", 'PNG'), ("color_mode", 'RGBA'), ("color_depth", '8'))


class BatchError(RuntimeError):
    """A batch render cannot run; the message is the one-line reason printed before exiting."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--frames", default=None,
                   help="frame range START-END or a single frame, negative as in Blender: -5--2 (default: current)")
    p.add_argument("--camera", default=None, help="camera object name (default: the scene camera)")
    p.add_argument("--resolution", default=None, help="WIDTHxHEIGHT (default: the scene's render size)")
    p.add_argument("--output", default="out/render",
                   help="output folder (files frame_####.exr, .png), or a path whose file name holds #### for "
                        "the frame number; // is the .blend file's folder (default: out/render)")
    p.add_argument("--env", default=None, help="equirectangular EXR to light with instead of the world")
    p.add_argument("--lights", type=int, default=None, help="SRBF lights (default: each object's setting, 30)")
    p.add_argument("--png", action=argparse.BooleanOptionalAction, default=True, help="also write PNGs")
    p.add_argument("--skip-existing", action="store_true",
                   help="keep frames whose EXR reads back whole and whose PNG exists")


def frame_range(text, scene):
    """The frames of --frames (START-END or one frame; negative frames as in Blender: -5--2, -3), within
    Blender's frame limits (those of Scene.frame_current, -1048574 .. 1048574)."""
    if text is None:
        return [scene.frame_current]
    match = FRAME_RANGE.fullmatch(text)
    if match is None:
        raise BatchError(f"bad frame range {text!r}: use START-END or a single frame number (negative: -5--2)")
    start = int(match[1])
    end = start if match[2] is None else int(match[2])
    if end < start:
        raise BatchError(f"bad frame range {text!r}: the end frame is before the start frame")
    limits = type(scene).bl_rna.properties["frame_current"]
    if start < limits.hard_min or end > limits.hard_max:
        raise BatchError(f"bad frame range {text!r}: Blender's frames run from {limits.hard_min} to "
                         f"{limits.hard_max}")
    return list(range(start, end + 1))


def light_count(n):
    """--lights: None (each object's own setting) or a count of at least 1."""
    if n is not None and n < 1:
        raise BatchError(f"bad light count --lights {n}: fit at least 1 SRBF light, or leave --lights out "
                         "for each object's setting")
    return n


def frame_paths(output, frame):
    """(EXR, PNG) paths of a frame for --output as Blender reads an output path: ``//`` is the .blend
    file's folder; the last run of '#' in the file name is the frame number, zero-padded to the run's
    length (a negative frame's sign before the digits, -0005); a path without '#' in its file name is a
    folder of frame_####.exr / .png."""
    import bpy
    if output.startswith("//") and not bpy.data.filepath:
        raise BatchError(f"--output {output!r} is relative to the .blend file, which is not saved: save it "
                         "or give a path without //")
    path = bpy.path.abspath(output)
    if "#" not in os.path.basename(path):
        path = os.path.join(path, DEFAULT_NAME)
    folder, name = os.path.split(path)
    run = list(re.finditer("#+", name))[-1]
    stem = os.path.join(folder, name[:run.start()] + "%.*d" % (len(run[0]), frame) + name[run.end():])
    return stem + ".exr", stem + ".png"


def frame_complete(exr, png, size):
    """Whether a frame's outputs are all there and whole: the EXR reads back with every layer at ``size``
    (height, width), and the PNG (None: not written) exists."""
    if not os.path.isfile(exr) or (png is not None and not os.path.isfile(png)):
        return False
    try:
        layers = images.read_exr(exr)
    except images.ExrError:
        return False
    return sorted(layers) == sorted(LAYERS) and all(v.shape == (*size, 4) for v in layers.values())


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


def look_record(prm, lobes, lights, gains, switches, shadow):
    """An object's look as the EXR header holds it (angles in radians, as HairParams)."""
    return {"params": dataclasses.asdict(prm), "lobes": list(lobes),
            "lights": dict(zip(("count", "fit_target"), lights)), "gains": dict(zip(OUTPUTS, gains)),
            **dict(zip(("multiple", "shadows", "ms_half_rate", "light_cull", "segment_cap"), switches)),
            "shadow_map": dataclasses.asdict(shadow)}


def header(cam, view_proj, looks):
    """EXR header attributes of a frame: the camera's matrices (OpenEXR's worldToCamera, worldToNDC) and
    the looks {object name: look_record} as JSON (hairLookdev:looks)."""
    view = np.linalg.inv(np.array(cam.matrix_world))
    return {"worldToCamera": (CAMERA_FROM_VIEW @ view).T, "worldToNDC": (NDC_FROM_CLIP @ view_proj).T,
            "hairLookdev:looks": json.dumps(looks, sort_keys=True)}


def environment(scene, env_path):
    if env_path is not None:
        if not os.path.isfile(env_path):
            raise BatchError(f"environment file not found: {env_path}")
        return extract.environment_file(env_path), np.eye(3), 1.0
    try:
        return extract.environment_from_world(scene.world)
    except ValueError as e:
        raise BatchError(f"{e} (or pass --env FILE.exr)") from None


def light_fitter(env, rotation, strength):
    """fit((count, target error)) -> the environment's SRBF lights in world space, fitted once per key."""
    fitted = {}

    def fit(key):
        if key not in fitted:
            lights, _ = srbf.fit_srbf_to_error(env, key[1], key[0], user_cache())
            fitted[key] = lights.rotated(rotation).scaled(strength)
        return fitted[key]
    return fit


def over(front, back):
    return front + back * (1.0 - front[..., 3:4])


def render_frame(scene, cam, renderer, fit, size, n_lights):
    """The current frame's hair at size (width, height): ({layer: (H, W, 4)}, '' the beauty; the EXR
    header attributes)."""
    import bpy
    width, height = size
    depsgraph = bpy.context.evaluated_depsgraph_get()
    renderer.set_occluders(mesh_triangles(scene, depsgraph))
    view_proj, eye, pixel = extract.camera_view(cam, width, height)
    total, looks = None, {}
    for obj in scene_hair(scene):
        prm, lobes, lights, gains, switches, renderer.shadow_settings = settings_of(obj)
        multiple, shadows, renderer.ms_half_rate, renderer.cull_fraction, renderer.segment_cap = switches
        lights = (n_lights, 0.0) if n_lights else lights           # (light count or the most, target error)
        renderer.set_geometry(extract.hair_from_object(obj, depsgraph), key=obj.name)
        renderer.set_lighting(prm, fit(lights), lobes, multiple, shadows)
        layers = renderer.render(view_proj, eye, width, height, pixel, key=obj.name)
        layers[""] = beauty(layers, gains)
        total = layers if total is None else {k: over(v, total[k]) for k, v in layers.items()}
        looks[obj.name] = look_record(prm, lobes, lights, gains, switches, renderer.shadow_settings)
    return total, header(cam, view_proj, looks)


@contextlib.contextmanager
def png_output(scene):
    """The scene's output set to an 8-bit RGBA PNG for the block (its colour management untouched)."""
    settings = scene.render.image_settings
    wanted = [(name, value) for name, value in PNG_SETTINGS if hasattr(settings, name)]   # media_type: 5.0
    saved = [(name, getattr(settings, name)) for name, _ in wanted]
    try:
        for name, value in wanted:
            setattr(settings, name, value)
        yield
    finally:
        for name, value in saved:
            setattr(settings, name, value)


def write_png(path, linear, scene):
    """Premultiplied linear RGBA (H, W, 4), rows top-down, as an 8-bit PNG through the scene's colour
    management (display, view transform, look, exposure, gamma, curves; or the output's override), as
    Blender writes its render output (Image.save_render), atomically."""
    import bpy
    h, w = linear.shape[:2]
    img = bpy.data.images.new(".hair_lookdev_png", w, h, alpha=True, float_buffer=True)
    try:
        img.pixels.foreach_set(np.ascontiguousarray(linear[::-1], np.float32).ravel())
        with png_output(scene), atomic_path(path, suffix=".png") as tmp:
            img.save_render(tmp, scene=scene)
    finally:
        bpy.data.images.remove(img)


def render_frames(scene, args, log=print) -> list:
    """Render the frame range; returns the EXR paths written (or kept with --skip-existing)."""
    cam = scene.objects.get(args.camera) if args.camera else scene.camera
    if cam is None or cam.type != 'CAMERA':
        raise BatchError(f"no camera {args.camera!r} in the scene" if args.camera else
                         "the scene has no camera: set one or pass --camera NAME")
    frames = frame_range(args.frames, scene)
    width, height = resolution(args.resolution, scene)
    n_lights = light_count(args.lights)
    outputs = [frame_paths(args.output, frame) for frame in frames]
    images.openexr()                     # the wheel is there, before a frame renders
    fit = light_fitter(*environment(scene, args.env))
    renderer = new_renderer()
    written = []
    for i, (frame, (exr, png)) in enumerate(zip(frames, outputs)):
        png = png if args.png else None
        if args.skip_existing and frame_complete(exr, png, (height, width)):
            log(f"frame {frame} ({i + 1}/{len(frames)}): exists, skipped")
            written.append(exr)
            continue
        t0 = time.perf_counter()
        scene.frame_set(frame)
        layers, attributes = render_frame(scene, cam, renderer, fit, (width, height), n_lights)
        os.makedirs(os.path.dirname(exr), exist_ok=True)
        images.write_exr(exr, layers, attributes)
        if png is not None:
            write_png(png, layers[""], scene)
        written.append(exr)
        log(f"frame {frame} ({i + 1}/{len(frames)}): {time.perf_counter() - t0:.2f} s -> {exr}")
    return written
