"""Load the repository root as the package ``hair_lookdev``, exactly as Blender loads the extension.

No bpy here: tests under tests/core never import it.  Blender tests live under tests/blender.
"""
import os
import runpy
import tempfile

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PACKAGE = "hair_lookdev"

# Before any `import bpy` (tests/blender): keep Blender's user files out of the real home.
os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="hl_user_"))
os.environ.setdefault("MESA_SHADER_CACHE_DIR", os.path.join(ROOT, ".cache", "mesa"))
try:
    os.makedirs(os.environ["MESA_SHADER_CACHE_DIR"], exist_ok=True)
except OSError:                          # a read-only checkout: Mesa then runs without its cache
    pass
# Table and fit caches of the test run go to a private folder, not the user's cache.
os.environ.setdefault("HAIR_LOOKDEV_CACHE", tempfile.mkdtemp(prefix="hl_cache_"))


def load_package(name="hair_lookdev"):
    """The repository root as package ``name``, through the loader in the root ``__main__.py``."""
    return runpy.run_path(os.path.join(ROOT, "__main__.py"))["load_package"](name)


load_package(PACKAGE)

