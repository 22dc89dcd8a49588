"""Presets (JSON round trip, bundled looks, rejection of bad files) and the Cycles export/import."""
import json
import math
import os

import bpy
import numpy as np
import pytest

import hair_lookdev
from hair_lookdev.addon import cycles, extract, groom, presets, properties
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
    look.shift_R, look.width_TRT, look.ior, look.lobe_TT = math.radians(-9.0), math.radians(17.0), 1.6, False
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
    ('{"schema": "hair_lookdev.preset", "version": 2, "settings": {"width_R": 7.5}}', "radians"),
    ('{"schema": "hair_lookdev.preset", "version": 2, "settings": {"ior": ' + "1" * 400 + '}}', "400 characters"),
    ('{"schema": "hair_lookdev.preset", "version": 2, "settings": {"ior": NaN}}', "finite"),
    ('{"schema": "hair_lookdev.preset", "version": 2, "settings": {"ior": 1e999}}', "outside"),
    ('{"schema": "hair_lookdev.preset", "version": 2, "settings": {"ior": ' + "[" * 100_000 + "]" * 100_000 + "}}",
     "too deeply"),
])
def test_bad_presets_are_rejected_and_change_nothing(hair, tmp_path, content, message):
    path = tmp_path / "bad.json"
    path.write_text(content)
    before = snapshot(hair.hair_look)
    with pytest.raises(presets.PresetError, match=message):
        presets.apply(hair.hair_look, presets.load(str(path)))
    assert snapshot(hair.hair_look) == before


def test_bad_preset_is_an_error_report_not_a_traceback(hair, tmp_path):
    """Through the operator (what the menu and the file browser run): Blender's error report names the
    problem; no Python traceback reaches the UI."""
    path = tmp_path / "deep.json"
    path.write_text('{"schema": "hair_lookdev.preset", "version": 2, "settings": {"ior": ' + "[" * 100_000 + "}")
    bpy.context.view_layer.objects.active = hair
    with bpy.context.temp_override(object=hair), pytest.raises(RuntimeError) as error:
        bpy.ops.hair_look.preset_apply(filepath=str(path))
    assert "too deeply" in str(error.value) and "Traceback" not in str(error.value)


def test_version_1_presets_in_degrees_apply_the_same_look(hair, tmp_path):
    """A preset saved by version 1 (angles in degrees) gives the look the bundled version-2 one does."""
    v2 = presets.load(presets.library()["auburn"])
    v1 = {**v2, "version": 1, "settings": {k: (math.degrees(v) if k in properties.ANGLES else v)
                                           for k, v in v2["settings"].items()}}
    assert v1["settings"]["width_R"] == pytest.approx(7.5, rel=1e-6)      # the file's 7.5 degrees
    path = tmp_path / "v1.json"
    path.write_text(json.dumps(v1))
    presets.apply(hair.hair_look, presets.load(str(path)))
    from_v1 = hair.hair_look.to_params()
    presets.apply(hair.hair_look, v2)
    for field in ("alpha_R", "alpha_TT", "alpha_TRT", "beta_R", "beta_TT", "beta_TRT", "w_c"):
        assert getattr(from_v1, field) == pytest.approx(getattr(hair.hair_look.to_params(), field), rel=1e-6)
    assert from_v1.beta_R == pytest.approx(math.radians(7.5), rel=1e-6)


def test_presets_set_melanin_and_redness(hair):
    """Applying a bundled look moves the melanin and redness sliders to the values its notes state."""
    look = hair.hair_look
    for name, path in presets.library().items():
        data = presets.load(path)
        presets.apply(look, data)
        melanin = float(data["notes"].rsplit("melanin ", 1)[1].split(",")[0])
        redness = float(data["notes"].split("redness ")[1])
        assert (look.melanin, look.melanin_redness) == pytest.approx((melanin, redness), abs=2e-3), name


def test_preset_with_a_byte_order_mark_loads(hair, tmp_path):
    path = tmp_path / "bom.json"
    path.write_bytes(b"\xef\xbb\xbf" + json.dumps(presets.to_dict(hair.hair_look, "bom")).encode())
    assert presets.load(str(path))["name"] == "bom"


def test_preset_names_in_any_script_keep_their_own_files(hair, tmp_path):
    """Names in any script are kept (file, menu, lookup); names that differ never share a file: those that
    differ only by characters a file system refuses get distinct files; a file of the name that holds
    another preset (a case-insensitive file system) is refused; NFC and NFD spellings are one name."""
    folder = str(tmp_path / "mine")
    look = hair.hair_look
    names = ["金髪", "Café", "My Look!", "My Look?", "a/b", "50%", ".hidden", "CON"]
    for i, name in enumerate(names):
        look.ior = 1.3 + 0.05 * i
        presets.add(look, name, folder)
    assert len(os.listdir(folder)) == len(names)
    assert sorted(presets.user_presets(folder)) == sorted(names)
    for i, name in enumerate(names):
        presets.apply(look, presets.load(presets.find(name, folder)))
        assert look.ior == pytest.approx(1.3 + 0.05 * i), name
    presets.add(look, "Cafe\u0301", folder)                      # NFD: the same name, replaced
    assert len(os.listdir(folder)) == len(names)
    (tmp_path / "mine" / "Tom.json").write_text(json.dumps(presets.to_dict(look, "TOM")))   # as on macOS
    with pytest.raises(presets.PresetError, match="holds 'TOM'"):
        presets.add(look, "Tom", folder)
    presets.remove("My Look?", folder)
    assert "My Look!" in presets.user_presets(folder) and "My Look?" not in presets.user_presets(folder)


@pytest.mark.parametrize("name, message", [("x" * 300, "300 characters"), ("   ", "empty")])
def test_unusable_preset_names_are_preset_errors(hair, tmp_path, name, message):
    with pytest.raises(presets.PresetError, match=message):
        presets.add(hair.hair_look, name, str(tmp_path))


def test_preset_export_adds_the_extension_and_checks_for_overwrites(hair, tmp_path):
    """Export Preset is an ExportHelper: the file browser warns before overwriting, and the .json extension
    is added (for a script's path too)."""
    from bpy_extras.io_utils import ExportHelper
    from hair_lookdev.addon import operators
    assert issubclass(operators.HAIRLOOK_OT_preset_export, ExportHelper)
    rna = bpy.ops.hair_look.preset_export.get_rna_type().properties
    assert rna["check_existing"].default is True
    bpy.context.view_layer.objects.active = hair
    with bpy.context.temp_override(object=hair):
        assert bpy.ops.hair_look.preset_export(filepath=str(tmp_path / "look")) == {'FINISHED'}
    assert os.listdir(tmp_path) == ["look.json"]
    assert presets.load(str(tmp_path / "look.json"))["name"] == "Swatch"


def test_huge_preset_file_is_rejected(hair, tmp_path):
    path = tmp_path / "huge.json"
    path.write_text(json.dumps({"pad": "x" * (presets.MAX_BYTES + 10)}))
    with pytest.raises(presets.PresetError, match="larger than"):
        presets.load(str(path))


NODES = [(model, par) for model in ("CHIANG", "HUANG") for par in ("ABSORPTION", "MELANIN", "COLOR")]


def reflectance_sigma(color, x):
    """Cycles' sigma_from_reflectance (node_principled_hair_bsdf.osl), written out here as the reference."""
    f = (((((0.245 * x) + 5.574) * x - 10.73) * x + 2.532) * x - 0.215) * x + 5.969
    return np.log(np.asarray(color[:3], float)) ** 2 / f ** 2


def cycles_sigma(node):
    """The absorption Cycles renders a Principled Hair node with (svm_closure.h): Huang converts a Color or
    Tint with its Roughness, having no Radial Roughness."""
    i = node.inputs
    x = i["Radial Roughness" if node.model == 'CHIANG' else "Roughness"].default_value
    if node.parametrization == 'ABSORPTION':
        return np.asarray(i["Absorption Coefficient"].default_value, float)
    if node.parametrization == 'COLOR':
        return reflectance_sigma(i["Color"].default_value, x)
    q = -math.log(max(1.0 - i["Melanin"].default_value, 1e-4))
    rho = i["Melanin Redness"].default_value
    return (q * (1 - rho) * np.array((0.506, 0.841, 1.653)) + q * rho * np.array((0.343, 0.733, 1.924))
            + reflectance_sigma(i["Tint"].default_value, x))


def hair_node(mat):
    return next(n for n in mat.node_tree.nodes if n.bl_idname == 'ShaderNodeBsdfHairPrincipled')


def representable_look(look, model):
    """A look each model holds exactly: Cycles' Offset pattern of shifts, widths b/2 and 2b for TT and
    TRT, R narrower through Chiang's Coat or b for Huang; Huang's eccentricity and lobe gains up to 1."""
    look.absorption = (0.4, 0.8, 1.6)
    look.shift_R, look.shift_TT, look.shift_TRT = (math.radians(d) for d in (-4.0, 2.0, 6.0))
    look.width_R, look.width_TT, look.width_TRT = (math.radians(d) for d in (
        (6.5 if model == 'CHIANG' else 8.0), 4.0, 16.0))
    look.ior = 1.6
    if model == 'HUANG':
        look.eccentricity, look.gain_R, look.gain_TT, look.gain_TRT = 0.85, 0.9, 0.7, 1.0


@pytest.mark.parametrize("model, parametrization", NODES)
def test_look_round_trips_through_each_node(hair, model, parametrization):
    """Look -> node -> look: Cycles renders the look's absorption (by its own formulas, above) and an import
    gives the look back; nothing is reported lost."""
    look = hair.hair_look
    representable_look(look, model)
    before = snapshot(look)
    mat, lost = cycles.export_material(hair, look, model, parametrization)
    node = hair_node(mat)
    assert (node.model, node.parametrization, lost) == (model, parametrization, [])
    np.testing.assert_allclose(cycles_sigma(node), look.absorption, rtol=1e-4)
    assert node.inputs["Offset"].default_value == pytest.approx(math.radians(4))
    fresh = bpy.data.objects.new("Fresh", bpy.data.hair_curves.new("Fresh")).hair_look
    cycles.import_material(mat, fresh)
    after = snapshot(fresh)
    for k in before:
        if isinstance(before[k], tuple):
            np.testing.assert_allclose(after[k], before[k], rtol=1e-4)
        elif isinstance(before[k], float):
            assert after[k] == pytest.approx(before[k], rel=1e-3, abs=1e-4), k
    assert fresh.eccentricity == pytest.approx(look.eccentricity, abs=1e-6)


def source_node(model, parametrization):
    """A Principled Hair material as an artist might set it up, every input read away from its default."""
    mat = bpy.data.materials.new(f"{model} {parametrization}")
    node = mat.node_tree.nodes.new('ShaderNodeBsdfHairPrincipled')
    node.model, node.parametrization = model, parametrization
    values = {"Roughness": 0.35, "Offset": math.radians(3.0), "IOR": 1.6, "Absorption Coefficient": (0.4, 0.9, 2.0),
              "Melanin": 0.6, "Melanin Redness": 0.3, "Tint": (0.9, 0.8, 0.7, 1.0), "Color": (0.3, 0.15, 0.05, 1.0),
              **({"Coat": 0.25, "Radial Roughness": 0.45} if model == 'CHIANG' else
                 {"Aspect Ratio": 0.8, "Reflection": 0.9, "Transmission": 0.6, "Secondary Reflection": 0.75})}
    for name, value in values.items():
        if name in node.inputs:                              # the inputs this model and parametrisation use
            node.inputs[name].default_value = value
    return mat, node


@pytest.mark.parametrize("model, parametrization", NODES)
def test_node_round_trips_through_the_look(hair, model, parametrization):
    """Node -> look -> node, either model, any parametrisation: the look gets the absorption Cycles renders
    (its own formulas, above), Huang's Aspect Ratio as the eccentricity and its lobe factors as gains; the
    exported node renders the same absorption, roughness, offset, IOR and Coat or Huang's inputs."""
    mat, node = source_node(model, parametrization)
    look = hair.hair_look
    values, linked = cycles.import_material(mat, look)
    assert linked == []
    np.testing.assert_allclose(look.absorption, cycles_sigma(node), rtol=1e-4)
    assert look.shift_R == pytest.approx(-math.radians(3.0), rel=1e-5)
    huang = model == 'HUANG'
    assert look.eccentricity == pytest.approx(0.8 if huang else 1.0)
    assert (look.gain_R, look.gain_TT, look.gain_TRT) == pytest.approx((0.9, 0.6, 0.75) if huang else (1, 1, 1))
    assert set(values) >= {"absorption", "shift_R", "width_TRT", "ior", "eccentricity", "gain_TRT", "melanin"}
    back, lost = cycles.export_material(hair, look, model, parametrization)
    assert lost == []
    again = hair_node(back)
    np.testing.assert_allclose(cycles_sigma(again), cycles_sigma(node), rtol=1e-4)
    same = ["Roughness", "Offset", "IOR"] + (["Aspect Ratio", "Reflection", "Transmission", "Secondary Reflection"]
                                             if huang else ["Coat"])
    for name in same:
        assert again.inputs[name].default_value == pytest.approx(node.inputs[name].default_value, rel=1e-4), name


def test_export_reports_what_cycles_cannot_hold(hair):
    look = hair.hair_look
    look.eccentricity, look.gain_R = 0.8, 2.0
    _, lost = cycles.export_material(hair, look, 'CHIANG', 'ABSORPTION')
    assert any(s.startswith("Eccentricity 0.8 (gets 1)") for s in lost) and any("R Gain 2" in s for s in lost)
    _, lost = cycles.export_material(hair, look, 'HUANG', 'ABSORPTION')
    assert [s for s in lost if "Gain" in s] == ["R Gain 2 (gets 1)"] and not any("Eccentricity" in s for s in lost)


def test_import_operator_reports_the_values_it_set(hair, capfd):
    mat, _ = source_node('HUANG', 'MELANIN')
    hair.data.materials.append(mat)
    bpy.context.view_layer.objects.active = hair
    with bpy.context.temp_override(object=hair):
        assert bpy.ops.hair_look.import_cycles() == {'FINISHED'}
    report = capfd.readouterr().out
    for shown in ("R Shift -3 deg", "TT Shift 1.5 deg", "Eccentricity 0.8", "TT Gain 0.6", "IOR 1.6", "Melanin",
                  "Redness", "Absorption"):
        assert shown in report, (shown, report)


@pytest.mark.parametrize("model, parametrization", [("CHIANG", "ABSORPTION"), ("HUANG", "COLOR")])
def test_exported_material_renders_in_cycles(hair, tmp_path, model, parametrization):
    representable_look(hair.hair_look, model)
    cycles.export_material(hair, hair.hair_look, model, parametrization)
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


def test_import_from_cycles_sets_melanin_and_redness(hair):
    """A melanin node without tint gives the sliders its melanin and redness."""
    mat, node = source_node('CHIANG', 'MELANIN')
    node.inputs["Tint"].default_value = (1.0, 1.0, 1.0, 1.0)
    cycles.import_material(mat, hair.hair_look)
    assert (hair.hair_look.melanin, hair.hair_look.melanin_redness) == pytest.approx((0.6, 0.3), abs=1e-5)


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
        assert os.listdir(tmp_path / "mine") == ["My Look!.json"]
        assert bpy.ops.hair_look.preset_apply(name="black") == {'FINISHED'}
        assert snapshot(look) != saved
        log = []

        class Menu:
            layout = FakeLayout(log)
            path_menu = bpy.types.Menu.path_menu
        operators.HAIRLOOK_MT_presets.draw(Menu(), bpy.context)
        applied = [v for kind, *rest in log if kind == "set" for op, name, v in [rest] if name == "filepath"]
        assert sorted(os.path.basename(p) for p in applied) == sorted(
            [f + ".json" for f in presets.library()] + ["My Look!.json"])
        removable = [v for kind, *rest in log if kind == "set" for op, name, v in [rest]
                     if op == "hair_look.preset_add" and name == "name"]
        assert "My Look!" in removable and "black" not in removable
        assert bpy.ops.hair_look.preset_apply(filepath=str(tmp_path / "mine" / "My Look!.json")) == {'FINISHED'}
        assert snapshot(look) == saved
        assert bpy.ops.hair_look.preset_apply(name="My Look!") == {'FINISHED'}
        with pytest.raises(RuntimeError, match="cannot be removed"):
            bpy.ops.hair_look.preset_add(name="black", remove_name=True)
        assert bpy.ops.hair_look.preset_add(name="My Look!", remove_name=True) == {'FINISHED'}
    assert os.listdir(tmp_path / "mine") == []
