"""Curves drawn as Blender evaluates them (docs/hair_geometry.md): our Catmull-Rom and Bezier evaluation
against the evaluated points Blender's geometry nodes give (Curve to Points, Evaluated mode), positions
and radius; the extraction uploads them; tapered tips of zero radius are drawn without a warning."""
import warnings

import bpy
import numpy as np
import pytest

from hair_lookdev.addon import extract, groom
from hair_lookdev.precompute import curves

SIZES = (2, 3, 5, 12)
RESOLUTIONS = (3, 5, 12, 7)


def random_curves(kind, rng):
    """A Curves object of SIZES points, RESOLUTIONS per curve, random positions, radius and handles."""
    cv = bpy.data.hair_curves.new("Random")
    cv.add_curves(list(SIZES))
    n = sum(SIZES)
    pos = rng.normal(size=(n, 3)).astype(np.float32)
    cv.position_data.foreach_set("vector", pos.ravel())
    radius = rng.uniform(0.01, 0.1, n).astype(np.float32)
    cv.attributes.new("radius", 'FLOAT', 'POINT').data.foreach_set("value", radius)
    cv.attributes.new("resolution", 'INT', 'CURVE').data.foreach_set("value", np.array(RESOLUTIONS, np.int32))
    handles = None
    if kind == 'BEZIER':
        cv.set_types(type='BEZIER')
        handles = tuple((pos + 0.3 * rng.normal(size=pos.shape)).astype(np.float32) for _ in range(2))
        for name, h in zip(("handle_left", "handle_right"), handles):
            if name not in cv.attributes:
                cv.attributes.new(name, 'FLOAT_VECTOR', 'POINT')
            cv.attributes[name].data.foreach_set("vector", h.ravel())
    obj = bpy.data.objects.new("Random", cv)
    bpy.context.scene.collection.objects.link(obj)
    return obj, pos, radius, handles


def blender_evaluated_points(obj):
    """(positions (E, 3), radius (E,)) of Blender's own evaluated points of a Curves object."""
    tree = bpy.data.node_groups.new("Evaluated", 'GeometryNodeTree')
    tree.interface.new_socket("Geometry", in_out='OUTPUT', socket_type='NodeSocketGeometry')
    nodes, links = tree.nodes, tree.links
    info = nodes.new('GeometryNodeObjectInfo')
    info.inputs["Object"].default_value = obj
    points = nodes.new('GeometryNodeCurveToPoints')
    points.mode = 'EVALUATED'
    store = nodes.new('GeometryNodeStoreNamedAttribute')     # the points' radius survives as a mesh attribute
    store.data_type, store.domain = 'FLOAT', 'POINT'
    store.inputs["Name"].default_value = "evaluated_radius"
    named = nodes.new('GeometryNodeInputNamedAttribute')
    named.data_type = 'FLOAT'
    named.inputs["Name"].default_value = "radius"
    to_vertices = nodes.new('GeometryNodePointsToVertices')
    links.new(info.outputs["Geometry"], points.inputs["Curve"])
    links.new(points.outputs["Points"], store.inputs["Geometry"])
    links.new(named.outputs["Attribute"], store.inputs["Value"])
    links.new(store.outputs["Geometry"], to_vertices.inputs["Points"])
    links.new(to_vertices.outputs["Mesh"], nodes.new('NodeGroupOutput').inputs[0])
    holder = bpy.data.objects.new("Holder", bpy.data.meshes.new("Holder"))
    bpy.context.scene.collection.objects.link(holder)
    holder.modifiers.new("Evaluate", 'NODES').node_group = tree
    mesh = holder.evaluated_get(bpy.context.evaluated_depsgraph_get()).to_mesh()
    pos = np.empty(len(mesh.vertices) * 3, np.float32)
    mesh.vertices.foreach_get("co", pos)
    radius = np.empty(len(mesh.vertices), np.float32)
    mesh.attributes["evaluated_radius"].data.foreach_get("value", radius)
    return pos.reshape(-1, 3), radius


@pytest.mark.parametrize("kind", ['CATMULL_ROM', 'BEZIER'])
def test_curves_evaluate_as_blender_evaluates_them(clean_scene, kind):
    obj, pos, radius, handles = random_curves(kind, np.random.default_rng(3))
    offsets = np.concatenate([[0], np.cumsum(SIZES)])
    kinds = np.full(len(SIZES), curves.BEZIER if kind == 'BEZIER' else curves.CATMULL_ROM)
    new_offsets, (ours, our_radius) = curves.evaluate(offsets, kinds, RESOLUTIONS, [pos, radius[:, None]], handles)
    theirs, their_radius = blender_evaluated_points(obj)
    assert new_offsets[-1] == len(theirs) == sum((n - 1) * r + 1 for n, r in zip(SIZES, RESOLUTIONS))
    np.testing.assert_allclose(ours, theirs, atol=2e-6)
    np.testing.assert_allclose(our_radius[:, 0], their_radius, atol=1e-7)
    geometry = extract.hair_from_object(obj, bpy.context.evaluated_depsgraph_get(), max_resolution=None)
    np.testing.assert_allclose(geometry.positions, theirs, atol=2e-6)
    np.testing.assert_array_equal(geometry.offsets, new_offsets)
    capped = extract.hair_from_object(obj, bpy.context.evaluated_depsgraph_get(), max_resolution=2)
    assert len(capped.positions) == sum((n - 1) * min(r, 2) + 1 for n, r in zip(SIZES, RESOLUTIONS))


def test_poly_curves_keep_their_points(clean_scene):
    offsets = np.array([0, 4, 9])
    pos = np.random.default_rng(1).normal(size=(9, 3))
    new_offsets, (out,) = curves.evaluate(offsets, [curves.POLY, curves.NURBS], [12, 12], [pos])
    np.testing.assert_array_equal(new_offsets, offsets)
    np.testing.assert_allclose(out, pos, atol=1e-6)


def test_tapered_tips_of_zero_radius_draw_without_a_warning(clean_scene):
    """Quick Fur tapers strands to a radius of 0 at the tip: that is hair, not an error."""
    pos = np.array([[0, 0, 0], [0, 0, 0.1], [0, 0, 0.2]] * 2, np.float32) + np.repeat([[0, 0, 0], [0.01, 0, 0]], 3, 0)
    obj = groom.make_curves_object("Tapered", pos, np.array([0, 3, 6]), np.array([4e-5, 2e-5, 0.0] * 2))
    with warnings.catch_warnings():
        warnings.simplefilter("error", extract.ExtractionWarning)
        geometry = extract.hair_from_object(obj, bpy.context.evaluated_depsgraph_get())
    assert geometry.radius.min() == 0.0 and geometry.radius.max() == pytest.approx(4e-5)
