"""Live viewport: a POST_VIEW draw handler that gathers the view's matrices and calls the renderer.

``draw_objects`` is the whole overlay and takes plain matrices, so tests call it offscreen (the bpy
module never runs draw handlers).  Between redraws it keeps, per hair object, a geometry fingerprint
(re-extract only when the evaluated groom or its transform changes), taken again only after Blender
reported the object updated (a depsgraph update, a frame change, undo): a camera move or a redraw
reads no strand.  It also keeps the fitted lights (refit only when the environment changes; fits are
cached by content); the parameters go to the uniform buffer only when they change.
"""
from __future__ import annotations

import hashlib
import time

import bpy
import numpy as np

from ..precompute import srbf
from . import extract
from .paths import user_cache
from .renderer import HairRenderer


class LookdevState:
    """What survives between redraws; dropped on unregister and file load."""

    def __init__(self):
        self.renderer = None
        self.geometry = {}          # object name -> fingerprint
        self.stale = set()          # objects Blender updated since their fingerprint was taken
        self.lights = {}            # object name -> (environment key, SRBFLights, FitReport)
        self.lighting = {}          # object name -> (params, lights key, lobes, switches, culling) uploaded
        self.light_reports = {}     # object name -> (lights kept, fitted, dropped power fraction, merged)
        self.ubo_owner = None       # whose lighting the uniform buffer holds
        self.frame_seconds = None   # time of the last overlay draw
        self.error = None           # why the last overlay draw failed (with the compiler log), for the panel
        self.fallback = ()          # objects to hand back to Blender's drawing after a failure

    def renderer_get(self):
        if self.renderer is None:
            self.renderer = HairRenderer()
        return self.renderer

    def forget(self, name):
        self.geometry.pop(name, None)
        self.stale.discard(name)
        self.lights.pop(name, None)
        self.lighting.pop(name, None)
        self.light_reports.pop(name, None)
        if self.renderer is not None:
            self.renderer.drop_geometry(name)


STATE = LookdevState()


def _fingerprint(obj, depsgraph):
    """Positions, transform, the attribute mappings and the values of the attributes they read (painting
    an attribute re-extracts)."""
    cv = obj.evaluated_get(depsgraph).data
    pos = np.empty(len(cv.points) * 3, np.float32)
    cv.position_data.foreach_get("vector", pos)
    h = hashlib.sha1(pos.tobytes())
    h.update(np.array(obj.matrix_world, np.float32).tobytes())
    mappings = extract.attribute_mappings(obj.hair_look)
    h.update(repr((mappings, obj.hair_look.melanin_redness, sorted(a.name for a in cv.attributes))).encode())
    for m in mappings:
        found = extract.attribute_values(cv, m.attribute)
        if found is not None:
            h.update(found[0].tobytes())
    return h.hexdigest()


def _environment_key(look, scene):
    if look.environment == 'FILE':
        return ('FILE', look.environment_file, look.n_lights, look.fit_target)
    if look.environment == 'STUDIO':
        return ('STUDIO', look.studio_light, look.studio_rotation, look.studio_strength, look.n_lights,
                look.fit_target)
    world = scene.world
    tree = world.node_tree if world is not None else None
    nodes = tree.nodes if tree is not None else ()
    state = []
    for node in nodes:
        if node.bl_idname == 'ShaderNodeTexEnvironment' and node.image is not None:
            state.append((node.image.name, tuple(node.image.size), node.image.is_dirty))
        elif node.bl_idname in ('ShaderNodeMapping', 'ShaderNodeBackground'):
            state.append(tuple(tuple(i.default_value) if hasattr(i.default_value, "__len__") else i.default_value
                               for i in node.inputs if hasattr(i, "default_value")))
    return ('WORLD', world.name if world else None, tuple(state), look.n_lights, look.fit_target)


def lights_for(obj, scene):
    """(SRBFLights, FitReport) of the object's environment: refit only when it changed."""
    look = obj.hair_look
    key = _environment_key(look, scene)
    cached = STATE.lights.get(obj.name)
    if cached is not None and cached[0] == key:
        return cached[1], cached[2]
    if look.environment == 'FILE':
        env, rotation, strength = extract.environment_file(look.environment_file), np.eye(3), 1.0
    elif look.environment == 'STUDIO':
        env, rotation, strength = extract.environment_from_studio_light(look.studio_light, look.studio_rotation,
                                                                        look.studio_strength)
    else:
        env, rotation, strength = extract.environment_from_world(scene.world)
    lights, report = srbf.fit_srbf_to_error(env, look.fit_target, look.n_lights, user_cache())
    lights = lights.rotated(rotation).scaled(strength)
    STATE.lights[obj.name] = (key, lights, report)
    return lights, report


def sync_object(obj, scene, depsgraph):
    """Bring the renderer's buffers for ``obj`` up to date; returns the renderer."""
    renderer = STATE.renderer_get()
    if obj.name not in STATE.geometry or obj.name in STATE.stale:
        fp = _fingerprint(obj, depsgraph)
        if STATE.geometry.get(obj.name) != fp:
            renderer.set_geometry(extract.hair_from_object(obj, depsgraph), key=obj.name)
            STATE.geometry[obj.name] = fp
        STATE.stale.discard(obj.name)
    lights, _ = lights_for(obj, scene)
    look = obj.hair_look
    lighting = (look.to_params(), id(lights), look.lobes(), look.multiple(), look.use_shadows, look.light_cull)
    renderer.shadow_settings = look.shadow_settings()
    renderer.ms_half_rate = look.ms_half_rate
    renderer.cull_fraction = look.light_cull
    renderer.segment_cap = look.segment_cap()
    renderer.thin_far_hair = look.thin_far_hair
    if STATE.lighting.get(obj.name) != lighting or STATE.ubo_owner != obj.name:
        renderer.set_lighting(lighting[0], lights, lighting[2], lighting[3], lighting[4])
        STATE.lighting[obj.name] = lighting
        STATE.ubo_owner = obj.name
        STATE.light_reports[obj.name] = renderer.light_report
    return renderer


def hair_objects(scene):
    return [o for o in scene.objects if o.type == 'CURVES' and o.hair_look.enabled and o.visible_get()]


def draw_objects(scene, depsgraph, view, proj, width, height, scene_depth=None):
    """Draw every enabled hair object over the bound framebuffer (view/proj as in RegionView3D).
    Objects deleted or switched off since the last draw lose their buffers."""
    t0 = time.perf_counter()
    objects = hair_objects(scene)
    for name in set(STATE.geometry) - {o.name for o in objects}:
        STATE.forget(name)
    if not objects:
        return
    view_proj, eye, pixel = extract.view_from_matrices(np.array(view), np.array(proj), height)
    for obj in objects:
        renderer = sync_object(obj, scene, depsgraph)
        _, textures = renderer.render_textures(view_proj, eye, width, height, pixel, key=obj.name,
                                               scene_depth=scene_depth)
        renderer.composite(textures, obj.hair_look.gains())
    STATE.frame_seconds = time.perf_counter() - t0


def draw_safely(scene, depsgraph, view, proj, width, height, scene_depth=None):
    """draw_objects; on a failure (a shader that does not compile, a bad environment, ...) the renderer is
    dropped, the message and log go to the panel, and the hair is handed back to Blender's own drawing
    (``apply_fallback``, run from a timer: a draw callback must not edit data).  Returns success."""
    try:
        draw_objects(scene, depsgraph, view, proj, width, height, scene_depth)
    except Exception as e:                      # noqa: BLE001 - nothing may escape into Blender's draw loop
        names = tuple(o.name for o in hair_objects(scene))
        STATE.__init__()                        # frees the renderer and every GPU object it held
        STATE.error = f"{type(e).__name__}: {e}"
        STATE.fallback = names
        print(f"hair_lookdev: the overlay is off for {', '.join(names)}: {STATE.error}")
        if not bpy.app.timers.is_registered(apply_fallback):
            bpy.app.timers.register(apply_fallback, first_interval=0.0)
        return False
    STATE.error = None
    return True


def apply_fallback():
    """Switch the look off on the objects of a failed draw: Blender draws them again (timer callback)."""
    for name in STATE.fallback:
        obj = bpy.data.objects.get(name)
        if obj is not None and obj.type == 'CURVES':
            obj.hair_look.enabled = False
    STATE.fallback = ()
    return None


def scene_depth_texture(framebuffer, width, height):
    """The bound framebuffer's depth as an R32F texture (for ``draw_objects``)."""
    import gpu
    buf = framebuffer.read_depth(0, 0, width, height)
    buf.dimensions = width * height
    return gpu.types.GPUTexture((width, height), format='R32F', data=buf)


def _draw_callback():
    import gpu
    context = bpy.context
    region, rv3d = context.region, context.region_data
    if rv3d is None or not (hair_objects(context.scene) or STATE.geometry):
        return
    saved = (gpu.state.depth_test_get(), gpu.state.depth_mask_get(), gpu.state.blend_get())
    try:
        fb = gpu.state.active_framebuffer_get()
        depth = scene_depth_texture(fb, region.width, region.height)
        draw_safely(context.scene, context.evaluated_depsgraph_get(), rv3d.view_matrix, rv3d.window_matrix,
                    region.width, region.height, depth)
    finally:
        gpu.state.depth_test_set(saved[0])
        gpu.state.depth_mask_set(saved[1])
        gpu.state.blend_set(saved[2])


@bpy.app.handlers.persistent
def _on_load(*_args):
    STATE.__init__()


@bpy.app.handlers.persistent
def _on_depsgraph_update(_scene, depsgraph):
    """Hair objects whose evaluation Blender redid (geometry, transform, a look setting, a node group they
    use) get their fingerprint taken again at the next draw."""
    for update in depsgraph.updates:
        if isinstance(update.id, bpy.types.Object) and update.id.type == 'CURVES':
            STATE.stale.add(update.id.original.name)


@bpy.app.handlers.persistent
def _on_frame_or_undo(*_args):
    """A frame change (animated or simulated hair) or an undo step: every groom is checked again."""
    STATE.stale.update(STATE.geometry)


_handle = None
HANDLERS = (("load_post", _on_load), ("depsgraph_update_post", _on_depsgraph_update),
            ("frame_change_post", _on_frame_or_undo), ("undo_post", _on_frame_or_undo),
            ("redo_post", _on_frame_or_undo))


def register():
    global _handle
    _handle = bpy.types.SpaceView3D.draw_handler_add(_draw_callback, (), 'WINDOW', 'POST_VIEW')
    for kind, handler in HANDLERS:
        getattr(bpy.app.handlers, kind).append(handler)


def unregister():
    global _handle
    if _handle is not None:
        bpy.types.SpaceView3D.draw_handler_remove(_handle, 'WINDOW')
        _handle = None
    for kind, handler in HANDLERS:
        if handler in getattr(bpy.app.handlers, kind):
            getattr(bpy.app.handlers, kind).remove(handler)
    if bpy.app.timers.is_registered(apply_fallback):
        bpy.app.timers.unregister(apply_fallback)
    STATE.__init__()                    # drops the renderer: its GPU objects are freed with it
