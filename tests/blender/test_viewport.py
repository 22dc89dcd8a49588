"""The viewport overlay, called offscreen with given matrices over a GPUOffScreen.draw_view3d of the
scene (the bpy module never runs draw handlers, PLATFORM.md §2.7)."""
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
            (overlay or viewport.draw_objects)(scene, bpy.context.evaluated_depsgraph_get(), view, proj, SIZE, SIZE,
                                               depth)
        buf = fb.read_color(0, 0, SIZE, SIZE, 4, 0, 'FLOAT')
    buf.dimensions = SIZE * SIZE * 4
    off.free()
    return np.asarray(buf, np.float32).reshape(SIZE, SIZE, 4)[::-1].copy()


def test_overlay_draws_hair_hidden_behind_a_mesh_in_front(lookdev_scene):
    scene, hair = lookdev_scene
    hair.hair_look.enabled = True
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
    draw(scene, True)
    renderer = viewport.STATE.renderer
    before = dict(vars(renderer.counters))
    fits = []
    real_fit = viewport.srbf.fit_srbf_cached
    monkeypatch.setattr(viewport.srbf, "fit_srbf_cached", lambda *a, **k: fits.append(1) or real_fit(*a, **k))
    hair.hair_look.absorption = (3.0, 2.0, 1.0)
    draw(scene, True)
    draw(scene, True)                                    # nothing changed: no upload at all
    after = vars(renderer.counters)
    assert after["uniform_updates"] == before["uniform_updates"] + 1
    for k in ("batch_builds", "table_uploads", "shader_compiles"):
        assert after[k] == before[k]
    assert not fits, "a parameter edit must not refit the environment"
    hair.location.x += 0.1                                # a transform rebuilds only this object's buffers
    draw(scene, True)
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
    draw(scene, True)
    assert hair.name in viewport.STATE.geometry and viewport.STATE.frame_seconds > 0
    hair.hair_look.enabled = False
    draw(scene, True)
    assert hair.name not in viewport.STATE.geometry
    assert hair.name not in viewport.STATE.renderer._batches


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


def test_a_shader_that_fails_to_compile_hands_the_hair_back_to_blender(lookdev_scene, monkeypatch):
    """A real GLSL compile failure: the draw returns, the panel shows Blender's log, the look switches off
    (Blender's drawing restored) with no renderer left; with the shader fixed the look draws again."""
    from hair_lookdev.addon import renderer as renderer_mod
    from test_addon import draw_panel
    scene, hair = lookdev_scene
    hair.display_type = 'WIRE'
    hair.hair_look.enabled = True
    assert hair.display_type == 'BOUNDS'
    real = renderer_mod.shader_source
    monkeypatch.setattr(renderer_mod, "shader_source",
                        lambda *names: real(*names) + ("\nvoid broken() { undefined_symbol_q(); }\n"
                                                       if "shade_frag.glsl" in names else ""))
    viewport.STATE.__init__()
    ok = []
    draw(scene, True, lambda *args: ok.append(viewport.draw_safely(*args)))
    assert ok == [False] and "undefined_symbol_q" in viewport.STATE.error
    assert viewport.STATE.renderer is None and viewport.STATE.geometry == {}
    log = draw_panel(hair)
    assert any("undefined_symbol_q" in text for kind, text in log if kind == "label")
    viewport.apply_fallback()                          # the timer's work (the bpy module runs no timers)
    assert not hair.hair_look.enabled and hair.display_type == 'WIRE'
    monkeypatch.setattr(renderer_mod, "shader_source", real)
    hair.hair_look.enabled = True
    ok.clear()
    image = draw(scene, True, lambda *args: ok.append(viewport.draw_safely(*args)))
    assert ok == [True] and viewport.STATE.error is None and image[..., 3].max() > 0


def test_painting_a_mapped_attribute_re_extracts_only_that_groom(lookdev_scene):
    scene, hair = lookdev_scene
    look = hair.hair_look
    look.enabled = True
    att = hair.data.attributes.new("paint", 'FLOAT', 'CURVE')
    m = look.attribute_maps.add()
    m.attribute, m.target = "paint", 'MELANIN'
    draw(scene, True)
    builds = viewport.STATE.renderer.counters.batch_builds
    draw(scene, True)
    assert viewport.STATE.renderer.counters.batch_builds == builds
    att.data.foreach_set("value", np.linspace(0.0, 1.0, len(att.data)).astype(np.float32))
    hair.data.update_tag()
    draw(scene, True)
    assert viewport.STATE.renderer.counters.batch_builds == builds + 1


def test_a_redraw_reads_strands_only_after_blender_updated_the_object(lookdev_scene, monkeypatch):
    """A camera move or a plain redraw takes no fingerprint (no strand read); moving the object, a
    frame change and an undo step each make the next draw check it again."""
    scene, hair = lookdev_scene
    hair.hair_look.enabled = True
    draw(scene, True)
    taken = []
    real = viewport._fingerprint
    monkeypatch.setattr(viewport, "_fingerprint", lambda *args: taken.append(1) or real(*args))
    draw(scene, True)
    assert taken == []
    builds = viewport.STATE.renderer.counters.batch_builds
    hair.location.x += 0.01
    draw(scene, True)
    assert len(taken) == 1 and viewport.STATE.renderer.counters.batch_builds == builds + 1
    scene.frame_set(scene.frame_current + 1)
    draw(scene, True)
    assert len(taken) == 2 and viewport.STATE.renderer.counters.batch_builds == builds + 1   # same groom
    viewport._on_frame_or_undo()                       # what Blender's undo_post handler calls
    draw(scene, True)
    assert len(taken) == 3


def test_the_panel_says_when_an_objects_multiple_scattering_is_skipped(lookdev_scene):
    from test_addon import draw_panel
    scene, hair = lookdev_scene
    hair.hair_look.enabled = True
    hair.hair_look.density_front = hair.hair_look.density_back = 0.001
    draw(scene, True)
    assert hair.name in viewport.STATE.renderer.ms_skipped
    assert any("multiple scattering skipped" in text for kind, text in draw_panel(hair) if kind == "label")
    hair.hair_look.density_front = hair.hair_look.density_back = 0.7
    draw(scene, True)
    assert hair.name not in viewport.STATE.renderer.ms_skipped
    assert not any("multiple scattering skipped" in text for kind, text in draw_panel(hair) if kind == "label")
