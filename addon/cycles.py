"""Cycles export and import (a Principled Hair BSDF material of either model and any colour
parametrisation from the look settings, and back) and Cycles reference renders.

The mapping (``precompute/principled.py``, docs/algorithm.md §11) makes the viewport look and a Cycles
render start from the same values; the models differ, so the match is approximate.
"""
from __future__ import annotations

import math

import bpy
import numpy as np

from ..precompute import principled
from ..precompute.params import LOBES
from .properties import ANGLES


def hair_material(name, prm, model='CHIANG', parametrization='ABSORPTION', gains=(1.0, 1.0, 1.0)):
    """A new material with a Principled Hair BSDF of ``model`` and ``parametrization`` set from ``prm``
    (Huang's lobe factors from ``gains``)."""
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    nodes = mat.node_tree.nodes
    for node in list(nodes):
        if node.bl_idname != 'ShaderNodeOutputMaterial':
            nodes.remove(node)
    out = next(n for n in nodes if n.bl_idname == 'ShaderNodeOutputMaterial')
    hair = nodes.new('ShaderNodeBsdfHairPrincipled')
    hair.model, hair.parametrization = model, parametrization
    for key, value in principled.to_principled(prm, model, parametrization, gains).items():
        hair.inputs[key].default_value = value
    mat.node_tree.links.new(hair.outputs[0], out.inputs["Surface"])
    return mat


def export_material(obj, look, model='CHIANG', parametrization='ABSORPTION'):
    """A Principled Hair material from ``look``, appended to ``obj``'s materials -> (material, what the
    node cannot hold: 'name value (gets value)' for each look value an import of it would change)."""
    prm, gains = look.to_params(), look.gains(solo=False)[:3]
    mat = hair_material(f"{obj.name} Hair Look", prm, model, parametrization, gains)
    obj.data.materials.append(mat)
    back, back_gains = principled.from_inputs(model, parametrization, node_inputs(_hair_node(mat)))
    pairs = [*_compared(prm, back), *((f"gain_{t}", a, b) for t, a, b in zip(LOBES, gains, back_gains))]
    props = look.bl_rna.properties
    return mat, [f"{props[key].name} {_shown(key, a)} (gets {_shown(key, b)})" for key, a, b in pairs
                 if not math.isclose(a, b, rel_tol=1e-3, abs_tol=1e-4)]


def render_reference(scene, path, samples=128, bounces=64, seed=0, shape='THICK', box_filter=False):
    """Render ``scene`` with Cycles as a reference (docs/validation.md: CPU, no adaptive sampling, no
    denoising or clamping, thick curves, transparent film), ``bounces`` 0 for direct light only; ``shape``
    'THICK_LINEAR' draws the control polylines, ``box_filter`` a 1 px box pixel filter
    (Cycles' default Blackman-Harris blurs strands across pixels).  Writes a 32-bit EXR at ``path`` and
    returns it as (H, W, 4) premultiplied linear RGBA, rows top-down."""
    scene.render.engine = 'CYCLES'
    cy = scene.cycles
    cy.device = 'CPU'
    cy.samples = samples
    cy.seed = seed
    if box_filter:
        cy.pixel_filter_type, cy.filter_width = 'BOX', 1.0
    cy.use_adaptive_sampling = False
    cy.use_denoising = False
    cy.sample_clamp_direct = cy.sample_clamp_indirect = 0.0
    cy.blur_glossy = 0.0
    cy.max_bounces = cy.glossy_bounces = cy.transmission_bounces = cy.diffuse_bounces = bounces
    cy.transparent_max_bounces = max(bounces, 64)
    scene.cycles_curves.shape = shape
    scene.render.film_transparent = True
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = 'OPEN_EXR'
    scene.render.image_settings.color_depth = '32'
    scene.render.filepath = path
    with bpy.context.temp_override(scene=scene):
        bpy.ops.render.render(write_still=True, scene=scene.name)
    return read_render(path)


STAGES = ("unshadowed", "shadowed", "full")       # the decomposed parity stages (docs/validation.md)


def render_stage(scene, path, stage, samples, seed=0):
    """Cycles' image of one parity stage: 'unshadowed' (every object visible to camera rays only, direct
    light: the BSDF and coverage; hiding objects from shadow rays alone is not enough, as the BSDF-sampled
    half of Cycles' multiple importance sampling still meets them), 'shadowed' (direct light with hair and
    mesh shadows) or 'full' (64 bounces).  THICK curves (Cycles' own Catmull-Rom of the control points;
    we draw the curves evaluated, docs/hair_geometry.md) and a 1 px box filter, as we draw."""
    if stage not in STAGES:
        raise ValueError(f"unknown parity stage {stage!r}: one of {', '.join(STAGES)}")
    for obj in scene.objects:
        if obj.type in {'CURVES', 'MESH'}:
            for ray in ("shadow", "diffuse", "glossy", "transmission", "volume_scatter"):
                setattr(obj, "visible_" + ray, stage != "unshadowed")
    return render_reference(scene, path, samples, 64 if stage == "full" else 0, seed=seed,
                            shape='THICK', box_filter=True)


def our_stages(hair, camera, occluders, prm, lights, size, tabs=None):
    """Our images of the parity stages ({stage: (H, W, 4)}: single scattering without, then with shadows,
    then everything) of the hair object under ``lights`` seen by ``camera`` at size x size, the mask
    of the pixels whose nearest strand covers at least half the pixel (where the stages are compared) and
    the G-buffer (the nearest strand's frame and position per pixel, gbuffer.read_gbuffer)."""
    from . import extract
    from .render.composite import beauty
    from .render_setup import new_renderer
    r = new_renderer(tabs)
    r.set_geometry(extract.hair_from_object(hair, bpy.context.evaluated_depsgraph_get()))
    r.set_occluders(occluders)
    view = extract.camera_view(camera, size, size)
    out = {}
    for stage, multiple, shadows in zip(STAGES, (False, False, True), (False, True, True)):
        r.set_lighting(prm, lights, multiple=multiple, shadows=shadows)
        out[stage] = beauty(r.render(view[0], view[1], size, size, view[2]))
    gb = r.read_gbuffer(size, size)
    return out, (gb["tangent"][..., 3] > 0) & (gb["coverage"][..., 0] > math.log(2.0)), gb


def patch_scene(prm, elevation_deg, size, roll_deg=0.0):
    """A new scene of a flat patch of separated straight strands (spacing 6 radii, the look ``prm`` as a
    Principled Hair material) in the x-z plane, tilted by the view elevation and turned by ``roll_deg``
    in the image plane, an orthographic camera from -y at size x size and a white world: the furnace and
    coverage stages (docs/validation.md).  -> (scene, hair, camera, no occluder triangles)."""
    from mathutils import Matrix
    from . import extract, groom
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    scene.view_settings.view_transform = 'Standard'
    radius, half = 2e-4, 0.02
    xs = np.arange(-half, half, 6 * radius)
    t = np.linspace(-half, half, 8)
    el, roll = math.radians(elevation_deg), math.radians(roll_deg)
    x, z = np.broadcast_to(xs[:, None], (len(xs), len(t))), t[None, :] * math.cos(el)
    pos = np.stack([x * math.cos(roll) - z * math.sin(roll), np.broadcast_to(t[None, :] * math.sin(el), x.shape),
                    x * math.sin(roll) + z * math.cos(roll)], -1)
    hair = groom.make_curves_object("Patch", pos.reshape(-1, 3), np.arange(len(xs) + 1) * len(t),
                                    np.full(pos.size // 3, radius), scene.collection)
    hair.data.materials.append(hair_material("Reference", prm))
    cam = bpy.data.objects.new("Camera", bpy.data.cameras.new("Camera"))
    cam.data.type = 'ORTHO'
    cam.data.ortho_scale = 2 * half * 0.8
    scene.collection.objects.link(cam)
    cam.matrix_world = Matrix(np.linalg.inv(extract.look_at((0.0, -1.0, 0.0), (0.0, 0.0, 0.0))).tolist())
    scene.camera = cam
    world = bpy.data.worlds.new("White")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    scene.world = world
    scene.render.resolution_x = scene.render.resolution_y = size
    return scene, hair, cam, np.zeros((0, 3, 3))


def head_scene(hdri_path, n_strands, prm, size, rotation_z_deg=0.0, strength=1.0, **groom_args):
    """The demo scene (demo.build_scene: head, groom, the HDRI turned about z, camera) as a reference:
    the look ``prm`` as the groom's Principled Hair material, the head black (it only occludes), size x
    size.  -> (scene, hair, camera, head triangles)."""
    from . import demo
    scene, hair, cam, tris = demo.build_scene(hdri_path, n_strands, rotation_z_deg, strength, **groom_args)
    hair.data.materials.append(hair_material("Reference", prm))
    bpy.data.objects["Head"].data.materials.append(black_material())
    scene.render.resolution_x = scene.render.resolution_y = size
    return scene, hair, cam, tris


def black_material(name="Black"):
    """A material that reflects nothing (a head that only occludes, in reference scenes)."""
    mat = bpy.data.materials.new(name)
    mat.use_nodes = True
    bsdf = mat.node_tree.nodes["Principled BSDF"]
    bsdf.inputs["Base Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    bsdf.inputs["Specular IOR Level"].default_value = 0.0
    return mat


def read_render(path):
    """A rendered EXR through Blender's image loader as (H, W, 4) linear RGBA, rows top-down."""
    img = bpy.data.images.load(path, check_existing=False)
    try:
        w, h = img.size
        px = np.empty(w * h * 4, np.float32)
        img.pixels.foreach_get(px)
    finally:
        bpy.data.images.remove(img)
    return px.reshape(h, w, 4)[::-1].copy()


# (look property, HairParams field): what Import from Cycles sets besides the lobe gains
IMPORTED = (("absorption", "sigma_a"), *((f"shift_{t}", f"alpha_{t}") for t in LOBES),
            *((f"width_{t}", f"beta_{t}") for t in LOBES), ("ior", "eta"), ("eccentricity", "ecc"))


def _compared(prm, back):
    """(look property, ours, Cycles') per scalar of IMPORTED, the absorption per channel."""
    for key, field in IMPORTED:
        a, b = np.atleast_1d(getattr(prm, field)), np.atleast_1d(getattr(back, field))
        yield from ((key, float(x), float(y)) for x, y in zip(a, b))


def _shown(key, value):
    return f"{math.degrees(value):.3g} deg" if key in ANGLES else f"{value:.4g}"


def _hair_node(mat):
    if mat is None or mat.node_tree is None:
        raise ValueError("the object has no node material: add a Principled Hair BSDF material first")
    node = next((n for n in mat.node_tree.nodes if n.bl_idname == 'ShaderNodeBsdfHairPrincipled'), None)
    if node is None:
        raise ValueError(f"material {mat.name!r} has no Principled Hair BSDF node")
    return node


def node_inputs(node) -> dict:
    """The unlinked values of the inputs the node's model and parametrisation use: {name: value}."""
    return {s.name: (tuple(s.default_value) if hasattr(s.default_value, "__len__") else s.default_value)
            for s in node.inputs if not s.is_unavailable and hasattr(s, "default_value")}


def import_material(mat, look):
    """Set ``look`` to what the first Principled Hair BSDF of ``mat`` renders (either model, any
    parametrisation) -> ({look property: value set}, the inputs read that are linked: their unlinked
    value was used)."""
    node = _hair_node(mat)
    prm, gains = principled.from_inputs(node.model, node.parametrization, node_inputs(node))
    values = {key: getattr(prm, field) for key, field in IMPORTED}
    values.update({f"gain_{t}": g for t, g in zip(LOBES, gains)})
    for key, value in values.items():
        setattr(look, key, value)
    values.update(melanin=look.melanin, melanin_redness=look.melanin_redness)
    read = principled.to_principled(prm, node.model, node.parametrization)
    return values, [name for name in read if node.inputs[name].is_linked]


def describe(look, values) -> str:
    """Look values for a report line, by their names in the panel, angles in degrees."""
    props = look.bl_rna.properties
    return ", ".join(f"{props[key].name} " + " ".join(_shown(key, v) for v in np.atleast_1d(value))
                     for key, value in values.items())
