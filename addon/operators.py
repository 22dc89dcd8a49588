"""Operators of the look-dev panel."""
import bpy
from bpy_extras.io_utils import ExportHelper, ImportHelper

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
        viewport.show_progress(f"Hair Look: reading the environment of {obj.name} and fitting its lights", 0, 1)
        try:
            viewport.STATE.lights.pop(obj.name, None)
            _, report = viewport.lights_for(obj, context.scene)
        finally:
            viewport.end_progress()
        self.report({'INFO'}, f"{report.n_lights} SRBF lights, image error {report.seen_l2:.3f}, map relative L2 "
                              f"{report.rel_l2:.3f} "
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
    model: bpy.props.EnumProperty(
        name="Model", default='CHIANG',
        items=(('CHIANG', "Chiang", "Near-field model; Coat carries the R lobe's narrower width"),
               ('HUANG', "Huang", "Microfacet model; Aspect Ratio carries the eccentricity, the lobe factors "
                                  "the R, TT and TRT gains (at most 1)")),
        description="The Principled Hair BSDF's scattering model")
    parametrization: bpy.props.EnumProperty(
        name="Color", default='ABSORPTION',
        items=(('ABSORPTION', "Absorption Coefficient", "The look's absorption as it is"),
               ('MELANIN', "Melanin Concentration", "Melanin and redness nearest the absorption, a Tint for "
                                                    "the rest (exact)"),
               ('COLOR', "Direct Coloring", "The colour Cycles turns into the look's absorption (exact)")),
        description="How the node sets the hair colour")

    def run(self, context, obj):
        mat, lost = cycles.export_material(obj, obj.hair_look, self.model, self.parametrization)
        self.report({'INFO'}, f"material {mat.name!r} added ({self.model.title()}, {self.parametrization.lower()})")
        if lost:
            self.report({'WARNING'}, f"Cycles' {self.model.title()} model cannot hold: {'; '.join(lost)}")


class HAIRLOOK_OT_import_cycles(_OnHairObject, bpy.types.Operator):
    """Read the object's Principled Hair BSDF material (Chiang or Huang, any colour parametrisation) into
    the look settings"""
    bl_idname = "hair_look.import_cycles"
    bl_label = "Import from Cycles"
    bl_options = {'REGISTER', 'UNDO'}

    def run(self, context, obj):
        values, linked = cycles.import_material(obj.active_material, obj.hair_look)
        self.report({'INFO'}, f"set from {obj.active_material.name!r}: {cycles.describe(obj.hair_look, values)}")
        if linked:
            self.report({'WARNING'}, f"linked inputs read at their unlinked value: {', '.join(linked)}")


class HAIRLOOK_OT_preset_apply(_OnHairObject, ImportHelper, bpy.types.Operator):
    """Apply a look preset: a saved or bundled one by name, a JSON file, or one chosen in the file browser"""
    bl_idname = "hair_look.preset_apply"
    bl_label = "Apply Preset"
    bl_options = {'REGISTER', 'UNDO'}
    filename_ext = ".json"
    filter_glob: bpy.props.StringProperty(default="*.json", options={'HIDDEN'})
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


class HAIRLOOK_OT_preset_export(_OnHairObject, ExportHelper, bpy.types.Operator):
    """Save the look settings as a JSON preset file"""
    bl_idname = "hair_look.preset_export"
    bl_label = "Export Preset"
    filename_ext = ".json"
    filter_glob: bpy.props.StringProperty(default="*.json", options={'HIDDEN'})

    def invoke(self, context, event):
        if not self.filepath:
            self.filepath = presets.file_name(context.object.name[:presets.MAX_NAME]) + self.filename_ext
        return super().invoke(context, event)

    def run(self, context, obj):
        path = bpy.path.ensure_ext(self.filepath, self.filename_ext)    # a script's path too
        presets.save(obj.hair_look, path, obj.name)
        self.report({'INFO'}, f"preset saved to {path}")


class HAIRLOOK_MT_presets(bpy.types.Menu):
    """The bundled looks, the artist's saved ones (each with a remove button, a name field and + to save the
    current look, as Blender's preset menus), and JSON import/export"""
    bl_label = "Look Presets"

    def draw(self, context):
        json_only = {"filter_ext": lambda ext: ext == ".json", "display_name": presets.display_name,
                     "translate": False}
        self.path_menu([presets.LIBRARY], "hair_look.preset_apply", **json_only)
        self.layout.separator()
        self.path_menu([paths.user_presets()], "hair_look.preset_apply", add_operator="hair_look.preset_add",
                       **json_only)
        self.layout.separator()
        self.layout.operator("hair_look.preset_apply", text="Import Preset...", icon='IMPORT')
        self.layout.operator("hair_look.preset_export", text="Export Preset...", icon='EXPORT')


CLASSES = (HAIRLOOK_OT_refit, HAIRLOOK_OT_attribute_map, HAIRLOOK_OT_export_cycles, HAIRLOOK_OT_import_cycles,
           HAIRLOOK_OT_preset_apply, HAIRLOOK_OT_preset_add, HAIRLOOK_OT_preset_export, HAIRLOOK_MT_presets)
