"""The GPU renderer (bpy-free: Blender's gpu module and precompute; docs/README.md, Data flow): the
groom type, the deferred passes, the opacity maps and the GPU helpers.  The bpy layer builds it through
``addon/render_setup.py``."""
