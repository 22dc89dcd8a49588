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
