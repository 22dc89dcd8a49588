"""Live viewport: a POST_VIEW draw handler that gathers the view's matrices and calls the renderer.

The slow work does not run in the draw callback, where Blender would freeze with no feedback: a timer
(``prepare_step``) makes the renderer (tables, baked the first time, and shaders), extracts the strands,
fits the lights and builds the opacity maps, one task per call with the next one named in the status bar
(what stays in the draw: a shading variant compiles at its first use, after a solo or a quality change,
and the maps are rebuilt when self-shadowing or multiple scattering is switched on).
Until an object is prepared Blender draws it as it was; once it is, its display is set to bounds (the
overlay draws it) and set back when the look is switched off, before a file is saved (so a file opened
without the extension shows the hair) and when the extension is disabled.

``draw_objects`` is the whole overlay and takes plain matrices, so tests call it offscreen (the bpy
module never runs draw handlers or timers: tests call ``prepare_step`` as well).  Between redraws it
keeps, per hair object, a geometry fingerprint (re-extract only when the evaluated groom or its
transform changes), taken again only after Blender reported the object updated (a depsgraph update, a
frame change, undo): a camera move or a redraw reads no strand.  It also keeps the fitted lights (refit
only when the environment changes; fits are cached by content); the parameters go to the uniform buffer
only when they change.
"""
from __future__ import annotations

import collections
import hashlib
import threading
import time

import bpy
import numpy as np

from ..precompute import srbf
from . import extract, properties, world_bake
from .paths import user_cache
from .render_setup import new_renderer


class LookdevState:
    """What survives between redraws; dropped on unregister and file load."""

    def __init__(self):
        self.renderer = None
        self.geometry = {}          # object name -> fingerprint
        self.stale = set()          # objects Blender updated since their fingerprint was taken
        self.lights = {}            # object name -> (environment key, SRBFLights, FitReport)
        self.prepared = {}          # object name -> (environment key, shadow settings) of its last preparation
        self.lighting = {}          # object name -> (params, lights key, lobes, switches, culling) uploaded
        self.light_reports = {}     # object name -> (lights kept, fitted, dropped power fraction, merged)
        self.ubo_owner = None       # whose lighting the uniform buffer holds
        self.frame_seconds = None   # time of the last overlay draw
        self.progress = None        # (status text, tasks done, tasks in all) of the preparation under way
        self.errors = {}            # object name -> why its overlay failed (with the compiler log), for the panel
        self.fallback = set()       # objects to hand back to Blender's drawing after a failure

    def renderer_get(self):
        if self.renderer is None:
            self.renderer = new_renderer()
        return self.renderer

    def forget(self, name):
        self.geometry.pop(name, None)
        self.stale.discard(name)
        self.lights.pop(name, None)
        self.prepared.pop(name, None)
        self.lighting.pop(name, None)
        self.light_reports.pop(name, None)
        if self.renderer is not None:
            self.renderer.drop_geometry(name)


STATE = LookdevState()


def hide_blender_hair(obj):
    """Blender's own drawing of ``obj`` off while the overlay draws it (bounds keep it evaluated); the display
    it had goes to ``previous_display``, which stays empty when the overlay changed nothing."""
    if obj.display_type != 'BOUNDS':
        obj.hair_look.previous_display = obj.display_type
        obj.display_type = 'BOUNDS'


def show_blender_hair(obj):
    """The display ``hide_blender_hair`` changed set back."""
    look = obj.hair_look
    if look.previous_display:
        if obj.display_type == 'BOUNDS':
            obj.display_type = look.previous_display
        look.previous_display = ''


@bpy.app.handlers.persistent
def show_all_blender_hair(*_args):
    """Every hair object's display as it was without the overlay (save_pre, and when the extension is
    disabled: the file keeps no trace of the overlay)."""
    for obj in bpy.data.objects:
        if obj.type == 'CURVES':
            show_blender_hair(obj)


def _fingerprint(obj, depsgraph):
    """Positions, transform, the attribute mappings and the values of the attributes they read (painting
    an attribute re-extracts), the redness where a melanin mapping uses it (an absorption edit moves it)."""
    cv = obj.evaluated_get(depsgraph).data
    pos = np.empty(len(cv.points) * 3, np.float32)
    cv.position_data.foreach_get("vector", pos)
    h = hashlib.sha1(pos.tobytes())
    h.update(np.array(obj.matrix_world, np.float32).tobytes())
    mappings = extract.attribute_mappings(obj.hair_look)
    redness = any(m.target == 'MELANIN' for m in mappings) and obj.hair_look.melanin_redness
    h.update(repr((mappings, redness, sorted(a.name for a in cv.attributes))).encode())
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
    light = world_bake.world_fingerprint(world) if world is not None and world.node_tree is not None else None
    return ('WORLD', world.name if world else None, light, look.n_lights, look.fit_target)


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


Preparation = collections.namedtuple(
    "Preparation", "environment shadow_settings shadows multiple lobes segment_cap ms_half_rate")


def _preparation_key(obj, scene):
    """What an object's preparation depends on besides its strands: its environment, shadow settings,
    whether it is drawn with shadows and multiple scattering (both need the opacity maps), and what
    chooses its shading variants (lobes, quality, half-rate MS): all built here, not in a draw."""
    look = obj.hair_look
    return Preparation(_environment_key(look, scene), look.shadow_settings(), look.use_shadows, look.multiple(),
                       look.lobes(), look.segment_cap(), look.ms_half_rate)


def is_drawable(obj):
    """Whether the overlay draws ``obj``: it was prepared (it has strands and lights) and Blender's drawing
    of it is hidden."""
    return obj.name in STATE.prepared and obj.name in STATE.lights and obj.display_type == 'BOUNDS'


def is_ready(obj, scene):
    """Whether ``obj`` is drawn with its current strands, environment and shadow settings."""
    return (is_drawable(obj) and obj.name not in STATE.stale
            and STATE.prepared[obj.name] == _preparation_key(obj, scene))


def sync_object(obj):
    """The look's settings to the renderer for a prepared ``obj`` (the uniform buffer only when they changed),
    with the lights, shadow settings, switches, lobes and quality of its last preparation (a change waits
    for the timer to build the opacity maps or compile the shading variant it needs); returns the renderer."""
    renderer = STATE.renderer
    lights = STATE.lights[obj.name][1]
    look = obj.hair_look
    prepared = STATE.prepared[obj.name]                   # its switches hold until it is prepared again
    lighting = (look.to_params(), id(lights), prepared.lobes, prepared.multiple, prepared.shadows, look.light_cull)
    renderer.shadow_settings = prepared.shadow_settings
    renderer.ms_half_rate = prepared.ms_half_rate
    renderer.cull_fraction = look.light_cull
    renderer.segment_cap = prepared.segment_cap
    renderer.thin_far_hair = look.thin_far_hair
    if STATE.lighting.get(obj.name) != lighting or STATE.ubo_owner != obj.name:
        renderer.set_lighting(lighting[0], lights, lighting[2], lighting[3], lighting[4])
        STATE.lighting[obj.name] = lighting
        STATE.ubo_owner = obj.name
        STATE.light_reports[obj.name] = renderer.light_report
    return renderer


def _sync_geometry(obj, depsgraph, renderer):
    """Extract and upload ``obj``'s strands when its fingerprint changed (taken only after Blender updated it)."""
    if obj.name not in STATE.geometry or obj.name in STATE.stale:
        fp = _fingerprint(obj, depsgraph)
        if STATE.geometry.get(obj.name) != fp:
            renderer.set_geometry(extract.hair_from_object(obj, depsgraph), key=obj.name)
            STATE.geometry[obj.name] = fp
        STATE.stale.discard(obj.name)


def prepare_object(obj, scene):
    """The slow work of ``obj``'s overlay (from the timer, never a draw): its strands extracted when they
    changed, its lights fitted when its environment changed, their opacity maps built; Blender's drawing of
    it is hidden at the same redraw as the overlay first draws it."""
    hide_blender_hair(obj)
    depsgraph = bpy.context.evaluated_depsgraph_get()      # reports the display change now, not as a new update
    _sync_geometry(obj, depsgraph, STATE.renderer_get())
    key = _preparation_key(obj, scene)
    lights_for(obj, scene)
    STATE.prepared[obj.name] = key
    renderer = sync_object(obj)
    if key.shadows or (key.multiple and renderer.multiple_needed(obj.name)):
        renderer.opacity_maps(obj.name)
    renderer.compile_variants(obj.name)
    STATE.errors.pop(obj.name, None)


def hair_objects(scene):
    return [o for o in scene.objects if o.type == 'CURVES' and o.hair_look.enabled and o.visible_get()]


def _tasks(scene):
    """The preparations the scene's enabled hair needs, in order: None for the renderer (tables and shaders),
    then the names of the objects that are not ready (those being handed back to Blender excepted)."""
    names = [o.name for o in hair_objects(scene) if o.name not in STATE.fallback and not is_ready(o, scene)]
    return ([None] if names and STATE.renderer is None else []) + names


def _task_text(name):
    if name is None:
        return "Hair Look: baking the shading tables and compiling the shaders"
    return f"Hair Look: preparing {name} (strands, environment lights, shadow maps)"


def _run_task(scene, tasks):
    """Run the first of ``tasks``; a failure hands its objects back to Blender with the reason on their panel."""
    name = tasks[0]
    try:
        if name is None:
            STATE.renderer_get()
        else:
            prepare_object(scene.objects[name], scene)
    except Exception as e:                      # noqa: BLE001 - a timer's exception would stop it silently
        if name is not None:
            STATE.forget(name)
        _hand_back(tasks[1:] if name is None else (name,), e)
    properties._redraw(None, bpy.context)


def show_progress(text, done, total):
    """``text`` in the status bar and done / total in the cursor's progress counter (and on the panel)."""
    STATE.progress = (text, done, total)
    wm = bpy.context.window_manager
    wm.progress_begin(0, total)
    wm.progress_update(done)
    for window in wm.windows:
        window.workspace.status_text_set(text)


def end_progress():
    STATE.progress = None
    wm = bpy.context.window_manager
    wm.progress_end()
    for window in wm.windows:
        window.workspace.status_text_set(None)


def prepare_step():
    """Timer callback (scheduled by a draw that found objects not ready): runs the task the previous call
    announced, Blender having drawn the announcement since, then announces the next; returns the delay to
    the next call, or None when every enabled object is ready."""
    scene = bpy.context.scene
    bpy.context.evaluated_depsgraph_get()      # the updates Blender has not reported yet mark their objects
    done = 0
    if STATE.progress is not None:
        tasks = _tasks(scene)
        if tasks:
            _run_task(scene, tasks)
        done = STATE.progress[1] + 1
    tasks = _tasks(scene)
    if not tasks:
        end_progress()
        return None
    show_progress(_task_text(tasks[0]), done, done + len(tasks))
    return 0.0


def _schedule(timer):
    if not bpy.app.timers.is_registered(timer):
        bpy.app.timers.register(timer, first_interval=0.0)


def draw_objects(scene, view, proj, width, height, scene_depth=None):
    """Draw the enabled hair objects that are prepared over the bound framebuffer (view/proj as in
    RegionView3D); the others are left to Blender's drawing and their preparation is scheduled
    (``prepare_step``): a draw extracts no strand and fits no light.  Objects deleted or switched off since
    the last draw lose their buffers."""
    t0 = time.perf_counter()
    objects = hair_objects(scene)
    for name in set(STATE.geometry) - {o.name for o in objects}:
        STATE.forget(name)
    if _tasks(scene):
        _schedule(prepare_step)
    objects = [o for o in objects if is_drawable(o)]
    if not objects:
        return
    view_proj, eye, pixel = extract.view_from_matrices(np.array(view), np.array(proj), height)
    for obj in objects:
        renderer = sync_object(obj)
        _, textures = renderer.render_textures(view_proj, eye, width, height, pixel, key=obj.name,
                                               scene_depth=scene_depth)
        renderer.composite(textures, obj.hair_look.gains())
    STATE.frame_seconds = time.perf_counter() - t0


def _hand_back(names, error):
    """The overlay is off for ``names``: the reason goes to their panel and the hair back to Blender's own
    drawing (``apply_fallback``, run from a timer: a draw callback must not edit data)."""
    message = f"{type(error).__name__}: {error}"
    STATE.errors.update(dict.fromkeys(names, message))
    STATE.fallback.update(names)
    print(f"hair_lookdev: the overlay is off for {', '.join(names)}: {message}")
    _schedule(apply_fallback)


def draw_safely(scene, view, proj, width, height, scene_depth=None):
    """draw_objects; on a failure (a shader that does not compile, a bad environment, ...) the renderer is
    dropped and every hair object handed back to Blender (``_hand_back``).  Returns success."""
    try:
        draw_objects(scene, view, proj, width, height, scene_depth)
    except Exception as e:                      # noqa: BLE001 - nothing may escape into Blender's draw loop
        names = tuple(o.name for o in hair_objects(scene))
        STATE.__init__()                        # frees the renderer and every GPU object it held
        _hand_back(names, e)
        return False
    return True


def apply_fallback():
    """Switch the look off on the objects of a failure: Blender draws them again (timer callback)."""
    for name in STATE.fallback:
        obj = bpy.data.objects.get(name)
        if obj is not None and obj.type == 'CURVES':
            obj.hair_look.enabled = False
    STATE.fallback = set()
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
        draw_safely(context.scene, rv3d.view_matrix, rv3d.window_matrix, region.width, region.height, depth)
    finally:
        gpu.state.depth_test_set(saved[0])
        gpu.state.depth_mask_set(saved[1])
        gpu.state.blend_set(saved[2])


@bpy.app.handlers.persistent
def _on_load(*_args):
    """A new file: nothing of the last one is kept (its preparation timer is gone with it)."""
    if STATE.progress is not None:
        end_progress()
    STATE.__init__()


@bpy.app.handlers.persistent
def _on_depsgraph_update(_scene, depsgraph):
    """Hair objects whose evaluation Blender redid (geometry, transform, a look setting, a node group they
    use) get their fingerprint taken again at their next preparation."""
    for update in depsgraph.updates:
        if isinstance(update.id, bpy.types.Object) and update.id.type == 'CURVES':
            STATE.stale.add(update.id.original.name)


@bpy.app.handlers.persistent
def _on_frame_change(scene, _depsgraph):
    """A frame change (animated or simulated hair): every groom is checked again, the drawn ones at once in
    Blender's main thread, before the frame is drawn (playback shows each frame's strands); a render job
    calls this from its own thread, which has no GPU context."""
    STATE.stale.update(STATE.geometry)
    if threading.current_thread() is not threading.main_thread():
        return
    for name in _tasks(scene):
        if name in STATE.prepared:
            _run_task(scene, [name])


@bpy.app.handlers.persistent
def _on_undo(*_args):
    """An undo or redo step: every groom is checked again at its next preparation."""
    STATE.stale.update(STATE.geometry)


@bpy.app.handlers.persistent
def _after_save(*_args):
    """The overlay's objects hidden from Blender's drawing again (the file was written with their display)."""
    for obj in bpy.data.objects:
        if obj.name in STATE.prepared and obj.hair_look.enabled:
            hide_blender_hair(obj)


_handle = None
HANDLERS = (("load_post", _on_load), ("depsgraph_update_post", _on_depsgraph_update),
            ("frame_change_post", _on_frame_change), ("undo_post", _on_undo), ("redo_post", _on_undo),
            ("save_pre", show_all_blender_hair), ("save_post", _after_save))
TIMERS = (prepare_step, apply_fallback)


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
    for timer in TIMERS:
        if bpy.app.timers.is_registered(timer):
            bpy.app.timers.unregister(timer)
    if STATE.progress is not None:
        end_progress()
    show_all_blender_hair()
    STATE.__init__()                    # drops the renderer: its GPU objects are freed with it
