"""Load the repository root as the package ``hair_lookdev``, exactly as Blender loads the extension.

No bpy here: tests under tests/core never import it.  Blender tests live under tests/blender.
"""
import importlib.util
import os
import sys
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = "hair_lookdev"

# Before any `import bpy` (tests/blender): keep Blender's user files out of the real home.
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="hl_user_"))
os.environ.setdefault("MESA_SHADER_CACHE_DIR", os.path.join(ROOT, ".cache", "mesa"))
# Table and fit caches of the test run go to a private folder, not the user's cache.
os.environ.setdefault("HAIR_LOOKDEV_CACHE", tempfile.mkdtemp(prefix="hl_cache_"))


def _load_package():
    if PACKAGE in sys.modules:
        return sys.modules[PACKAGE]
    spec = importlib.util.spec_from_file_location(
        PACKAGE, os.path.join(ROOT, "__init__.py"), submodule_search_locations=[ROOT])
    module = importlib.util.module_from_spec(spec)
    sys.modules[PACKAGE] = module
    spec.loader.exec_module(module)
    return module


_load_package()

