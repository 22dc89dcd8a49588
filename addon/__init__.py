"""The Blender layer of hair_lookdev: registration of its classes, handlers and CLI command.

``register()`` touches no ``bpy.data`` (PLATFORM.md §1.3); everything that needs scene data is
deferred to the first draw or operator call.
"""

_CLASSES = ()


def register():
    import bpy
    for cls in _CLASSES:
        bpy.utils.register_class(cls)


def unregister():
    import bpy
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
