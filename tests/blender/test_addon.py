"""The extension's registration and settings (background bpy)."""
import ast
import math
import os
import warnings

import bpy
import numpy as np
import pytest

import hair_lookdev
from hair_lookdev.addon import properties, ui
from hair_lookdev.precompute.params import DEG, HairParams

ADDON = os.path.join(os.path.dirname(hair_lookdev.__file__), "addon")


@pytest.fixture
def registered(clean_scene):
    hair_lookdev.register()
    yield clean_scene
    hair_lookdev.unregister()


def handler_counts():
    return {k: len(v) for k in dir(bpy.app.handlers) if isinstance(v := getattr(bpy.app.handlers, k), list)}


def test_register_unregister_reregister_leaves_nothing_behind(clean_scene):
    before = handler_counts()
    for _ in range(2):
        hair_lookdev.register()
        assert hasattr(bpy.types.Object, "hair_look")
        assert getattr(bpy.types, "HAIRLOOK_PT_panel", None) is not None
        assert handler_counts() != before                 # load, depsgraph, frame and undo handlers
        hair_lookdev.unregister()
        assert not hasattr(bpy.types.Object, "hair_look")
        assert getattr(bpy.types, "HAIRLOOK_PT_panel", None) is None
        assert handler_counts() == before


def test_register_touches_no_blend_data():
    """docs/platform.md §1.3: register() may not use bpy.data or bpy.context (the wheel does not enforce it)."""
    for name in os.listdir(ADDON):
        if not name.endswith(".py"):
            continue
        tree = ast.parse(open(os.path.join(ADDON, name), encoding="utf-8").read())
        for fn in ast.walk(tree):
            if isinstance(fn, ast.FunctionDef) and fn.name in ("register", "unregister"):
                used = {f"{n.value.id}.{n.attr}" for n in ast.walk(fn)
                        if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name)}
                assert not used & {"bpy.data", "bpy.context"}, f"{name}:{fn.name} uses {used}"


def test_settings_default_to_the_model_defaults(registered):
    obj = bpy.data.objects.new("Hair", bpy.data.hair_curves.new("Hair"))
    prm = obj.hair_look.to_params()
    ref = HairParams()
    for field in ("alpha_R", "alpha_TT", "alpha_TRT", "beta_R", "beta_TT", "beta_TRT", "eta", "ecc", "k_G", "w_c"):
        assert getattr(prm, field) == pytest.approx(getattr(ref, field), rel=1e-6)
    assert prm.sigma_a == pytest.approx(ref.sigma_a, rel=1e-6)
    assert obj.hair_look.lobes() == ("R", "TT", "TRT")


def test_out_of_range_values_are_clamped_with_a_warning(registered):
    obj = bpy.data.objects.new("Hair", bpy.data.hair_curves.new("Hair"))
    obj.hair_look.width_R = math.radians(8.0)
    obj.hair_look["ior"] = 50.0                      # an old file or a script bypassing the UI limits
    obj.hair_look["width_TT"] = -5.0
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        prm = obj.hair_look.to_params()
    assert prm.eta == 3.0 and prm.beta_TT == pytest.approx(0.1 * DEG)
    assert prm.beta_R == pytest.approx(8.0 * DEG)
    assert sum("clamped" in str(w.message) for w in caught) == 2


ANGLES = {"shift_R": "alpha_R", "shift_TT": "alpha_TT", "shift_TRT": "alpha_TRT", "width_R": "beta_R",
          "width_TT": "beta_TT", "width_TRT": "beta_TRT", "caustic_width": "w_c"}
DEGREES = {"shift_R": -9.0, "shift_TT": 4.5, "shift_TRT": 13.5, "width_R": 8.0, "width_TT": 4.0, "width_TRT": 16.0,
           "caustic_width": 20.0}


def test_angles_are_radians_for_scripts_drivers_and_keyframes(registered):
    """Blender's convention: angle properties hold radians (shown in the scene's unit); what a script, a
    driver or a keyframe writes is what the model gets."""
    obj = bpy.data.objects.new("Hair", bpy.data.hair_curves.new("Hair"))
    bpy.context.scene.collection.objects.link(obj)
    look = obj.hair_look
    for key in ANGLES:
        prop = look.bl_rna.properties[key]
        assert (prop.subtype, prop.unit) == ('ANGLE', 'ROTATION'), key
    look.shift_R = math.radians(-9.0)                               # a script
    driver = look.driver_add("width_TRT").driver                    # a driver, in radians
    driver.expression = "0.3"
    look.caustic_width = math.radians(10.0)
    look.keyframe_insert("caustic_width", frame=1)
    look.caustic_width = math.radians(30.0)
    look.keyframe_insert("caustic_width", frame=11)
    bpy.context.scene.frame_set(6)                                  # halfway (Bezier, symmetric): 20 degrees
    prm = look.to_params()
    assert prm.alpha_R == pytest.approx(math.radians(-9.0), rel=1e-6)
    assert prm.beta_TRT == pytest.approx(0.3, rel=1e-6)
    assert prm.w_c == pytest.approx(math.radians(20.0), rel=1e-5)


def _old_file(tmp_path):
    """Save the file as the version before the stamp would have: handlers off, then re-register."""
    hair_lookdev.unregister()
    path = str(tmp_path / "old.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    hair_lookdev.register()
    return path


def _degrees_look(name):
    """A look as version 1 stored it: raw degrees, animated width_R (keys in degrees), a driven TT shift."""
    obj = bpy.data.objects.new(name, bpy.data.hair_curves.new(name))
    bpy.context.scene.collection.objects.link(obj)
    look = obj.hair_look
    look.ior = 1.6
    for key, deg in DEGREES.items():
        look[key] = deg
    for frame, deg in ((1, 6.0), (11, 10.0)):
        look["width_R"] = deg
        look.keyframe_insert("width_R", frame=frame)
    look.driver_add("shift_TT").driver.expression = "4.5"
    assert "data_version" not in look                     # raw writes only: no stamp, as version 1
    return obj


def _expected(frame_degrees_width_r):
    """The look's model parameters as version 1 read them: degrees times pi / 180."""
    degrees = {**DEGREES, "width_R": frame_degrees_width_r}
    return HairParams(**{**vars(HairParams()), **{ANGLES[k]: math.radians(v) for k, v in degrees.items()},
                         "eta": 1.6})


def _params_at(obj, frame):
    bpy.context.scene.frame_set(frame)
    return obj.hair_look.to_params()


def assert_same_params(prm, ref):
    for field in (*ANGLES.values(), "eta"):
        assert getattr(prm, field) == pytest.approx(getattr(ref, field), rel=1e-5), field


def test_old_files_load_with_the_same_look(registered, tmp_path):
    """A look saved with degrees (version 1: no stamp) renders the same after opening the file: its values,
    keyframes and driver converted once; saving and opening again converts nothing; appending it from
    the old file converts it too."""
    _degrees_look("Old")
    path = _old_file(tmp_path)
    bpy.ops.wm.open_mainfile(filepath=path)
    obj = bpy.data.objects["Old"]
    assert obj.hair_look.data_version == properties.LOOK_VERSION
    assert_same_params(_params_at(obj, 1), _expected(6.0))
    assert_same_params(_params_at(obj, 11), _expected(10.0))
    again = str(tmp_path / "again.blend")
    bpy.ops.wm.save_as_mainfile(filepath=again)
    bpy.ops.wm.open_mainfile(filepath=again)
    assert_same_params(_params_at(bpy.data.objects["Old"], 11), _expected(10.0))
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.ops.wm.append(directory=path + "/Object/", filename="Old")
    assert_same_params(_params_at(bpy.data.objects["Old"], 1), _expected(6.0))


def test_looks_written_without_rna_are_saved_as_radians(registered, tmp_path):
    """A look this version stored without an RNA write (a script's raw value) is stamped on save, so
    opening the file does not take its radians for degrees."""
    obj = bpy.data.objects.new("New", bpy.data.hair_curves.new("New"))
    bpy.context.scene.collection.objects.link(obj)
    obj.hair_look["width_R"] = 0.2
    path = str(tmp_path / "new.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    bpy.ops.wm.open_mainfile(filepath=path)
    assert bpy.data.objects["New"].hair_look.to_params().beta_R == pytest.approx(0.2, rel=1e-6)


def test_panel_polls_only_hair_objects(registered):
    class Ctx:
        object = None
    assert not ui.HAIRLOOK_PT_panel.poll(Ctx())
    Ctx.object = bpy.data.objects.new("Mesh", bpy.data.meshes.new("Mesh"))
    assert not ui.HAIRLOOK_PT_panel.poll(Ctx())
    Ctx.object = bpy.data.objects.new("Hair", bpy.data.hair_curves.new("Hair"))
    assert ui.HAIRLOOK_PT_panel.poll(Ctx())
    assert properties.HairLookSettings in properties.CLASSES


def cycles_melanin(m, rho):
    """Cycles' melanin absorption (svm_closure.h), written out here as the reference."""
    q = -math.log(max(1.0 - m, 1e-4))
    return [q * (1 - rho) * e + q * rho * p for e, p in zip((0.506, 0.841, 1.653), (0.343, 0.733, 1.924))]


def test_melanin_and_redness_follow_the_absorption(registered):
    """Sliders in step with the absorption: a fresh look's sliders give its absorption; an absorption set
    directly (a script) moves them to its melanin and redness, and setting them again changes nothing."""
    look = bpy.data.objects.new("Hair", bpy.data.hair_curves.new("Hair")).hair_look
    np.testing.assert_allclose(cycles_melanin(look.melanin, look.melanin_redness), look.absorption, atol=2e-3)
    look.absorption = cycles_melanin(0.62, 0.1)
    assert (look.melanin, look.melanin_redness) == pytest.approx((0.62, 0.1), abs=1e-5)
    before = tuple(look.absorption)
    look.melanin_redness = look.melanin_redness
    np.testing.assert_allclose(look.absorption, before, rtol=1e-5)
    look.absorption = (0.0, 0.0, 0.0)
    assert look.melanin == 0.0 and look.melanin_redness == pytest.approx(0.1, abs=1e-5)


def test_melanin_sets_the_absorption(registered):
    """The melanin and redness sliders write Cycles' melanin absorption into the look's absorption."""
    from hair_lookdev.precompute import principled
    look = bpy.data.objects.new("Hair", bpy.data.hair_curves.new("Hair")).hair_look
    look.melanin, look.melanin_redness = 0.3, 0.8
    assert tuple(look.absorption) == pytest.approx(principled.melanin_absorption(0.3, 0.8), rel=1e-6)
    assert look.to_params().sigma_a == pytest.approx(principled.melanin_absorption(0.3, 0.8), rel=1e-6)


class OperatorProps:
    """The properties a layout's operator() button returns; setting one must name a real property."""

    def __init__(self, idname, log):
        group, op = idname.split(".")
        names = getattr(getattr(bpy.ops, group), op).get_rna_type().properties.keys()
        object.__setattr__(self, "_names", set(names))
        object.__setattr__(self, "_log", log)
        object.__setattr__(self, "_idname", idname)

    def __setattr__(self, name, value):
        assert name in self._names, f"{self._idname} has no property {name!r}"
        self._log.append(("set", self._idname, name, value))


class FakeLayout:
    """Records what the panel draws; every prop() must name a real property of its data."""

    def __init__(self, log):
        self.log = log
        self.use_property_split = False
        self.active = True

    def _child(self, *args, **kwargs):
        return FakeLayout(self.log)

    row = column = box = _child

    def prop(self, data, name, **kwargs):
        assert name in data.bl_rna.properties, f"the panel draws a missing property {name!r}"
        self.log.append(("prop", name))

    def menu(self, name, **kwargs):
        assert getattr(bpy.types, name, None) is not None, f"the panel shows a missing menu {name!r}"
        self.log.append(("menu", name))

    def operator(self, idname, **kwargs):
        group, op = idname.split(".")
        assert hasattr(getattr(bpy.ops, group), op), f"the panel shows a missing operator {idname!r}"
        self.log.append(("operator", idname))
        return OperatorProps(idname, self.log)

    def separator(self, **kwargs):
        pass

    def label(self, text="", **kwargs):
        self.log.append(("label", text))


def draw_panel(obj, panels=ui.CLASSES):
    """What the look-dev panel and its sub-panels draw (headers and bodies) for ``obj``, as FakeLayout's log."""
    log = []

    class Panel:
        layout = FakeLayout(log)

    class Context:
        object = obj
    for panel in panels:
        for method in ("draw_header", "draw"):
            if hasattr(panel, method):
                getattr(panel, method)(Panel(), Context())
    return log


@pytest.mark.parametrize("environment", ["WORLD", "STUDIO", "FILE"])
def test_panel_draws_every_setting(registered, environment):
    """Draw the panel and its sub-panels into a recording layout: every property, menu and operator they
    name exists, and every setting of the look is on them once (those of another environment excepted)."""
    obj = bpy.data.objects.new("Hair", bpy.data.hair_curves.new("Hair"))
    obj.hair_look.environment = environment
    log = draw_panel(obj)
    drawn = [name for kind, name in log if kind == "prop"]
    assert len(drawn) == len(set(drawn)), sorted(drawn)
    other = {"environment_file", "studio_light", "studio_rotation", "studio_strength"}
    settings = {p.identifier for p in obj.hair_look.bl_rna.properties
                if not p.is_hidden and p.type != 'COLLECTION' and p.identifier not in ("rna_type", "name")}
    assert settings - other <= set(drawn), settings - other - set(drawn)
    assert ("environment_file" in drawn) == (environment == "FILE")
    assert ("studio_light" in drawn) == ("studio_rotation" in drawn) == (environment == "STUDIO")


def test_solo_shows_one_term_in_the_viewport_and_batch_keeps_all(registered):
    look = bpy.data.objects.new("Hair", bpy.data.hair_curves.new("Hair")).hair_look
    assert look.lobes() == ("R", "TT", "TRT") and look.multiple()
    look.solo = 'TT'
    assert look.lobes() == ("TT",) and not look.multiple() and look.gains() == (0.0, 1.0, 0.0, 0.0)
    look.solo = 'MS'
    assert look.lobes() == () and look.multiple() and look.gains() == (0.0, 0.0, 0.0, 1.0)
    assert look.lobes(solo=False) == ("R", "TT", "TRT") and look.gains(solo=False) == (1.0, 1.0, 1.0, 1.0)
    look.solo, look.lobe_TRT = 'TRT', False
    assert look.lobes() == () and look.gains() == (0.0, 0.0, 0.0, 0.0)


def test_attribute_mappings_drive_strand_parameters(registered):
    """A painted float drives melanin through its range mapping (Cycles' formula per strand), the width
    scale, one lobe's shift scale and the glint; a lobe's own scale multiplies the common one; a mapping
    of a missing attribute warns and changes nothing; the built-in names still work."""
    import numpy as np
    from hair_lookdev.addon import extract, groom
    from hair_lookdev.precompute import principled
    pos, offsets, radius = groom.straight_groom(4)
    obj = groom.make_curves_object("Mapped", pos, offsets, radius, attributes={
        "paint": ('CURVE', np.array([0.0, 5.0, 10.0, 20.0])), "ior": ('CURVE', np.full(4, 1.6)),
        "eccentricity": ('CURVE', np.array([0.0, 0.3, 0.8, 1.0])), "density_back_scale": ('CURVE', np.full(4, -2.0)),
        "width_scale_trt": ('CURVE', np.full(4, 0.5))})
    look = obj.hair_look
    look.melanin_redness = 0.2
    m = look.attribute_maps.add()
    m.attribute, m.target, m.from_min, m.from_max, m.to_min, m.to_max = "paint", 'MELANIN', 0.0, 10.0, 0.1, 0.9
    w = look.attribute_maps.add()
    w.attribute, w.target, w.to_min, w.to_max = "paint", 'WIDTH', 1.0, 3.0
    g = look.attribute_maps.add()
    g.attribute, g.target, g.from_max, g.to_min, g.to_max = "paint", 'GLINT', 10.0, 0.0, 4.0
    tt = look.attribute_maps.add()
    tt.attribute, tt.target, tt.from_max, tt.to_min, tt.to_max = "paint", 'SHIFT_TT', 10.0, 1.0, -1.0
    missing = look.attribute_maps.add()
    missing.attribute, missing.target = "no_such_attribute", 'SHIFT'
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        geom = extract.hair_from_object(obj, bpy.context.evaluated_depsgraph_get())
    assert any("no_such_attribute" in str(c.message) for c in caught)
    first = np.asarray(geom.offsets[:-1])                      # the evaluated curves' first points
    for strand, melanin in zip(first, (0.1, 0.5, 0.9, 0.9)):    # 0 -> 0.1, 5 -> 0.5, 10 and 20 (clamped) -> 0.9
        np.testing.assert_allclose(geom.sigma[strand, :3], principled.melanin_absorption(melanin, 0.2), rtol=1e-5)
    assert np.all(geom.sigma[:, 3] == 1.0)
    np.testing.assert_allclose(geom.width[first, 0], (1.0, 3.0, 3.0, 3.0))  # width: 0 -> 1, >= 1 -> 3
    np.testing.assert_allclose(geom.width[first, 1], (1.0, 3.0, 3.0, 3.0))
    np.testing.assert_allclose(geom.width[first, 2], (0.5, 1.5, 1.5, 1.5))  # times the built-in TRT scale
    np.testing.assert_allclose(geom.shift[first, 1], (1.0, 0.0, -1.0, -1.0))  # TT shift: 1 -> -1, flipped
    np.testing.assert_allclose(geom.shift[:, [0, 2]], 1.0)                # the missing shift attribute: no change
    np.testing.assert_allclose(geom.optics[:, 0], 1.6, rtol=1e-6)         # built-in "ior" name, unmapped
    np.testing.assert_allclose(geom.optics[first, 1], (0.0, 0.5, 0.8, 1.0))  # eccentricity: 0 keeps, clamped >= 0.5
    np.testing.assert_allclose(geom.scatter[first, 0], (0.0, 2.0, 4.0, 4.0))   # glint scale from the paint
    np.testing.assert_allclose(geom.scatter[:, 1:3], 1.0)                 # caustic width, d_f: no change
    np.testing.assert_allclose(geom.scatter[:, 3], 0.0)                   # a negative d_b scale is clamped to 0
