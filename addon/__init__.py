"""The Blender layer of hair_lookdev: registration of its settings, panel, viewport overlay and CLI command.

``register()`` touches no ``bpy.data`` (docs/platform.md §1.3); everything that needs scene data is
deferred to the first draw or operator call.
"""
from . import cli, operators, properties, ui, viewport

_CLASSES = properties.CLASSES + operators.CLASSES + ui.CLASSES


def register():
    import bpy
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    properties.register()
    viewport.register()
    cli.register()


def unregister():
    import bpy
    cli.unregister()
    viewport.unregister()
    properties.unregister()
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
