"""The Blender layer of hair_lookdev: registration of its settings, panel and viewport overlay.

``register()`` touches no ``bpy.data`` (PLATFORM.md §1.3); everything that needs scene data is
deferred to the first draw or operator call.
"""
from . import properties, ui, viewport

_CLASSES = properties.CLASSES + ui.CLASSES


def register():
    import bpy
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    properties.register()
    viewport.register()


def unregister():
    import bpy
    viewport.unregister()
    properties.unregister()
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
