"""The bpy layer's side of the renderer (``addon/render``, which never imports bpy): the GPU context in
background mode (one tiny Workbench render, docs/platform.md §2.1) and the tables from the extension's
user folder, both needed before a ``HairRenderer`` is built (``new_renderer``)."""
import bpy

from ..precompute import tables
from .paths import user_cache
from .render.renderer import HairRenderer


def ensure_gpu_context() -> None:
    """Create the GPU context in background mode (a no-op where one exists)."""
    import gpu
    try:
        gpu.types.Buffer('FLOAT', 1)
        return
    except SystemError:
        pass
    scene = bpy.data.scenes.new("_hair_lookdev_gpu_init")
    camera = bpy.data.objects.new("_hair_lookdev_gpu_init", bpy.data.cameras.new("_hair_lookdev_gpu_init"))
    try:
        scene.collection.objects.link(camera)
        scene.camera = camera
        scene.render.engine = 'BLENDER_WORKBENCH'
        scene.render.resolution_x = scene.render.resolution_y = 8
        scene.render.resolution_percentage = 100
        with bpy.context.temp_override(scene=scene):
            bpy.ops.render.render(scene=scene.name)
    finally:
        cam_data = camera.data
        bpy.data.objects.remove(camera)
        bpy.data.cameras.remove(cam_data)
        bpy.data.scenes.remove(scene)


def new_renderer(tabs=None, **options) -> HairRenderer:
    """A renderer in a GPU context over ``tabs`` (None: baked once into the user's cache)."""
    ensure_gpu_context()
    return HairRenderer(tabs if tabs is not None else tables.load_or_bake(user_cache())[0], **options)
