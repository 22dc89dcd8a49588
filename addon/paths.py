"""Where the add-on writes: Blender's per-extension user folder when installed as an extension,
otherwise precompute's default ($HAIR_LOOKDEV_CACHE or ~/.cache/hair_lookdev).  Never the package."""
import os

import bpy

_ROOT_PACKAGE = __package__.rpartition(".")[0]


def user_cache():
    """The cache folder for tables and SRBF fits, or None for precompute's default."""
    try:
        return bpy.utils.extension_path_user(_ROOT_PACKAGE, path="cache", create=True)
    except ValueError:                 # not installed as an extension (tests, python <repo>)
        return None


def user_presets():
    """The folder of the artist's saved look presets."""
    try:
        return bpy.utils.extension_path_user(_ROOT_PACKAGE, path="presets", create=True)
    except ValueError:                 # not an extension: beside precompute's cache
        from ..precompute.cache import cache_dir
        return os.path.join(cache_dir(), "presets")
