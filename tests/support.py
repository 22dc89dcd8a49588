"""Helpers shared by the tests (importable as ``support``; pytest.ini puts tests/ on sys.path)."""
import importlib.util
import os

HDRI_NAMES = ("city", "courtyard", "forest", "interior", "night", "studio", "sunrise", "sunset")


def bundled_hdri_dir():
    """Blender's CC0 studio-light HDRIs, found in the bpy wheel without importing bpy."""
    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        raise FileNotFoundError("bpy is not installed: run the README's test command")
    base = os.path.dirname(spec.origin)
    for name in sorted(os.listdir(base)):
        path = os.path.join(base, name, "datafiles", "studiolights", "world")
        if os.path.isdir(path):
            return path
    raise FileNotFoundError("bundled HDRIs not found inside the bpy wheel")


def hdri_path(name):
    return os.path.join(bundled_hdri_dir(), name + ".exr")


def groom_like_frames(n=48, seed=3):
    """Hair frames (u, v, wo) as in a groom: strands hanging within 50 degrees of -Z, views near the horizon."""
    import numpy as np
    rng = np.random.default_rng(seed)
    tilt, az = rng.uniform(0.0, np.radians(50.0), n), rng.uniform(0.0, 2 * np.pi, n)
    u = np.stack([np.sin(tilt) * np.cos(az), np.sin(tilt) * np.sin(az), -np.cos(tilt)], -1)
    el, vaz = rng.uniform(-0.35, 0.35, n), rng.uniform(0.0, 2 * np.pi, n)
    wo = np.stack([np.cos(el) * np.cos(vaz), np.cos(el) * np.sin(vaz), np.sin(el)], -1)
    v = np.cross(u, rng.normal(size=(n, 3)))
    return u, v / np.linalg.norm(v, axis=-1, keepdims=True), wo


def world_with_hdri(name):
    """A Blender world lit by one of the bundled HDRIs through an Environment Texture."""
    import bpy
    world = bpy.data.worlds.new("World")
    world.use_nodes = True
    tex = world.node_tree.nodes.new('ShaderNodeTexEnvironment')
    tex.image = bpy.data.images.load(hdri_path(name))
    world.node_tree.links.new(tex.outputs["Color"], world.node_tree.nodes["Background"].inputs["Color"])
    return world
