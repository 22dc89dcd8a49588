"""The README's main job on the embedded default: a procedural groom on a head under ``forest.exr``.

Builds the scene in Blender (head mesh, Curves groom, world with the HDRI, camera), extracts it the
way the add-on does, fits the SRBF lights, bakes or loads the tables and renders with the GLSL
closed form: single scattering, per-light self-shadowing and dual-scattering multiple scattering.
Writes ``beauty.exr`` (the beauty as the main layer, layers R, TT, TRT, MS), one PNG per output, the map and its SRBF
fit, the table textures, and ``report.md`` with the frame time of each stage.
"""
from __future__ import annotations

import math
import os
import time

import numpy as np

from ..precompute import images, srbf, tables
from ..precompute.cache import write_bytes_atomic
from ..precompute.params import HairParams
from . import extract, groom
from .render.composite import beauty
from .render.shading import OUTPUTS
from .render_setup import new_renderer

BACKGROUND = 0.05                       # linear grey behind the hair in the PNGs


def bundled_hdri(name: str) -> str:
    """Path of one of Blender's bundled studio-light HDRIs, or ``name`` itself if it is a file."""
    if os.path.isfile(name):
        return name
    import bpy
    path = os.path.join(bpy.utils.system_resource('DATAFILES'), "studiolights", "world", name + ".exr")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"no bundled HDRI named {name!r} ({path}); pass an EXR path instead")
    return path


def sphere_triangles(radius, rings=32, segments=64):
    """World-space triangles (T, 3, 3) of a UV sphere at the origin."""
    th, ph = np.meshgrid(np.linspace(0, np.pi, rings + 1), np.linspace(0, 2 * np.pi, segments + 1), indexing="ij")
    p = radius * np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    a, b, c, d = p[:-1, :-1], p[1:, :-1], p[1:, 1:], p[:-1, 1:]
    return np.concatenate([np.stack([a, b, c], -2).reshape(-1, 3, 3), np.stack([a, c, d], -2).reshape(-1, 3, 3)])


CAMERA_EYE, CAMERA_TARGET = (0.62, 0.62, 0.12), (0.0, 0.0, -0.06)
CAMERA_LENS = 50.0                   # mm on Blender's 36 mm sensor


def camera_view(size, distance=1.0):
    """(view_proj, eye, pixel_factor) of the demo camera at ``distance`` times its distance, square ``size``."""
    fov = 2.0 * math.atan(18.0 / CAMERA_LENS)
    return extract.view_from_matrices(extract.look_at(np.asarray(CAMERA_EYE) * distance, CAMERA_TARGET),
                                      extract.perspective(fov, 1.0, 0.05, 20.0), size)


def environment_world(hdri_path, rotation_z_deg=0.0, strength=1.0, name="World"):
    """A world lit by an HDRI through an Environment Texture, turned about z by a Mapping node."""
    import bpy
    world = bpy.data.worlds.new(name)
    world.use_nodes = True
    nodes, links = world.node_tree.nodes, world.node_tree.links
    env = nodes.new('ShaderNodeTexEnvironment')
    env.image = bpy.data.images.load(hdri_path, check_existing=True)
    links.new(env.outputs["Color"], nodes["Background"].inputs["Color"])
    nodes["Background"].inputs["Strength"].default_value = strength
    if rotation_z_deg:
        coords, mapping = nodes.new('ShaderNodeTexCoord'), nodes.new('ShaderNodeMapping')
        mapping.inputs["Rotation"].default_value = (0.0, 0.0, math.radians(rotation_z_deg))
        links.new(coords.outputs["Generated"], mapping.inputs["Vector"])
        links.new(mapping.outputs["Vector"], env.inputs["Vector"])
    return world


def build_scene(hdri_path, n_strands, rotation_z_deg=0.0, strength=1.0, **groom_args):
    """The default scene in the current Blender file: head, groom (groom.head_groom with ``groom_args``),
    world (the HDRI turned by rotation_z_deg, at a strength), camera."""
    import bpy
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.view_settings.view_transform = 'Standard'
    tris = sphere_triangles(groom.HEAD_RADIUS)
    mesh = bpy.data.meshes.new("Head")
    mesh.from_pydata(tris.reshape(-1, 3).tolist(), [], np.arange(len(tris) * 3).reshape(-1, 3).tolist())
    scene.collection.objects.link(bpy.data.objects.new("Head", mesh))
    pos, offsets, radius = groom.head_groom(n_strands, **groom_args)
    hair = groom.make_curves_object("Groom", pos, offsets, radius, scene.collection)
    scene.world = environment_world(hdri_path, rotation_z_deg, strength)
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    scene.collection.objects.link(cam)
    from mathutils import Matrix             # (RNA matrix arrays are column-major: go through Matrix)
    cam.matrix_world = Matrix(np.linalg.inv(extract.look_at(CAMERA_EYE, CAMERA_TARGET)).tolist())
    cam.data.lens = CAMERA_LENS
    scene.camera = cam
    bpy.context.view_layer.update()
    return scene, hair, cam, tris


def over_background(img, head):
    """The hair over a grey backdrop, the head (a holdout in the frame: mask ``head``) black behind it."""
    out = img.copy()
    out[..., :3] += (BACKGROUND * (1.0 - head))[..., None] * (1.0 - img[..., 3:4])
    out[..., 3] = 1.0
    return out


def run(output: str, hdri: str, n_lights: int, size: int, n_strands: int = 10000) -> None:
    import bpy
    os.makedirs(output, exist_ok=True)
    t_start = time.perf_counter()
    hdri_path = bundled_hdri(hdri)
    scene, hair, cam, head = build_scene(hdri_path, n_strands)
    t0 = time.perf_counter()
    env, rotation, strength = extract.environment_from_world(scene.world)
    geom = extract.hair_from_object(hair, bpy.context.evaluated_depsgraph_get())
    t_extract = time.perf_counter() - t0
    lights, fit = srbf.fit_srbf_cached(env, n_lights)
    lights = lights.rotated(rotation).scaled(strength)
    tabs, tinfo = tables.load_or_bake()

    t0 = time.perf_counter()
    renderer = new_renderer(tabs)
    t_init = time.perf_counter() - t0
    renderer.set_geometry(geom)
    renderer.set_occluders(head)
    prm = HairParams()
    view_proj, eye, pixel = extract.camera_view(cam, size, size)
    stages = {}
    for stage, multiple, shadows in (("single scattering", False, False), ("+ self-shadowing", False, True),
                                     ("+ multiple scattering", True, True)):
        renderer.set_lighting(prm, lights, multiple=multiple, shadows=shadows)
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            lobes = renderer.render(view_proj, eye, size, size, pixel)
            times.append(time.perf_counter() - t0)
        stages[stage] = times
    maps = renderer.opacity_maps()
    t_maps = stages["+ self-shadowing"][0] - min(stages["+ self-shadowing"])
    layers = dict(lobes, beauty=beauty(lobes))
    images.write_exr(os.path.join(output, "beauty.exr"), {"": layers["beauty"], **lobes})   # beauty: the main layer
    exposure = -float(np.log2(max(np.percentile(layers["beauty"][..., :3].max(-1)[layers["beauty"][..., 3] > 0.5],
                                                99.5), 1e-6)))
    head = renderer.read_gbuffer(size, size)["coverage"][..., 1]     # the occluder mark (occluder_frag.glsl)
    for name, img in layers.items():
        images.write_png(os.path.join(output, f"{name}.png"), over_background(img, head), exposure)

    preview = env.downsample(256, 512)
    env_exposure = -float(np.log2(max(np.percentile(preview.luminance(), 99), 1e-6)))
    images.write_png(os.path.join(output, "env.png"), preview.radiance, env_exposure)
    images.write_png(os.path.join(output, "env_srbf.png"), lights.rotated(rotation.T).scaled(1.0 / strength)
                     .radiance(preview.directions), env_exposure)
    write_table_images(tabs, os.path.join(output, "tables"))

    stage_rows = "".join(f"| frame {size}x{size}, {stage} | {min(t):.2f} s best of 3 ({', '.join(f'{x:.2f}' for x in t)}) |\n"
                         for stage, t in stages.items())
    report = f"""# hair_lookdev demo

| item | value |
|---|---|
| scene | head + {geom.n_curves} strands x {len(geom.positions) // max(geom.n_curves, 1)} points, camera 50 mm |
| HDRI | `{os.path.basename(hdri_path)}` {env.shape[1]}x{env.shape[0]} (world Environment Texture) |
| SRBF lights | {fit.n_lights} of {fit.n_requested} requested, fit {fit.seconds:.2f} s (cache {'hit' if fit.cache_hit else 'miss'}) |
| fit error | image error (as a hair sees it) {fit.seen_l2:.3f}, map relative L2 {fit.rel_l2:.3f}, log-RMSE {fit.log_rmse:.3f}, power ratio {fit.power_ratio:.3f} |
| tables | {'loaded from cache' if tinfo['cache_hit'] else 'baked'} in {tinfo['seconds'] * 1e3:.0f} ms |
| extraction | {t_extract * 1e3:.0f} ms |
| renderer start (shaders, table upload) | {t_init:.2f} s |
{stage_rows}| opacity maps ({fit.n_lights} lights, {renderer.shadow_settings.size}^2 each) | built in about {t_maps:.2f} s (first shadowed frame minus the best), {maps.memory_bytes / 2 ** 20:.0f} MiB |
| total | {time.perf_counter() - t_start:.1f} s |

Frame times are on this machine's GPU (no real GPU: Mesa llvmpipe on the CPU cores); multiple scattering
runs at half rate (2x2 blocks).  Images: `beauty.png` (R + TT + TRT + MS), `{'.png`, `'.join(OUTPUTS)}.png`,
`beauty.exr` (linear, premultiplied: the beauty as the main layer R G B A, layers R, TT, TRT, MS), `env.png` / `env_srbf.png` (the map
and its fit), `tables/*.png`.
"""
    write_bytes_atomic(os.path.join(output, "report.md"), report.encode())
    print(report)


def write_table_images(tabs: tables.Tables, folder: str) -> None:
    """Each table texture's channels side by side, each normalised to its maximum."""
    os.makedirs(folder, exist_ok=True)
    for name, layout in tabs.texture_layout().items():
        tex = layout["array"]
        scale = np.maximum(np.abs(tex).max(axis=(0, 1)), 1e-30)
        tiles = [np.repeat((np.abs(tex[::-1, :, c]) / scale[c])[..., None], 3, -1)
                 for c, meaning in enumerate(layout["channels"]) if meaning != "-"]
        images.write_png(os.path.join(folder, name + ".png"), np.concatenate(tiles, axis=1))
