"""hair_lookdev: real-time Marschner hair shading under environment lighting (Blender extension).

The extension entry point only registers the Blender layer in ``addon``; the numerical core in
``precompute`` is imported without bpy.
"""


def register():
    from . import addon
    addon.register()


def unregister():
    from . import addon
    addon.unregister()
