"""Blender Curves -> extraction -> GPU render, end to end (background bpy, llvmpipe)."""
import warnings

import bpy
import numpy as np
import pytest

from hair_lookdev.addon import demo, extract, groom
from hair_lookdev.addon.extract import ExtractionWarning
from hair_lookdev.precompute import closed_form
from hair_lookdev.precompute.params import HairParams
from hair_lookdev.precompute.srbf import SRBFLights

LIGHTS = SRBFLights(np.array([[0.6, -0.6, 0.52915026]]), np.array([0.5]), np.array([[2.0, 2.0, 2.0]]))
ORTHO_VIEW = extract.look_at((0.0, -2.0, 0.0), (0.0, 0.0, 0.0))


def ortho(half):
    m = np.eye(4)
    m[0, 0] = m[1, 1] = 1.0 / half
    m[2, 2], m[2, 3] = -0.2, -1.0                       # depth range 0 .. 10
    return m


def vertical_strands(xs, radius):
    """Straight strands hanging along -Z at x = xs, y = 0 (root at z = 0.45)."""
    points = 8
    pos = np.zeros((len(xs), points, 3), np.float32)
    pos[..., 0] = np.asarray(xs)[:, None]
    pos[..., 2] = np.linspace(0.45, -0.45, points)[None]
    offsets = np.arange(len(xs) + 1, dtype=np.int32) * points
    return pos.reshape(-1, 3), offsets, np.full(len(xs) * points, radius, np.float32)


def render_object(renderer, obj, prm, size=64, half=0.5):
    dg = bpy.context.evaluated_depsgraph_get()
    geom = extract.hair_from_object(obj, dg)
    renderer.set_geometry(geom)
    renderer.set_lighting(prm, LIGHTS)
    vp, eye, pf = extract.view_from_matrices(ORTHO_VIEW, ortho(half), size)
    return geom, renderer.render(vp, eye, size, size, pf)


def test_each_strand_renders_with_its_own_parameters(clean_scene, renderer, tabs):
    """Per-curve absorption, shift and width scales (common and per lobe) and IOR, each strand against the
    numpy twin."""
    xs = np.linspace(-0.36, 0.36, 5)
    pos, offsets, radius = vertical_strands(xs, 0.03)
    sigma = np.array([[0.0, 0.0, 0.0], [0.5, 1.0, 2.0], [2.0, 1.0, 0.5], [5.0, 0.2, 0.2], [0.1, 3.0, 8.0]],
                     np.float32)
    shift = np.array([1.0, 0.5, 2.0, 1.0, -1.0], np.float32)
    width = np.array([1.0, 1.5, 0.6, 1.0, 2.0], np.float32)
    ior = np.array([0.0, 1.4, 1.7, 0.0, 1.55], np.float32)
    shift_tt = np.array([1.0, 1.0, 0.5, -1.0, 1.5], np.float32)
    width_trt = np.array([1.0, 0.5, 1.0, 2.0, 0.8], np.float32)
    obj = groom.make_curves_object("Dyed", pos, offsets, radius, attributes={
        "sigma_a": ('CURVE', sigma), "shift_scale": ('CURVE', shift), "width_scale": ('CURVE', width),
        "ior": ('CURVE', ior), "shift_scale_tt": ('CURVE', shift_tt), "width_scale_trt": ('CURVE', width_trt)})
    base = HairParams()
    geom, images = render_object(renderer, obj, base)
    size = 64
    row = size // 2
    cols = np.round((xs + 0.5) * size - 0.5).astype(int)
    u = geom.tangents[offsets[:-1] + 4]
    v = geom.normals[offsets[:-1] + 4]
    wo = np.tile([0.0, -1.0, 0.0], (len(xs), 1))
    for t in ("TT", "TRT", "R"):
        pixel = images[t][row, cols]
        assert np.all(pixel[:, 3] > 0.99), "wide strands cover their pixels"
        for k in range(len(xs)):
            own = {("alpha", "TT"): shift_tt[k], ("beta", "TRT"): width_trt[k]}     # the per-lobe scales
            p = HairParams(sigma_a=tuple(map(float, sigma[k])), eta=float(ior[k]) if ior[k] > 0 else base.eta,
                           **{f"{q}_{lobe}": getattr(base, f"{q}_{lobe}") * float(scale) * float(own.get((q, lobe), 1.0))
                              for q, scale in (("alpha", shift[k]), ("beta", width[k]))
                              for lobe in ("R", "TT", "TRT")})
            ref = closed_form.shade(p, tabs, LIGHTS, u[k:k + 1], v[k:k + 1], wo[k:k + 1], (t,))[t][0]
            np.testing.assert_allclose(pixel[k, :3] / pixel[k, 3], ref, rtol=2e-3, atol=1e-7)
    tt = images["TT"][row, cols, :3]
    assert tt[0, 0] > 5 * tt[3, 0] and tt[4, 2] < tt[2, 2], "absorption differs per strand"


def test_a_groom_without_strand_parameters_uploads_geometry_only(clean_scene, renderer, monkeypatch):
    """No attribute sets a parameter: the vertices carry the 11 geometry floats only (not 27), and the
    frame equals the one drawn from the full vertex with the neutral values."""
    from hair_lookdev.addon.render.geometry import HairGeometry
    geom = extract.hair_geometry(*vertical_strands(np.linspace(-0.3, 0.3, 7), 0.02))
    assert not geom.strand_parameters
    vp, eye, pf = extract.view_from_matrices(ORTHO_VIEW, ortho(0.5), 48)
    renderer.set_lighting(HairParams(), LIGHTS)
    renderer.set_geometry(geom, key="plain")
    assert renderer._grooms["plain"].strands is False
    compact = renderer.render(vp, eye, 48, 48, pf, key="plain")
    monkeypatch.setattr(HairGeometry, "strand_parameters", property(lambda self: True))
    renderer.set_geometry(geom, key="plain")
    assert renderer._grooms["plain"].strands is True
    full = renderer.render(vp, eye, 48, 48, pf, key="plain")
    renderer.drop_geometry("plain")
    assert compact["TT"][..., 3].max() > 0.9
    for t in compact:
        np.testing.assert_allclose(compact[t], full[t], rtol=1e-6, atol=1e-9, err_msg=t)


def test_non_finite_attribute_values_keep_the_looks_value(clean_scene, renderer):
    """NaN or infinite values in a width-scale or absorption attribute (a broken node, a script): a warning
    names the attribute, those points keep the look's value, and the frame stays finite."""
    pos, offsets, radius = vertical_strands([-0.2, 0.0, 0.2, 0.4], 0.03)
    sigma = np.array([[0.5, 1.0, 2.0], [np.nan, 1.0, 1.0], [0.2, 0.2, 0.2], [1.0, np.inf, 1.0]], np.float32)
    obj = groom.make_curves_object("Broken", pos, offsets, radius, attributes={
        "width_scale": ('CURVE', np.array([2.0, np.nan, np.inf, -np.inf], np.float32)), "sigma_a": ('CURVE', sigma)})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        geom, images = render_object(renderer, obj, HairParams())
    said = [str(w.message) for w in caught if issubclass(w.category, ExtractionWarning)]
    assert any("'width_scale'" in m and "24 of 32" in m for m in said), said
    assert any("'sigma_a'" in m and "16 of 32" in m for m in said), said
    first = geom.offsets[:-1]
    np.testing.assert_array_equal(geom.width[first, 0], (2.0, 1.0, 1.0, 1.0))   # NaN, +-inf: the scale 1
    np.testing.assert_array_equal(geom.sigma[first, 3], (1.0, 0.0, 1.0, 0.0))   # the look's absorption
    for t, image in images.items():
        assert np.all(np.isfinite(image)), t


def test_geometry_nodes_hair_is_read_from_the_evaluated_object(clean_scene):
    pos, offsets, radius = vertical_strands([0.0, 0.1], 0.01)
    obj = groom.make_curves_object("GN", pos, offsets, radius)
    ng = bpy.data.node_groups.new("Shift", 'GeometryNodeTree')
    ng.interface.new_socket("Geometry", in_out='INPUT', socket_type='NodeSocketGeometry')
    ng.interface.new_socket("Geometry", in_out='OUTPUT', socket_type='NodeSocketGeometry')
    gin, gout = ng.nodes.new('NodeGroupInput'), ng.nodes.new('NodeGroupOutput')
    move = ng.nodes.new('GeometryNodeTransform')
    move.inputs["Translation"].default_value = (0.0, 0.0, 1.0)
    ng.links.new(gin.outputs[0], move.inputs[0])
    ng.links.new(move.outputs[0], gout.inputs[0])
    obj.modifiers.new("Shift", 'NODES').node_group = ng
    geom = extract.hair_from_object(obj, bpy.context.evaluated_depsgraph_get(), max_resolution=1)
    np.testing.assert_allclose(geom.positions[:, 2], pos[:, 2] + 1.0, atol=1e-6)


@pytest.mark.parametrize("case", ["empty", "one_point", "zero_length", "nan"])
def test_degenerate_hair_is_skipped_with_a_warning(clean_scene, renderer, case):
    good, offsets, radius = vertical_strands([0.0], 0.02)
    if case == "empty":
        pos, off = np.zeros((0, 3), np.float32), np.zeros(1, np.int32)
    elif case == "one_point":
        pos, off = np.concatenate([good, [[0.2, 0.0, 0.0]]]), np.append(offsets, len(good) + 1)
    elif case == "zero_length":
        pos = np.concatenate([good, np.full((4, 3), 0.3, np.float32)])
        off = np.append(offsets, len(good) + 4)
    else:
        bad = good.copy()
        bad[3, 1] = np.nan
        pos, off = np.concatenate([good, bad]), np.append(offsets, 2 * len(good))
    rad = np.full(len(pos), 0.02, np.float32)
    obj = groom.make_curves_object("Degenerate", pos, off, rad)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        geom, images = render_object(renderer, obj, HairParams())
    assert any(issubclass(w.category, ExtractionWarning) for w in caught)
    assert geom.n_curves == (0 if case == "empty" else 1)
    for img in images.values():
        assert np.all(np.isfinite(img)) and np.all(img >= 0.0)
    assert (images["R"][..., 3] > 0).any() == (case != "empty")


def test_parameter_edit_only_updates_the_uniform_buffer(clean_scene, renderer):
    pos, offsets, radius = groom.straight_groom(200)
    obj = groom.make_curves_object("Swatch", pos, offsets, radius)
    render_object(renderer, obj, HairParams())
    before = dict(vars(renderer.counters))
    vp, eye, pf = extract.view_from_matrices(ORTHO_VIEW, ortho(0.5), 32)
    for sigma in ((0.1, 0.2, 0.3), (2.0, 2.0, 2.0), (0.0, 0.0, 0.0)):
        renderer.set_lighting(HairParams(sigma_a=sigma, beta_R=0.1), LIGHTS)
        renderer.render(vp, eye, 32, 32, pf)
    after = vars(renderer.counters)
    assert after["uniform_updates"] == before["uniform_updates"] + 3
    assert after["frames"] == before["frames"] + 3
    for k in ("batch_builds", "table_uploads", "shader_compiles"):
        assert after[k] == before[k], f"a parameter edit changed {k}"


def test_camera_matrices_from_a_blender_camera(clean_scene):
    cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    clean_scene.collection.objects.link(cam)
    cam.location = (0.0, -3.0, 0.0)
    cam.rotation_euler = (np.pi / 2, 0.0, 0.0)
    bpy.context.view_layer.update()
    vp, eye, pf = extract.camera_view(cam, 64, 64)
    np.testing.assert_allclose(eye[:3], (0.0, -3.0, 0.0), atol=1e-6)
    centre = vp @ np.array([0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(centre[:2] / centre[3], (0.0, 0.0), atol=1e-6)
    assert pf > 0


def test_environment_from_world_with_mapping_and_strength(clean_scene):
    import support
    from hair_lookdev.precompute import envmap
    world = bpy.data.worlds.new("W")
    world.use_nodes = True
    nodes, links = world.node_tree.nodes, world.node_tree.links
    tex = nodes.new('ShaderNodeTexEnvironment')
    tex.image = bpy.data.images.load(support.hdri_path("city"))
    mapping = nodes.new('ShaderNodeMapping')
    mapping.inputs["Rotation"].default_value = (0.0, 0.0, np.pi / 2)
    links.new(nodes.new('ShaderNodeTexCoord').outputs["Generated"], mapping.inputs["Vector"])
    links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
    links.new(tex.outputs["Color"], nodes["Background"].inputs["Color"])
    nodes["Background"].inputs["Strength"].default_value = 2.5
    clean_scene.world = world
    env, rotation, strength = extract.environment_from_world(world)
    assert strength == pytest.approx(2.5)
    np.testing.assert_allclose(rotation, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-6)
    reference = envmap.EnvMap.from_file(support.hdri_path("city"))
    np.testing.assert_allclose(env.radiance, reference.radiance, rtol=2e-3, atol=1e-3)   # bpy vs OpenEXR reader


def test_an_hdr_environment_file_loads_through_blender(clean_scene, tmp_path):
    """A Radiance .hdr map (Blender reads it; the OpenEXR reader does not) loads through Blender's image
    loader and matches the EXR it was saved from (RGBE keeps 8 bits of mantissa per texel's brightest
    channel); an 8-bit PNG is refused as display-referred."""
    import support
    from hair_lookdev.precompute import envmap
    hdr, png = str(tmp_path / "city.hdr"), str(tmp_path / "city.png")
    clean_scene.render.image_settings.file_format = 'HDR'
    bpy.data.images.load(support.hdri_path("city")).save_render(hdr, scene=clean_scene)
    byte = bpy.data.images.new("Byte", 64, 32)
    byte.filepath_raw, byte.file_format = png, 'PNG'
    byte.save()
    with open(hdr, "rb") as f:
        assert f.read(10) == b"#?RADIANCE"
    env = extract.environment_file(hdr)
    reference = envmap.EnvMap.from_file(support.hdri_path("city")).radiance
    shared = 1e-2 * reference.max(axis=-1, keepdims=True) + 1e-3     # RGBE: one exponent for the three channels
    assert np.all(np.abs(env.radiance - reference) <= shared)
    with pytest.raises(envmap.EnvMapError, match="8-bit"):
        extract.environment_file(png)
    with pytest.raises(envmap.EnvMapError, match="does not exist"):
        extract.environment_file(str(tmp_path / "missing.hdr"))


def test_a_world_without_light_is_a_clear_error(clean_scene):
    """No World Output, or a black Background: errors that say what to connect (the bake is not a
    silent black frame)."""
    world = bpy.data.worlds.new("Dark")
    world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
    with pytest.raises(ValueError, match="black"):
        extract.environment_from_world(world)
    world.node_tree.nodes.remove(world.node_tree.nodes["World Output"])
    with pytest.raises(ValueError, match="no World Output"):
        extract.environment_from_world(world)


def test_an_attribute_of_the_wrong_type_is_ignored_with_a_warning(clean_scene):
    pos, offsets, radius = vertical_strands([0.0, 0.2], 0.01)
    obj = groom.make_curves_object("Typed", pos, offsets, radius)
    obj.data.attributes.new("ior", 'INT', 'CURVE')
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        geom = extract.hair_from_object(obj, bpy.context.evaluated_depsgraph_get())
    assert any("'ior'" in str(w.message) and issubclass(w.category, ExtractionWarning) for w in caught)
    np.testing.assert_array_equal(geom.optics[:, 0], 0.0)      # the global IOR stays in force


def test_ten_million_points_are_refused_before_anything_is_read(clean_scene):
    """The GPU-memory estimate (two ribbon vertices per point, six indices per segment) is checked before
    the groom is read: 10M control points, 37M as drawn (4 a segment), is a clear refusal naming the
    size, the budget and the fix."""
    from hair_lookdev.addon.render.geometry import GEOMETRY_BUDGET, GeometryTooLarge, geometry_bytes
    n_curves, points = 1_000_000, 10
    cv = bpy.data.hair_curves.new("Huge")
    cv.add_curves([points] * n_curves)
    obj = bpy.data.objects.new("Huge", cv)
    clean_scene.collection.objects.link(obj)
    assert geometry_bytes(n_curves * points, n_curves) > GEOMETRY_BUDGET
    with pytest.raises(GeometryTooLarge, match=r"draws 37,000,000 points .* GiB budget .* fewer strands") as info:
        extract.hair_from_object(obj, bpy.context.evaluated_depsgraph_get())
    print(info.value)
    small = groom.make_curves_object("Small", *vertical_strands([0.0], 0.01))
    assert extract.hair_from_object(small, bpy.context.evaluated_depsgraph_get()).n_curves == 1


def test_a_non_finite_radius_is_drawn_at_hair_width_with_a_warning_a_zero_one_as_it_is(clean_scene):
    """Zero is a tapered tip (drawn as thin as it is, silently); NaN or negative is a broken attribute
    (drawn at a hair's width, with a warning).  Control polylines, so points are control points."""
    pos, offsets, radius = vertical_strands([0.0, 0.2], 0.01)
    radius[:8] = 0.0
    radius[9], radius[12] = np.nan, -1.0
    obj = groom.make_curves_object("Bald", pos, offsets, radius)
    with pytest.warns(ExtractionWarning, match="2 of 16 points have a negative or non-finite radius"):
        geom = extract.hair_from_object(obj, bpy.context.evaluated_depsgraph_get(), max_resolution=1)
    bad = np.r_[9, 12]
    assert geom.n_curves == 2 and np.all(geom.radius[bad] == np.float32(extract.DEFAULT_RADIUS))
    assert np.all(geom.radius[:8] == 0.0)
    assert np.all(np.delete(geom.radius, np.r_[0:8, bad]) == np.float32(0.01))


def test_round_fibres_run_the_variant_without_eccentricity(clean_scene, renderer):
    """No elliptical strand in the frame (a = 1, no per-strand eccentricity): the shading variant has no
    eta*(phi_h) code; an eccentric look or one eccentric strand switches it on."""
    from hair_lookdev.addon.render.contract import ECCENTRIC_BIT
    pos, offsets, radius = groom.straight_groom(50)
    round_fibres = extract.hair_geometry(pos, offsets, radius * 20)
    vp, eye, pf = extract.view_from_matrices(ORTHO_VIEW, ortho(0.5), 16)
    for ecc, per_strand, expected in ((1.0, None, 0), (0.85, None, ECCENTRIC_BIT), (1.0, 0.7, ECCENTRIC_BIT)):
        geom = round_fibres
        if per_strand is not None:
            geom.optics[::16, 1] = per_strand
        renderer.set_geometry(geom, key="ecc")
        renderer.set_lighting(HairParams(ecc=ecc), LIGHTS, multiple=False, shadows=False)
        renderer.render(vp, eye, 16, 16, pf, key="ecc")
        assert renderer.last_flags & ECCENTRIC_BIT == expected, (ecc, per_strand)
    renderer.drop_geometry("ecc")


def test_thin_far_hair_draws_every_kth_strand_only_far_away(clean_scene, renderer):
    """Thin Far Hair: at the demo distance every strand is drawn; at 3x it, where many strands share a
    pixel, every 4th strand counts four times: alpha and mean colour stay within a few percent of all
    strands (beauty over hair pixels)."""
    from hair_lookdev.addon.render.composite import beauty
    pos, offsets, radius = groom.head_groom(6000, points=8)
    renderer.set_geometry(extract.hair_geometry(pos, offsets, radius), key="far")
    renderer.set_lighting(HairParams(sigma_a=(0.15, 0.25, 0.45)), LIGHTS, multiple=False, shadows=False)
    images = {}
    for distance in (1.0, 3.0):
        view = demo.camera_view(64, distance)
        for thin in (False, True):
            renderer.thin_far_hair = thin
            images[distance, thin] = beauty(renderer.render(view[0], view[1], 64, 64, view[2], key="far"))
            images[distance, thin, "stride"] = renderer.last_stride
    renderer.thin_far_hair = False
    assert images[1.0, True, "stride"] == 1 and images[3.0, False, "stride"] == 1
    assert images[3.0, True, "stride"] == 4
    full, thin = images[3.0, False], images[3.0, True]
    mask = full[..., 3] > 0.05
    np.testing.assert_allclose(thin[mask, 3].mean(), full[mask, 3].mean(), rtol=0.05)
    np.testing.assert_allclose(thin[mask, :3].mean(axis=0), full[mask, :3].mean(axis=0), rtol=0.1)
    renderer.drop_geometry("far")


@pytest.mark.parametrize("inherited", ["cull front", "cull back", "no alpha writes", "scissor"])
def test_state_left_by_the_caller_does_not_change_the_frame(clean_scene, renderer, inherited):
    """Fixed-function state set before a render (by Blender's viewport, another add-on or a render engine)
    does not leak into the passes: inherited front-face culling or an alpha write mask used to give an
    empty frame, back-face culling a different one."""
    import gpu
    pos, offsets, radius = groom.head_groom(800, points=8)
    renderer.set_geometry(extract.hair_geometry(pos, offsets, radius), key="state")
    renderer.set_lighting(HairParams(), LIGHTS, multiple=True, shadows=True)
    view = extract.view_from_matrices(extract.look_at((0.0, -0.9, 0.0), (0.0, 0.0, -0.05)),
                                      extract.perspective(0.7, 1.0, 0.05, 10.0), 32)
    clean = renderer.render(*view[:2], 32, 32, view[2], key="state")
    setup = {"cull front": lambda: gpu.state.face_culling_set('FRONT'),
             "cull back": lambda: gpu.state.face_culling_set('BACK'),
             "no alpha writes": lambda: gpu.state.color_mask_set(True, True, True, False),
             "scissor": lambda: (gpu.state.scissor_set(0, 0, 4, 4), gpu.state.scissor_test_set(True))}
    renderer.drop_geometry("state")                    # the opacity maps are rebuilt under the state too
    renderer.set_geometry(extract.hair_geometry(pos, offsets, radius), key="state")
    setup[inherited]()
    try:
        again = renderer.render(*view[:2], 32, 32, view[2], key="state")
    finally:
        gpu.state.face_culling_set('NONE')
        gpu.state.color_mask_set(True, True, True, True)
        gpu.state.scissor_test_set(False)
    for t in clean:
        np.testing.assert_array_equal(again[t], clean[t], err_msg=t)
    renderer.drop_geometry("state")


def test_a_renderer_freed_with_its_shader_bound_does_not_blank_the_next(tabs, gpu_context):
    """Blender skips binding a shader whose address equals the context's (dangling) pointer to a freed,
    still bound one: a new renderer's pass then ran the freed program.  Without parking the context on a
    built-in shader this left 4 of 12 frames empty; now none."""
    import gc
    from hair_lookdev.addon.render.renderer import HairRenderer
    pos, offsets, radius = groom.straight_groom(100)
    geom = extract.hair_geometry(pos, offsets, radius * 20)
    lights = SRBFLights(np.array([[0.0, -0.6, 0.8]]), np.array([0.4]), np.ones((1, 3)))
    view = extract.view_from_matrices(extract.look_at((0.0, -0.6, 0.0), (0.0, 0.0, 0.0)),
                                      extract.perspective(np.radians(30.0), 1.0, 0.1, 10.0), 32)
    empty = 0
    for _ in range(10):
        old = HairRenderer(tabs)
        old.set_geometry(geom)
        old.set_lighting(HairParams(), lights, multiple=False, shadows=False)
        old.render(view[0], view[1], 32, 32, view[2])
        old._geometry_passes.gbuffer[False].bind()          # what an interrupted frame or another caller leaves
        del old
        gc.collect()
        new = HairRenderer(tabs)
        new.set_geometry(geom)
        new.set_lighting(HairParams(), lights, multiple=False, shadows=False)
        empty += new.render(view[0], view[1], 32, 32, view[2])["TT"][..., 3].max() <= 0.0
        del new
    assert empty == 0, f"{empty} of 10 frames empty"
