"""Any world as an equirectangular map: Cycles renders the world's lighting branch through a panoramic
camera, and the map is fitted like an HDRI (docs/lighting.md).

A world that is one Environment Texture through a Background keeps the fast path of
``extract.environment_from_world`` (its pixels, a rotation, a strength); every other node tree (mixes,
adds, a plain colour, a Sky Texture, Light Path tricks, node groups) is baked here.  A Light Path's
*Is Camera Ray* output is 0 in the bake: the hair is lit with what the world shows to light rays, not with
the backdrop the camera sees, and a warning says so.
"""
from __future__ import annotations

import collections
import hashlib
import math
import os
import shutil
import tempfile
import warnings

import bpy
import numpy as np

from ..precompute.envmap import EnvMapError, EnvMapWarning
from .extract import image_radiance

BAKE_HEIGHT = 512          # 1024 x 512 texels of 0.35 degrees: a 0.5 degree sun covers whole texels
BAKE_SAMPLES = 16          # stratified samples per texel
HOT_FRACTION = 0.01        # a sun: the texels above this fraction of the brightest one, ...
HOT_BOX = 32               # ... when they fit in a square of this many texels a side, ...
HOT_SAMPLES = 2048         # ... are rendered again with this many samples (a 0.5 degree disc's power to 0.5 %)
_CACHE_SIZE = 4
_DATA_OF = {'SCENE': "scenes", 'OBJECT': "objects", 'CAMERA': "cameras", 'WORLD': "worlds", 'NODETREE': "node_groups",
            'IMAGE': "images"}       # the bake's temporary data blocks, by kind
_cache = collections.OrderedDict()     # world fingerprint -> radiance (H, W, 3), rows top-down
# Node properties that draw the editor, not the light.
_LAYOUT = {"location", "location_absolute", "width", "height", "name", "label", "parent", "select", "color",
           "use_custom_color", "show_options", "show_preview", "hide", "show_texture", "warning_propagation",
           "dimensions", "width_hidden", "bl_idname", "bl_label", "bl_description", "bl_icon",
           "bl_width_default", "bl_width_min", "bl_width_max", "bl_height_default", "bl_height_min",
           "bl_height_max", "bl_static_type", "type", "rna_type", "internal_links", "inputs", "outputs"}


def world_fingerprint(world) -> str:
    """A hash of everything in the world's node tree that changes its light: nodes, their settings and
    unlinked input values, links, images (name, file, size, unsaved edits) and node groups, recursively."""
    h = hashlib.sha1()
    _hash_tree(h, world.node_tree, set())
    return h.hexdigest()


def _hash_tree(h, tree, seen):
    if tree is None or tree.name in seen:
        return
    seen.add(tree.name)
    h.update(tree.name.encode())
    for node in sorted(tree.nodes, key=lambda n: n.name):
        h.update(repr((node.bl_idname, node.name, node.mute, _settings(node))).encode())
        for socket in node.inputs:
            if not socket.is_linked and hasattr(socket, "default_value"):
                h.update(repr((socket.identifier, _value(socket.default_value))).encode())
        if getattr(node, "node_tree", None) is not None:
            _hash_tree(h, node.node_tree, seen)
    for link in tree.links:
        h.update(repr((link.from_node.name, link.from_socket.identifier, link.to_node.name,
                       link.to_socket.identifier, link.is_muted)).encode())


def _settings(node):
    out = []
    for p in node.bl_rna.properties:
        if p.identifier in _LAYOUT or p.type == 'COLLECTION':
            continue
        value = getattr(node, p.identifier, None)
        if isinstance(value, bpy.types.Image):
            value = (value.name, value.filepath, tuple(value.size), value.is_dirty,
                     value.colorspace_settings.name, value.source)
        elif isinstance(value, bpy.types.ID):
            value = value.name
        out.append((p.identifier, _value(value)))
    return out


def _value(v):
    return tuple(v) if hasattr(v, "__len__") and not isinstance(v, str) else v


def baked_radiance(world, height=BAKE_HEIGHT, samples=BAKE_SAMPLES):
    """(H, W, 3) float32 radiance, rows top-down, of the world as Cycles lights with it, baked once per
    node-tree content (an in-memory cache of the last few worlds)."""
    key = (world_fingerprint(world), height, samples)
    if key in _cache:
        _cache.move_to_end(key)
    else:
        _cache[key] = _bake(world, height, samples)
        while len(_cache) > _CACHE_SIZE:
            _cache.popitem(last=False)
    return _cache[key]


def _bake(world, height, samples):
    if not hasattr(bpy.types.Scene, "cycles"):
        raise EnvMapError("baking a world that is not a single Environment Texture needs Cycles: enable the "
                          "Cycles add-on, or light with an HDRI file (Lighting > Environment > File)")
    folder = tempfile.mkdtemp(prefix="hair_lookdev_world_")
    made = []
    try:
        scene = _bake_scene(_lighting_copy(world, made), height, samples, folder, made)
        radiance = _render(scene, made)
        box = hot_spot(radiance)
        if box is not None:
            (r0, r1), (c0, c1) = box
            radiance[r0:r1, c0:c1] = _render(scene, made, box)
        return radiance
    finally:
        for block in reversed(made):
            _remove(block)
        shutil.rmtree(folder, ignore_errors=True)


def hot_spot(radiance):
    """((row0, row1), (col0, col1)): the texels around the brightest one that are above HOT_FRACTION of
    it, grown by a texel, when they fit in HOT_BOX texels a side (a sun); else None."""
    lum = radiance.max(axis=-1)
    r, c = np.unravel_index(int(np.argmax(lum)), lum.shape)
    h, w = lum.shape
    rows = slice(max(r - HOT_BOX, 0), min(r + HOT_BOX + 1, h))
    cols = slice(max(c - HOT_BOX, 0), min(c + HOT_BOX + 1, w))
    hot_r, hot_c = np.nonzero(lum[rows, cols] >= HOT_FRACTION * lum[r, c])
    r0, r1 = rows.start + hot_r.min() - 1, rows.start + hot_r.max() + 2
    c0, c1 = cols.start + hot_c.min() - 1, cols.start + hot_c.max() + 2
    if max(r1 - r0, c1 - c0) > HOT_BOX:
        return None
    return (max(r0, 0), min(r1, h)), (max(c0, 0), min(c1, w))


def _render(scene, made, box=None):
    """Radiance (rows top-down) of the bake scene, or of the texel ``box`` of it at HOT_SAMPLES."""
    r = scene.render
    r.use_border = r.use_crop_to_border = box is not None
    scene.cycles.samples = scene["hair_lookdev_samples"] if box is None else HOT_SAMPLES
    if box is not None:
        (r0, r1), (c0, c1) = box
        h, w = r.resolution_y, r.resolution_x
        r.border_min_x, r.border_max_x = c0 / w, c1 / w
        r.border_min_y, r.border_max_y = 1.0 - r1 / h, 1.0 - r0 / h
    with bpy.context.temp_override(scene=scene):
        bpy.ops.render.render(write_still=True, scene=scene.name)
    image = bpy.data.images.load(bpy.path.abspath(r.filepath), check_existing=False)
    made.append(image)
    pixels = image_radiance(image)[..., :3]
    if box is not None and pixels.shape[:2] != (r1 - r0, c1 - c0):
        raise EnvMapError(f"the world bake's sun region came back {pixels.shape[1]}x{pixels.shape[0]} instead "
                          f"of {c1 - c0}x{r1 - r0} texels: report this with the world")
    return np.array(pixels, np.float32)


def _lighting_copy(world, made):
    """A copy of ``world`` whose Light Path *Is Camera Ray* outputs (in node groups too) read 0."""
    lit = world.copy()
    made.append(lit)
    if _camera_ray_to_zero(lit.node_tree, made, set()):
        warnings.warn(f"the world {world.name!r} shows the camera something else than the light (a Light Path "
                      "'Is Camera Ray' switch): the hair is lit with the lighting branch", EnvMapWarning,
                      stacklevel=4)
    return lit


def _camera_ray_to_zero(tree, made, seen) -> bool:
    """Relink every use of a Light Path's Is Camera Ray to a Value node of 0; node groups are copied
    first so the original stays untouched.  -> whether any was found."""
    found = False
    for node in list(tree.nodes):
        if getattr(node, "node_tree", None) is not None and node.node_tree.name not in seen:
            group = node.node_tree.copy()
            made.append(group)
            seen.add(group.name)
            node.node_tree = group
            found |= _camera_ray_to_zero(group, made, seen)
        if node.bl_idname != 'ShaderNodeLightPath':
            continue
        for link in list(node.outputs["Is Camera Ray"].links):
            zero = tree.nodes.new('ShaderNodeValue')
            zero.outputs[0].default_value = 0.0
            tree.links.new(zero.outputs[0], link.to_socket)
            found = True
    return found


def _bake_scene(world, height, samples, folder, made):
    """A scene of nothing but ``world`` and an equirectangular camera whose image has the Environment
    Texture's lat-long layout (the camera looks along world +X, the image's centre; docs/lighting.md),
    to be rendered by Cycles on the CPU, direct light only, into a float EXR in ``folder``."""
    scene = bpy.data.scenes.new("hair_lookdev world bake")
    made.append(scene)
    data = bpy.data.cameras.new("hair_lookdev world bake")
    made.append(data)
    data.type, data.panorama_type = 'PANO', 'EQUIRECTANGULAR'
    camera = bpy.data.objects.new("hair_lookdev world bake", data)
    made.append(camera)
    camera.rotation_euler = (0.5 * math.pi, 0.0, -0.5 * math.pi)
    scene.collection.objects.link(camera)
    scene.camera, scene.world = camera, world
    r, cy = scene.render, scene.cycles
    r.engine, r.resolution_x, r.resolution_y, r.resolution_percentage = 'CYCLES', 2 * height, height, 100
    r.film_transparent, r.use_compositing, r.use_sequencer = False, False, False
    r.image_settings.file_format, r.image_settings.color_depth = 'OPEN_EXR', '32'
    r.image_settings.color_mode = 'RGB'
    r.filepath = os.path.join(folder, "world.exr")
    scene["hair_lookdev_samples"] = samples
    cy.device, cy.samples, cy.use_adaptive_sampling, cy.use_denoising = 'CPU', samples, False, False
    cy.pixel_filter_type, cy.filter_width = 'BOX', 1.0
    cy.max_bounces = 0
    cy.sample_clamp_direct = cy.sample_clamp_indirect = 0.0
    return scene


def _remove(block):
    getattr(bpy.data, _DATA_OF[block.id_type]).remove(block)
