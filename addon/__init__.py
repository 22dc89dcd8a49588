"""The Blender layer of hair_lookdev: registration of its settings and panel.

``register()`` touches no ``bpy.data`` (PLATFORM.md §1.3); everything that needs scene data is
deferred to the first draw or operator call.
"""
from . import properties, ui

_CLASSES = properties.CLASSES + ui.CLASSES


def register():
    import bpy
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    properties.register()


def unregister():
    import bpy
    properties.unregister()
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
