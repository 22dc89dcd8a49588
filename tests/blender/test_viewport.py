"""The viewport overlay, called offscreen with given matrices over a GPUOffScreen.draw_view3d of the
scene, and its preparation timer, called by the tests (the bpy module runs neither draw handlers nor
timers)."""
import bpy
import gpu
import numpy as np
import pytest
import support

import hair_lookdev
from hair_lookdev.addon import extract, groom, viewport

SIZE = 64


@pytest.fixture
def lookdev_scene(clean_scene):
    hair_lookdev.register()
    scene = clean_scene
    scene.world = support.world_with_hdri("forest")
    xs = np.linspace(-0.4, 0.4, 9)
    points = 8
    pos = np.zeros((len(xs), points, 3), np.float32)
    pos[..., 0] = xs[:, None]
    pos[..., 2] = np.linspace(0.45, -0.45, points)[None]
    hair = groom.make_curves_object("Hair", pos.reshape(-1, 3), np.arange(len(xs) + 1) * points,
                                    np.full(len(xs) * points, 0.02, np.float32))
    mesh = bpy.data.meshes.new("Wall")                   # covers x > 0, in front of the hair (y = -0.5)
    mesh.from_pydata([(0.05, -0.5, -1.0), (1.0, -0.5, -1.0), (1.0, -0.5, 1.0), (0.05, -0.5, 1.0)], [],
                     [(0, 1, 2, 3)])
    mesh.update()
    scene.collection.objects.link(bpy.data.objects.new("Wall", mesh))
    bpy.context.view_layer.update()
    yield scene, hair
    hair_lookdev.unregister()


def view3d_space():
    for screen in bpy.data.screens:
        for area in screen.areas:
            if area.type == 'VIEW_3D':
                region = next(r for r in area.regions if r.type == 'WINDOW')
                return area.spaces[0], region
    raise RuntimeError("no 3D viewport in the factory screens")


def prepare():
    """The preparation timer's calls until it stops; returns what each call returned."""
    returned = []
    while not returned or returned[-1] is not None:
        assert len(returned) < 20, "the preparation does not end"
        returned.append(viewport.prepare_step())
    return returned


def draw(scene, with_overlay, overlay=None):
    view = extract.look_at((0.0, -3.0, 0.0), (0.0, 0.0, 0.0))
    proj = extract.perspective(np.radians(25.0), 1.0, 0.5, 10.0)
    space, region = view3d_space()
    off = gpu.types.GPUOffScreen(SIZE, SIZE, format='RGBA32F')
    from mathutils import Matrix
    off.draw_view3d(scene, bpy.context.view_layer, space, region, Matrix(view.tolist()), Matrix(proj.tolist()),
                    do_color_management=False)
    with off.bind():
        fb = gpu.state.active_framebuffer_get()
        if with_overlay:
            depth = viewport.scene_depth_texture(fb, SIZE, SIZE)
            (overlay or viewport.draw_objects)(scene, view, proj, SIZE, SIZE, depth)
        buf = fb.read_color(0, 0, SIZE, SIZE, 4, 0, 'FLOAT')
    buf.dimensions = SIZE * SIZE * 4
    off.free()
    return np.asarray(buf, np.float32).reshape(SIZE, SIZE, 4)[::-1].copy()


def overlay_share(scene):
    """The share of the pixels the overlay changes over Blender's drawing of the scene."""
    return (np.abs(draw(scene, True)[..., :3] - draw(scene, False)[..., :3]).max(-1) > 1e-4).mean()


def test_overlay_draws_hair_hidden_behind_a_mesh_in_front(lookdev_scene):
    scene, hair = lookdev_scene
    hair.hair_look.enabled = True
    prepare()
    assert hair.display_type == 'BOUNDS'                # Blender's own hair drawing hidden
    plain = draw(scene, False)
    over = draw(scene, True)
    changed = np.abs(over[..., :3] - plain[..., :3]).max(-1) > 1e-4
    left, right = changed[:, : SIZE // 2 - 4], changed[:, SIZE // 2 + 4:]
    assert left.mean() > 0.05, "hair visible where nothing is in front"
    assert right.mean() == 0.0, "hair must be hidden behind the wall"
    assert np.all(np.isfinite(over))
    hair.hair_look.enabled = False
    assert hair.display_type == 'TEXTURED'


def test_parameter_edit_redraw_does_not_rebuild_or_refit(lookdev_scene, monkeypatch):
    scene, hair = lookdev_scene
    hair.hair_look.enabled = True
    prepare()
    draw(scene, True)
    renderer = viewport.STATE.renderer
    before = dict(vars(renderer.counters))
    fits = []
    real_fit = viewport.srbf.fit_srbf_cached
    monkeypatch.setattr(viewport.srbf, "fit_srbf_cached", lambda *a, **k: fits.append(1) or real_fit(*a, **k))
    hair.hair_look.absorption = (3.0, 2.0, 1.0)
    draw(scene, True)
    prepare()                                            # checks the groom: the same
    draw(scene, True)                                    # nothing changed: no upload at all
    after = vars(renderer.counters)
    assert after["uniform_updates"] == before["uniform_updates"] + 1
    for k in ("batch_builds", "table_uploads", "shader_compiles"):
        assert after[k] == before[k]
    assert not fits, "a parameter edit must not refit the environment"
    hair.location.x += 0.1                                # a transform rebuilds only this object's buffers
    prepare()
    assert vars(renderer.counters)["batch_builds"] == before["batch_builds"] + 1


def test_refit_operator_reports_the_fit(lookdev_scene):
    scene, hair = lookdev_scene
    bpy.context.view_layer.objects.active = hair
    with bpy.context.temp_override(object=hair):
        assert bpy.ops.hair_look.refit() == {'FINISHED'}
    key, lights, report = viewport.STATE.lights[hair.name]
    assert report.n_lights == len(lights.lam) and 0.0 < report.rel_l2 < 1.0


def test_switching_the_look_off_frees_the_objects_buffers(lookdev_scene):
    scene, hair = lookdev_scene
    hair.hair_look.enabled = True
    prepare()
    draw(scene, True)
    assert hair.name in viewport.STATE.geometry and viewport.STATE.frame_seconds > 0
    hair.hair_look.enabled = False
    draw(scene, True)
    assert hair.name not in viewport.STATE.geometry
    assert hair.name not in viewport.STATE.renderer._grooms


def test_studio_light_environment_matches_the_same_hdri_as_world(lookdev_scene):
    """Environment 'Studio Light' fits Blender's bundled forest studio light: the same lights as the
    world using forest.exr, turned by the studio rotation and scaled by its strength."""
    scene, hair = lookdev_scene
    look = hair.hair_look
    look.n_lights = 12
    world_lights, _ = viewport.lights_for(hair, scene)
    viewport.STATE.forget(hair.name)
    look.environment = 'STUDIO'
    look.studio_light = "forest.exr"
    look.studio_rotation, look.studio_strength = np.pi / 2, 2.0
    lights, _ = viewport.lights_for(hair, scene)
    turned = world_lights.rotated(np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])).scaled(2.0)
    np.testing.assert_allclose(lights.axes, turned.axes, atol=2e-3)
    np.testing.assert_allclose(lights.amp, turned.amp, rtol=2e-2, atol=1e-3)
    with pytest.raises(ValueError, match="studio light"):
        extract.environment_from_studio_light("no-such-light.exr")


def break_shading(monkeypatch):
    """shade_frag.glsl calling an undefined function from now on (a real GLSL compile failure); returns
    the real source reader."""
    from hair_lookdev.addon.render import shaders as shaders_mod
    real = shaders_mod.shader_source
    monkeypatch.setattr(shaders_mod, "shader_source",
                        lambda *names: real(*names) + ("\nvoid broken() { undefined_symbol_q(); }\n"
                                                       if "shade_frag.glsl" in names else ""))
    return real


def assert_handed_back(hair):
    """The panel shows Blender's compiler log; once the fallback timer ran, the look is off with the
    display the hair had."""
    from test_addon import draw_panel
    assert "undefined_symbol_q" in viewport.STATE.errors[hair.name]
    assert viewport.STATE.renderer is None and viewport.STATE.prepared == {}
    assert any("undefined_symbol_q" in text for kind, text in draw_panel(hair) if kind == "label")
    viewport.apply_fallback()                          # the timer's work (the bpy module runs no timers)
    assert not hair.hair_look.enabled and hair.display_type == 'WIRE'


def test_a_shader_that_fails_to_compile_while_preparing_hands_the_hair_back(lookdev_scene, monkeypatch):
    """The renderer's shaders compile in the preparation: a failure there stops it with the log on the
    panel and the hair handed back; with the shader fixed the look draws again."""
    from hair_lookdev.addon.render import shaders as shaders_mod
    scene, hair = lookdev_scene
    hair.display_type = 'WIRE'
    real = break_shading(monkeypatch)
    hair.hair_look.enabled = True
    prepare()
    assert_handed_back(hair)
    monkeypatch.setattr(shaders_mod, "shader_source", real)
    hair.hair_look.enabled = True
    prepare()
    ok = []
    image = draw(scene, True, lambda *args: ok.append(viewport.draw_safely(*args)))
    assert ok == [True] and viewport.STATE.errors == {} and image[..., 3].max() > 0


def test_a_solo_whose_shader_fails_to_compile_hands_the_hair_back(lookdev_scene, monkeypatch):
    """A solo compiles its shading variant in the preparation timer: the draw after the click still
    draws the prepared frame; the failure comes in the timer and hands the hair back with the log."""
    scene, hair = lookdev_scene
    hair.display_type = 'WIRE'
    hair.hair_look.enabled = True
    prepare()
    break_shading(monkeypatch)
    hair.hair_look.solo = 'TT'
    ok = []
    draw(scene, True, lambda *args: ok.append(viewport.draw_safely(*args)))
    assert ok == [True]
    prepare()
    from test_addon import draw_panel
    assert "undefined_symbol_q" in viewport.STATE.errors[hair.name]
    assert any("undefined_symbol_q" in text for kind, text in draw_panel(hair) if kind == "label")
    viewport.apply_fallback()
    assert not hair.hair_look.enabled and hair.display_type == 'WIRE'


def test_a_shader_that_fails_to_compile_while_drawing_hands_the_hair_back(lookdev_scene, monkeypatch):
    """A variant the preparation did not compile (here: its cache emptied) compiles in the draw: a failure
    there returns from the draw, drops the renderer and hands the hair back with the log on the panel."""
    scene, hair = lookdev_scene
    hair.display_type = 'WIRE'
    hair.hair_look.enabled = True
    prepare()
    break_shading(monkeypatch)
    viewport.STATE.renderer._shading.variants.clear()
    ok = []
    draw(scene, True, lambda *args: ok.append(viewport.draw_safely(*args)))
    assert ok == [False]
    assert_handed_back(hair)


def test_an_object_whose_preparation_fails_is_handed_back_alone(lookdev_scene):
    """A missing environment file fails one object's preparation: that object gets the reason on its
    panel and goes back to Blender's drawing; the other is prepared and drawn."""
    from test_addon import draw_panel
    scene, hair = lookdev_scene
    bad = hair.copy()
    scene.collection.objects.link(bad)
    bad.hair_look.environment, bad.hair_look.environment_file = 'FILE', "/no/such/environment.exr"
    hair.hair_look.enabled = bad.hair_look.enabled = True
    prepare()
    assert viewport.is_ready(hair, scene) and not viewport.is_drawable(bad)
    assert "does not exist" in viewport.STATE.errors[bad.name] and hair.name not in viewport.STATE.errors
    assert any("does not exist" in text for kind, text in draw_panel(bad) if kind == "label")
    viewport.apply_fallback()
    assert hair.hair_look.enabled and not bad.hair_look.enabled and bad.display_type == 'TEXTURED'
    assert overlay_share(scene) > 0.05


def test_a_draw_before_preparation_fits_nothing_and_leaves_the_hair_to_blender(lookdev_scene, monkeypatch):
    """The first draw of a look makes no renderer (tables, shaders) and fits no light: it draws nothing
    over Blender's own hair and schedules the preparation, which runs one task per timer call, each named
    in the status bar and the panel before it runs; then the overlay draws the hair instead of Blender."""
    from test_addon import draw_panel
    scene, hair = lookdev_scene
    fits = []
    real_fit = viewport.srbf.fit_srbf_to_error
    monkeypatch.setattr(viewport.srbf, "fit_srbf_to_error", lambda *a, **k: fits.append(1) or real_fit(*a, **k))
    plain = draw(scene, False)
    hair.hair_look.enabled = True
    over = draw(scene, True)
    assert fits == [] and viewport.STATE.renderer is None
    np.testing.assert_array_equal(over, plain)
    assert hair.display_type == 'TEXTURED' and bpy.app.timers.is_registered(viewport.prepare_step)
    assert viewport.prepare_step() == 0.0             # announces the renderer, builds nothing yet
    assert viewport.STATE.renderer is None and viewport.STATE.progress[1:] == (0, 2)
    assert any("shaders" in text for kind, text in draw_panel(hair) if kind == "label")
    assert viewport.prepare_step() == 0.0             # the renderer; announces the hair
    assert viewport.STATE.renderer is not None and fits == [] and viewport.STATE.progress[1:] == (1, 2)
    assert hair.name in viewport.STATE.progress[0]
    assert viewport.prepare_step() is None            # the hair: strands, lights, shadow maps
    assert len(fits) == 1 and viewport.STATE.progress is None and hair.display_type == 'BOUNDS'
    assert overlay_share(scene) > 0.05


def test_a_saved_file_and_a_disabled_extension_keep_the_hairs_display(lookdev_scene, tmp_path):
    """While the overlay draws the hair its display is bounds, but a saved file keeps the display it had
    (a file opened without the extension shows the hair), and so does disabling the extension; opened
    with the extension, the look is prepared again."""
    scene, hair = lookdev_scene
    hair.display_type = 'WIRE'
    hair.hair_look.enabled = True
    prepare()
    path = str(tmp_path / "look.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path, copy=True)
    assert hair.display_type == 'BOUNDS' and viewport.is_drawable(hair)
    hair_lookdev.unregister()
    try:
        assert hair.display_type == 'WIRE'
        bpy.ops.wm.open_mainfile(filepath=path)
        hair = bpy.data.objects["Hair"]
        assert hair.display_type == 'WIRE'
    finally:
        hair_lookdev.register()
    bpy.ops.wm.open_mainfile(filepath=path)
    hair = bpy.data.objects["Hair"]
    assert hair.hair_look.enabled and hair.display_type == 'WIRE'
    prepare()
    assert hair.display_type == 'BOUNDS'


def test_painting_a_mapped_attribute_re_extracts_only_that_groom(lookdev_scene):
    scene, hair = lookdev_scene
    look = hair.hair_look
    look.enabled = True
    att = hair.data.attributes.new("paint", 'FLOAT', 'CURVE')
    m = look.attribute_maps.add()
    m.attribute, m.target = "paint", 'MELANIN'
    prepare()
    builds = viewport.STATE.renderer.counters.batch_builds
    prepare()
    assert viewport.STATE.renderer.counters.batch_builds == builds
    att.data.foreach_set("value", np.linspace(0.0, 1.0, len(att.data)).astype(np.float32))
    hair.data.update_tag()
    prepare()
    assert viewport.STATE.renderer.counters.batch_builds == builds + 1


def test_a_redraw_reads_strands_only_after_blender_updated_the_object(lookdev_scene, monkeypatch):
    """A draw never reads strands, and a preparation only after Blender updated the object: moving it or an
    undo step make the next preparation check it again, a frame change checks it at once."""
    scene, hair = lookdev_scene
    hair.hair_look.enabled = True
    prepare()
    taken = []
    real = viewport._fingerprint
    monkeypatch.setattr(viewport, "_fingerprint", lambda *args: taken.append(1) or real(*args))
    draw(scene, True)
    assert prepare() == [None] and taken == []
    builds = viewport.STATE.renderer.counters.batch_builds
    hair.location.x += 0.01
    draw(scene, True)
    assert taken == [] and viewport.STATE.renderer.counters.batch_builds == builds
    prepare()
    assert len(taken) == 1 and viewport.STATE.renderer.counters.batch_builds == builds + 1
    scene.frame_set(scene.frame_current + 1)           # checked at once, before the frame is drawn
    assert len(taken) == 2 and viewport.STATE.renderer.counters.batch_builds == builds + 1   # same groom
    prepare()
    assert len(taken) == 2
    viewport._on_undo()                                # what Blender's undo_post handler calls
    prepare()
    assert len(taken) == 3


def test_the_panel_says_when_an_objects_multiple_scattering_is_skipped(lookdev_scene):
    from test_addon import draw_panel
    scene, hair = lookdev_scene
    hair.hair_look.enabled = True
    hair.hair_look.density_front = hair.hair_look.density_back = 0.001
    prepare()
    draw(scene, True)
    assert hair.name in viewport.STATE.renderer.ms_skipped
    assert any("multiple scattering skipped" in text for kind, text in draw_panel(hair) if kind == "label")
    hair.hair_look.density_front = hair.hair_look.density_back = 0.7
    draw(scene, True)
    assert hair.name not in viewport.STATE.renderer.ms_skipped
    assert not any("multiple scattering skipped" in text for kind, text in draw_panel(hair) if kind == "label")


def test_a_baked_world_is_refitted_when_its_light_changes_not_its_layout(lookdev_scene):
    """A Sky Texture world (baked): moving a node keeps the fitted lights, the sun's elevation refits."""
    scene, hair = lookdev_scene
    hair.hair_look.n_lights = 4
    world = bpy.data.worlds.new("Sky")
    world.use_nodes = True
    sky = world.node_tree.nodes.new('ShaderNodeTexSky')
    world.node_tree.links.new(sky.outputs["Color"], world.node_tree.nodes["Background"].inputs["Color"])
    scene.world = world
    first, _ = viewport.lights_for(hair, scene)
    sky.location = (200.0, 100.0)
    assert viewport.lights_for(hair, scene)[0] is first
    sky.sun_elevation = 1.2
    moved, _ = viewport.lights_for(hair, scene)
    assert moved is not first
    strongest = [lights.axes[np.argmax(lights.light_power().sum(axis=1))] for lights in (first, moved)]
    assert strongest[1][2] > strongest[0][2] + 0.3              # the sun rose


def test_switching_shadows_on_builds_the_maps_in_the_timer_not_the_draw(lookdev_scene):
    """Shadows and multiple scattering need the opacity maps, seconds on a big groom: a draw after they are
    switched on keeps drawing the frame as prepared (no map built) and schedules the timer, which builds
    them; the next draw has the shadows."""
    scene, hair = lookdev_scene
    look = hair.hair_look
    look.use_shadows, look.use_multiple = False, False
    look.enabled = True
    draw(scene, True)
    prepare()
    renderer = viewport.STATE.renderer
    before, builds = draw(scene, True), renderer.counters.shadow_builds
    look.use_shadows = True
    np.testing.assert_array_equal(draw(scene, True), before)
    assert renderer.counters.shadow_builds == builds and bpy.app.timers.is_registered(viewport.prepare_step)
    prepare()
    assert renderer.counters.shadow_builds == builds + 1
    shadowed = draw(scene, True)
    assert shadowed[..., :3].sum() < before[..., :3].sum()


def test_a_new_solo_compiles_its_shader_in_the_timer_not_the_draw(lookdev_scene):
    """A solo button picks another shading variant (a shader compile, seconds on some GPUs): the draw
    after the click compiles nothing, showing the solo through the prepared variant's per-lobe layers;
    the timer compiles the solo's own variant, which draws the same image."""
    scene, hair = lookdev_scene
    look = hair.hair_look
    look.enabled = True
    draw(scene, True)
    prepare()
    variants = viewport.STATE.renderer._shading.variants
    before, compiled = draw(scene, True), len(variants)
    look.solo = 'TT'
    clicked = draw(scene, True)
    assert len(variants) == compiled and bpy.app.timers.is_registered(viewport.prepare_step)
    prepare()
    assert len(variants) > compiled
    solo = draw(scene, True)
    assert 0.0 < solo[..., :3].sum() < before[..., :3].sum()
    np.testing.assert_allclose(clicked, solo, atol=1e-5)
