"""Operators of the look-dev panel."""
import bpy

from . import cycles, presets, viewport


class _OnHairObject:
    """Runs on the active hair object; a ValueError or OSError becomes an error report and cancels."""

    @classmethod
    def poll(cls, context):
        return context.object is not None and context.object.type == 'CURVES'

    def execute(self, context):
        try:
            self.run(context, context.object)
        except (ValueError, OSError) as e:
            self.report({'ERROR'}, str(e).splitlines()[0])
            return {'CANCELLED'}
        return {'FINISHED'}


class HAIRLOOK_OT_refit(_OnHairObject, bpy.types.Operator):
    """Fit the SRBF lights to the hair object's environment again and redraw"""
    bl_idname = "hair_look.refit"
    bl_label = "Bake / Refit"
    bl_options = {'REGISTER'}

    def run(self, context, obj):
        wm = context.window_manager
        wm.progress_begin(0, 1)
        try:
            viewport.STATE.lights.pop(obj.name, None)
            _, report = viewport.lights_for(obj, context.scene)
        finally:
            wm.progress_end()
        self.report({'INFO'}, f"{report.n_lights} SRBF lights, relative L2 {report.rel_l2:.3f} "
                              f"({'cache hit' if report.cache_hit else 'fitted'} in {report.seconds:.2f} s)")
        for area in context.screen.areas if context.screen else ():
            if area.type == 'VIEW_3D':
                area.tag_redraw()


class HAIRLOOK_OT_export_cycles(_OnHairObject, bpy.types.Operator):
    """Build a Cycles material (Principled Hair BSDF) from the look and add it to the object"""
    bl_idname = "hair_look.export_cycles"
    bl_label = "Export to Cycles"
    bl_options = {'REGISTER', 'UNDO'}

    def run(self, context, obj):
        mat = cycles.export_material(obj, obj.hair_look)
        self.report({'INFO'}, f"material {mat.name!r} added")


class HAIRLOOK_OT_import_cycles(_OnHairObject, bpy.types.Operator):
    """Read the object's Principled Hair BSDF material into the look settings"""
    bl_idname = "hair_look.import_cycles"
    bl_label = "Import from Cycles"
    bl_options = {'REGISTER', 'UNDO'}

    def run(self, context, obj):
        cycles.import_material(obj.active_material, obj.hair_look)


class HAIRLOOK_OT_preset_apply(_OnHairObject, bpy.types.Operator):
    """Apply a bundled look preset"""
    bl_idname = "hair_look.preset_apply"
    bl_label = "Apply Preset"
    bl_options = {'REGISTER', 'UNDO'}
    name: bpy.props.StringProperty()

    def run(self, context, obj):
        path = presets.library().get(self.name)
        if path is None:
            raise presets.PresetError(f"no bundled preset named {self.name!r}")
        presets.apply(obj.hair_look, presets.load(path))


class _PresetFile(_OnHairObject):
    """A JSON preset file chosen in the file browser."""
    filepath: bpy.props.StringProperty(subtype='FILE_PATH')
    filter_glob: bpy.props.StringProperty(default="*.json", options={'HIDDEN'})

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}


class HAIRLOOK_OT_preset_import(_PresetFile, bpy.types.Operator):
    """Apply a look preset from a JSON file"""
    bl_idname = "hair_look.preset_import"
    bl_label = "Import Preset"
    bl_options = {'REGISTER', 'UNDO'}

    def run(self, context, obj):
        presets.apply(obj.hair_look, presets.load(self.filepath))


class HAIRLOOK_OT_preset_export(_PresetFile, bpy.types.Operator):
    """Save the look settings as a JSON preset"""
    bl_idname = "hair_look.preset_export"
    bl_label = "Export Preset"

    def run(self, context, obj):
        presets.save(obj.hair_look, self.filepath, obj.name)


class HAIRLOOK_MT_presets(bpy.types.Menu):
    bl_label = "Look Presets"

    def draw(self, context):
        for name in presets.library():
            self.layout.operator("hair_look.preset_apply", text=name.title()).name = name
        self.layout.separator()
        self.layout.operator("hair_look.preset_import", icon='IMPORT')
        self.layout.operator("hair_look.preset_export", icon='EXPORT')


CLASSES = (HAIRLOOK_OT_refit, HAIRLOOK_OT_export_cycles, HAIRLOOK_OT_import_cycles, HAIRLOOK_OT_preset_apply,
           HAIRLOOK_OT_preset_import, HAIRLOOK_OT_preset_export, HAIRLOOK_MT_presets)
