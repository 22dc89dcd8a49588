"""bpy-free numerical core of hair_lookdev: Gaussians, Marschner model, SRBF lighting, tables.

Never imports bpy, so it runs (and is tested) without Blender.
"""
