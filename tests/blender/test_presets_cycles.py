"""Presets (JSON round trip, bundled looks, rejection of bad files) and the Cycles export/import."""
import json
import math
import os

import bpy
import numpy as np
import pytest

import hair_lookdev
from hair_lookdev.addon import cycles, extract, groom, presets
from hair_lookdev.precompute.srbf import SRBFLights


@pytest.fixture
def hair(clean_scene):
    hair_lookdev.register()
    pos, offsets, radius = groom.straight_groom(100)
    yield groom.make_curves_object("Swatch", pos, offsets, radius * 20)
    hair_lookdev.unregister()


def snapshot(look):
    return {k: (tuple(round(v, 5) for v in getattr(look, k)) if k == "absorption" else
                round(getattr(look, k), 5) if isinstance(getattr(look, k), float) else getattr(look, k))
            for k in presets.KEYS}


def test_preset_round_trip(hair, tmp_path):
    look = hair.hair_look
    look.absorption = (0.3, 0.6, 1.2)
    look.shift_R, look.width_TRT, look.ior, look.lobe_TT = -9.0, 17.0, 1.6, False
    path = str(tmp_path / "mine.json")
    presets.save(look, path, "mine")
    other = bpy.data.objects.new("Other", bpy.data.hair_curves.new("Other")).hair_look
    presets.apply(other, presets.load(path))
    assert snapshot(other) == snapshot(look)


def test_bundled_presets_match_cycles_melanin_and_render(hair, renderer):
    """Each bundled look's absorption is Cycles' melanin formula of its stated melanin/redness; each renders."""
    lib = presets.library()
    assert set(lib) == {"black", "brown", "auburn", "blond", "platinum", "grey"}
    lights = SRBFLights(np.array([[0.0, -0.6, 0.8]]), np.array([0.4]), np.ones((1, 3)))
    geom = extract.hair_from_object(hair, bpy.context.evaluated_depsgraph_get())
    renderer.set_geometry(geom, key="presets")
    vp, eye, pf = extract.view_from_matrices(extract.look_at((0, -0.6, 0), (0, 0, 0)),
                                             extract.perspective(math.radians(30), 1, 0.1, 10), 32)
    means = {}
    for name, path in lib.items():
        data = presets.load(path)
        m = float(data["notes"].rsplit("melanin ", 1)[1].split(",")[0])
        red = float(data["notes"].split("redness ")[1])
        mt = -math.log(max(1.0 - m, 1e-4))
        expect = [mt * (1 - red) * e + mt * red * p for e, p in zip((0.506, 0.841, 1.653), (0.343, 0.733, 1.924))]
        np.testing.assert_allclose(data["settings"]["absorption"], expect, atol=1e-4)
        presets.apply(hair.hair_look, data)
        renderer.set_lighting(hair.hair_look.to_params(), lights)
        img = renderer.render(vp, eye, 32, 32, pf, key="presets")["TT"]
        drawn = np.all(np.isfinite(img)) and img[..., 3].max() > 0
        assert drawn, f"{name}: nothing drawn; G-buffer maxima " + str(
            {k: v.reshape(-1, 4).max(axis=0).round(4).tolist() for k, v in renderer.read_gbuffer(32, 32).items()})
        means[name] = img[..., :3].sum() / max(img[..., 3].sum(), 1e-9)
    assert means["platinum"] > means["blond"] > means["brown"] > means["black"]


@pytest.mark.parametrize("content, message", [
    ("{not json", "not valid JSON"),
    ('{"schema": "other", "version": 1, "settings": {}}', "not a hair look preset"),
    ('{"schema": "hair_lookdev.preset", "version": 99, "settings": {}}', "newer than this add-on"),
    ('{"schema": "hair_lookdev.preset", "version": 1, "settings": {"ior": 1.5, "color": 1}}', "unknown preset keys"),
    ('{"schema": "hair_lookdev.preset", "version": 1, "settings": {"ior": "high"}}', "wrong type"),
    ('{"schema": "hair_lookdev.preset", "version": 1, "settings": {"absorption": [1, 2]}}', "wrong type"),
    ('{"schema": "hair_lookdev.preset", "version": 1, "settings": {"ior": 1.5, "width_R": 500.0}}', "outside"),
])
def test_bad_presets_are_rejected_and_change_nothing(hair, tmp_path, content, message):
    path = tmp_path / "bad.json"
    path.write_text(content)
    before = snapshot(hair.hair_look)
    with pytest.raises(presets.PresetError, match=message):
        presets.apply(hair.hair_look, presets.load(str(path)))
    assert snapshot(hair.hair_look) == before


def test_huge_preset_file_is_rejected(hair, tmp_path):
    path = tmp_path / "huge.json"
    path.write_text(json.dumps({"pad": "x" * (presets.MAX_BYTES + 10)}))
    with pytest.raises(presets.PresetError, match="larger than"):
        presets.load(str(path))


def test_cycles_export_round_trip_and_render(hair, tmp_path):
    look = hair.hair_look
    look.absorption = (0.4, 0.8, 1.6)
    look.shift_R, look.shift_TT, look.shift_TRT = -4.0, 2.0, 6.0
    look.width_R, look.width_TT, look.width_TRT = 8.0, 4.0, 16.0
    look.ior = 1.6
    before = snapshot(look)
    mat = cycles.export_material(hair, look)
    node = next(n for n in mat.node_tree.nodes if n.bl_idname == 'ShaderNodeBsdfHairPrincipled')
    assert node.parametrization == 'ABSORPTION' and node.inputs["Offset"].default_value == pytest.approx(math.radians(4))
    fresh = bpy.data.objects.new("Fresh", bpy.data.hair_curves.new("Fresh")).hair_look
    cycles.import_material(mat, fresh)
    after = snapshot(fresh)
    for k in before:
        if isinstance(before[k], tuple):
            np.testing.assert_allclose(after[k], before[k], rtol=1e-4)
        elif isinstance(before[k], float):
            assert after[k] == pytest.approx(before[k], rel=1e-3, abs=1e-3), k
    scene = bpy.context.scene
    cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    scene.collection.objects.link(cam)
    cam.location, cam.rotation_euler = (0.0, -0.6, 0.0), (math.pi / 2, 0.0, 0.0)
    scene.camera = cam
    world = bpy.data.worlds.new("White")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    scene.world = world
    scene.render.engine = 'CYCLES'
    scene.cycles.samples = 4
    scene.cycles.device = 'CPU'
    scene.render.resolution_x = scene.render.resolution_y = 24
    scene.render.filepath = str(tmp_path / "cycles.png")
    scene.render.film_transparent = True
    bpy.ops.render.render(write_still=True)
    img = bpy.data.images.load(scene.render.filepath)
    px = np.array(img.pixels[:]).reshape(24, 24, 4)
    assert px[..., 3].max() > 0.1, "the exported material renders hair in Cycles"


def test_import_without_hair_material_is_a_clear_error(hair):
    mat = bpy.data.materials.new("Plain")
    mat.use_nodes = True
    with pytest.raises(ValueError, match="Principled Hair"):
        cycles.import_material(mat, hair.hair_look)


def test_operators_run_from_a_script(hair, tmp_path):
    bpy.context.view_layer.objects.active = hair
    path = str(tmp_path / "op.json")
    with bpy.context.temp_override(object=hair):
        assert bpy.ops.hair_look.preset_apply(name="auburn") == {'FINISHED'}
        auburn = snapshot(hair.hair_look)
        assert bpy.ops.hair_look.preset_export(filepath=path) == {'FINISHED'}
        assert bpy.ops.hair_look.preset_apply(name="blond") == {'FINISHED'}
        assert bpy.ops.hair_look.preset_apply(filepath=path) == {'FINISHED'}
        assert snapshot(hair.hair_look) == auburn
        assert bpy.ops.hair_look.export_cycles() == {'FINISHED'}
        hair.active_material_index = len(hair.data.materials) - 1
        assert bpy.ops.hair_look.import_cycles() == {'FINISHED'}
        with pytest.raises(RuntimeError):
            bpy.ops.hair_look.preset_apply(name="no-such-look")


def test_preset_menu_adds_applies_and_removes_saved_looks(hair, tmp_path, monkeypatch):
    """Blender's preset-menu workflow on JSON presets: + saves the look under a name, the menu lists it
    beside the bundled looks, clicking applies it, - removes it; bundled looks cannot be removed."""
    from hair_lookdev.addon import operators, paths
    from test_addon import FakeLayout
    monkeypatch.setattr(paths, "user_presets", lambda: str(tmp_path / "mine"))
    bpy.context.view_layer.objects.active = hair
    look = hair.hair_look
    look.absorption, look.density_back = (0.4, 0.8, 1.6), 0.35
    saved = snapshot(look)
    with bpy.context.temp_override(object=hair):
        assert bpy.ops.hair_look.preset_add(name="My Look!") == {'FINISHED'}
        assert os.listdir(tmp_path / "mine") == ["My_Look.json"]
        assert bpy.ops.hair_look.preset_apply(name="black") == {'FINISHED'}
        assert snapshot(look) != saved
        log = []

        class Menu:
            layout = FakeLayout(log)
            path_menu = bpy.types.Menu.path_menu
        operators.HAIRLOOK_MT_presets.draw(Menu(), bpy.context)
        applied = [v for kind, *rest in log if kind == "set" for op, name, v in [rest] if name == "filepath"]
        assert sorted(os.path.basename(p) for p in applied) == sorted(
            [f + ".json" for f in presets.library()] + ["My_Look.json"])
        removable = [v for kind, *rest in log if kind == "set" for op, name, v in [rest]
                     if op == "hair_look.preset_add" and name == "name"]
        assert "My Look" in removable and "black" not in removable
        assert bpy.ops.hair_look.preset_apply(filepath=str(tmp_path / "mine" / "My_Look.json")) == {'FINISHED'}
        assert snapshot(look) == saved
        assert bpy.ops.hair_look.preset_apply(name="My_Look") == {'FINISHED'}
        with pytest.raises(RuntimeError, match="cannot be removed"):
            bpy.ops.hair_look.preset_add(name="black", remove_name=True)
        assert bpy.ops.hair_look.preset_add(name="My_Look", remove_name=True) == {'FINISHED'}
    assert os.listdir(tmp_path / "mine") == []
