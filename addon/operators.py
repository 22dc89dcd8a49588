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


class HAIRLOOK_OT_export_cycles(bpy.types.Operator):
    """Build a Cycles material (Principled Hair BSDF) from the look and add it to the object"""
    bl_idname = "hair_look.export_cycles"
    bl_label = "Export to Cycles"
    bl_options = {'REGISTER', 'UNDO'}

    poll = HAIRLOOK_OT_refit.poll

    def execute(self, context):
        from . import cycles
        mat = cycles.export_material(context.object, context.object.hair_look)
        self.report({'INFO'}, f"material {mat.name!r} added")
        return {'FINISHED'}


class HAIRLOOK_OT_import_cycles(bpy.types.Operator):
    """Read the object's Principled Hair BSDF material into the look settings"""
    bl_idname = "hair_look.import_cycles"
    bl_label = "Import from Cycles"
    bl_options = {'REGISTER', 'UNDO'}

    poll = HAIRLOOK_OT_refit.poll

    def execute(self, context):
        from . import cycles
        obj = context.object
        try:
            cycles.import_material(obj.active_material, obj.hair_look)
        except ValueError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        return {'FINISHED'}


class HAIRLOOK_OT_preset_apply(bpy.types.Operator):
    """Apply a bundled look preset"""
    bl_idname = "hair_look.preset_apply"
    bl_label = "Apply Preset"
    bl_options = {'REGISTER', 'UNDO'}
    name: bpy.props.StringProperty()

    poll = HAIRLOOK_OT_refit.poll

    def execute(self, context):
        from . import presets
        path = presets.library().get(self.name)
        try:
            if path is None:
                raise presets.PresetError(f"no bundled preset named {self.name!r}")
            presets.apply(context.object.hair_look, presets.load(path))
        except presets.PresetError as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        return {'FINISHED'}


class _PresetFile:
    """A JSON preset file chosen in the file browser."""
    filepath: bpy.props.StringProperty(subtype='FILE_PATH')
    filter_glob: bpy.props.StringProperty(default="*.json", options={'HIDDEN'})

    poll = HAIRLOOK_OT_refit.poll

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}

    def execute(self, context):
        from . import presets
        try:
            self.transfer(presets, context.object)
        except (presets.PresetError, OSError) as e:
            self.report({'ERROR'}, str(e))
            return {'CANCELLED'}
        return {'FINISHED'}


class HAIRLOOK_OT_preset_import(_PresetFile, bpy.types.Operator):
    """Apply a look preset from a JSON file"""
    bl_idname = "hair_look.preset_import"
    bl_label = "Import Preset"
    bl_options = {'REGISTER', 'UNDO'}

    def transfer(self, presets, obj):
        presets.apply(obj.hair_look, presets.load(self.filepath))


class HAIRLOOK_OT_preset_export(_PresetFile, bpy.types.Operator):
    """Save the look settings as a JSON preset"""
    bl_idname = "hair_look.preset_export"
    bl_label = "Export Preset"

    def transfer(self, presets, obj):
        presets.save(obj.hair_look, self.filepath, obj.name)


class HAIRLOOK_MT_presets(bpy.types.Menu):
    bl_label = "Look Presets"

    def draw(self, context):
        from . import presets
        for name in presets.library():
            self.layout.operator("hair_look.preset_apply", text=name.title()).name = name
        self.layout.separator()
        self.layout.operator("hair_look.preset_import", icon='IMPORT')
        self.layout.operator("hair_look.preset_export", icon='EXPORT')


CLASSES = (HAIRLOOK_OT_refit, HAIRLOOK_OT_export_cycles, HAIRLOOK_OT_import_cycles, HAIRLOOK_OT_preset_apply,
           HAIRLOOK_OT_preset_import, HAIRLOOK_OT_preset_export, HAIRLOOK_MT_presets)
