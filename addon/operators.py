"""Operators of the look-dev panel."""
import bpy

from . import cycles, paths, presets, viewport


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


class HAIRLOOK_OT_attribute_map(_OnHairObject, bpy.types.Operator):
    """Add a parameter driven by a hair attribute, or remove one"""
    bl_idname = "hair_look.attribute_map"
    bl_label = "Attribute Mapping"
    bl_options = {'REGISTER', 'UNDO'}
    remove: bpy.props.IntProperty(default=-1, options={'HIDDEN'}, description="Index to remove (-1: add one)")

    def run(self, context, obj):
        maps = obj.hair_look.attribute_maps
        if self.remove < 0:
            maps.add()
        elif self.remove < len(maps):
            maps.remove(self.remove)
        else:
            raise ValueError(f"no attribute mapping {self.remove} (there are {len(maps)})")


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


class _PresetFile(_OnHairObject):
    """A JSON preset file, chosen in the file browser when invoked from the UI."""
    filepath: bpy.props.StringProperty(subtype='FILE_PATH')
    filter_glob: bpy.props.StringProperty(default="*.json", options={'HIDDEN'})

    def invoke(self, context, event):
        context.window_manager.fileselect_add(self)
        return {'RUNNING_MODAL'}


class HAIRLOOK_OT_preset_apply(_PresetFile, bpy.types.Operator):
    """Apply a look preset: a saved or bundled one by name, a JSON file, or one chosen in the file browser"""
    bl_idname = "hair_look.preset_apply"
    bl_label = "Apply Preset"
    bl_options = {'REGISTER', 'UNDO'}
    name: bpy.props.StringProperty(name="Name", description="A saved or bundled preset's name")

    def invoke(self, context, event):
        if self.name or self.filepath:                  # a menu entry or a script: no browser
            return self.execute(context)
        return super().invoke(context, event)

    def run(self, context, obj):
        path = self.filepath or presets.find(self.name, paths.user_presets())
        presets.apply(obj.hair_look, presets.load(path))


class HAIRLOOK_OT_preset_add(_OnHairObject, bpy.types.Operator):
    """Save the look as a preset of the menu, or remove a saved one"""
    bl_idname = "hair_look.preset_add"
    bl_label = "Add Look Preset"
    bl_options = {'REGISTER'}
    name: bpy.props.StringProperty(name="Name", default="New Look")
    remove_name: bpy.props.BoolProperty(default=False, options={'HIDDEN'})   # as Blender's AddPresetBase

    def run(self, context, obj):
        if self.remove_name:
            presets.remove(self.name, paths.user_presets())
            self.report({'INFO'}, f"preset {self.name!r} removed")
        else:
            path = presets.add(obj.hair_look, self.name, paths.user_presets())
            self.report({'INFO'}, f"preset {self.name!r} saved to {path}")


class HAIRLOOK_OT_preset_export(_PresetFile, bpy.types.Operator):
    """Save the look settings as a JSON preset file"""
    bl_idname = "hair_look.preset_export"
    bl_label = "Export Preset"

    def run(self, context, obj):
        presets.save(obj.hair_look, self.filepath, obj.name)


class HAIRLOOK_MT_presets(bpy.types.Menu):
    """The bundled looks, the artist's saved ones (each with a remove button, a name field and + to save the
    current look, as Blender's preset menus), and JSON import/export"""
    bl_label = "Look Presets"

    def draw(self, context):
        json_only = {"filter_ext": lambda ext: ext == ".json",
                     "display_name": lambda path: bpy.path.display_name(path, title_case=False)}
        self.path_menu([presets.LIBRARY], "hair_look.preset_apply", **json_only)
        self.layout.separator()
        self.path_menu([paths.user_presets()], "hair_look.preset_apply", add_operator="hair_look.preset_add",
                       **json_only)
        self.layout.separator()
        self.layout.operator("hair_look.preset_apply", text="Import Preset...", icon='IMPORT')
        self.layout.operator("hair_look.preset_export", text="Export Preset...", icon='EXPORT')


CLASSES = (HAIRLOOK_OT_refit, HAIRLOOK_OT_attribute_map, HAIRLOOK_OT_export_cycles, HAIRLOOK_OT_import_cycles,
           HAIRLOOK_OT_preset_apply, HAIRLOOK_OT_preset_add, HAIRLOOK_OT_preset_export, HAIRLOOK_MT_presets)
