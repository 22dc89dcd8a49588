"""Operators of the look-dev panel."""
import bpy

from . import viewport


class HAIRLOOK_OT_refit(bpy.types.Operator):
    """Fit the SRBF lights to the hair object's environment again and redraw"""
    bl_idname = "hair_look.refit"
    bl_label = "Bake / Refit"
    bl_options = {'REGISTER'}

    @classmethod
    def poll(cls, context):
        return context.object is not None and context.object.type == 'CURVES'

    def execute(self, context):
        obj = context.object
        wm = context.window_manager
        wm.progress_begin(0, 1)
        try:
            viewport.STATE.lights.pop(obj.name, None)
            _, report = viewport.lights_for(obj, context.scene)
        except (ValueError, OSError) as e:
            self.report({'ERROR'}, str(e).splitlines()[0])
            return {'CANCELLED'}
        finally:
            wm.progress_end()
        self.report({'INFO'}, f"{report.n_lights} SRBF lights, relative L2 {report.rel_l2:.3f} "
                              f"({'cache hit' if report.cache_hit else 'fitted'} in {report.seconds:.2f} s)")
        for area in context.screen.areas if context.screen else ():
            if area.type == 'VIEW_3D':
                area.tag_redraw()
        return {'FINISHED'}


CLASSES = (HAIRLOOK_OT_refit,)
