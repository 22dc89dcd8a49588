"""The look-dev panel in the 3D viewport sidebar (tab "Hair Look"): the switch, presets and terms, with a
sub-panel each for the lobes, multiple scattering, lighting, quality and attribute mappings."""
import bpy

from . import viewport


def draw_error(layout, error, max_lines=12):
    """Why the overlay is off: the message and the head of the compiler log."""
    box = layout.box()
    box.alert = True
    box.label(text="The overlay failed; Blender draws the hair. Fix, then switch the look on again:",
              icon='ERROR')
    for line in error.splitlines()[:max_lines]:
        box.label(text=line[:120])


def settings_layout(panel, context):
    """(layout, look) of a panel drawing the active object's look settings, greyed while the look is off."""
    look = context.object.hair_look
    layout = panel.layout
    layout.use_property_split = True
    layout.active = look.enabled
    return layout, look


class _Sidebar:
    bl_space_type = 'VIEW_3D'
    bl_region_type = 'UI'
    bl_category = "Hair Look"


class HAIRLOOK_PT_panel(_Sidebar, bpy.types.Panel):
    bl_label = "Hair Look"

    @classmethod
    def poll(cls, context):
        return context.object is not None and context.object.type == 'CURVES'

    def draw_header(self, context):
        self.layout.prop(context.object.hair_look, "enabled", text="")

    def draw(self, context):
        error = viewport.STATE.errors.get(context.object.name)
        if error is not None:
            draw_error(self.layout, error)
        if viewport.STATE.progress is not None:
            self.layout.label(text=viewport.STATE.progress[0], icon='TIME')
        layout, look = settings_layout(self, context)
        row = layout.row(align=True)
        row.menu("HAIRLOOK_MT_presets", text="Presets")
        row.operator("hair_look.export_cycles", text="", icon='EXPORT')
        row.operator("hair_look.import_cycles", text="", icon='IMPORT')
        layout.row().prop(look, "solo", expand=True)
        col = layout.column(heading="Terms")
        col.prop(look, "use_single")
        col.prop(look, "use_multiple")
        col.prop(look, "use_shadows")
        row = col.row(align=True)
        row.active = look.use_single
        for lobe in ("R", "TT", "TRT"):
            row.prop(look, "lobe_" + lobe, toggle=True)


class _SubPanel(_Sidebar):
    bl_parent_id = HAIRLOOK_PT_panel.__name__


class HAIRLOOK_PT_lobes(_SubPanel, bpy.types.Panel):
    bl_label = "Lobes"

    def draw(self, context):
        layout, look = settings_layout(self, context)
        for lobe in ("R", "TT", "TRT"):
            col = layout.column(align=True)
            col.active = look.use_single and getattr(look, "lobe_" + lobe)
            col.prop(look, "shift_" + lobe)
            col.prop(look, "width_" + lobe)
            col.prop(look, "gain_" + lobe)
        col = layout.column(align=True)
        row = col.row(align=True)
        row.prop(look, "melanin")
        row.prop(look, "melanin_redness")
        col.prop(look, "absorption")
        col.prop(look, "ior")
        col.prop(look, "eccentricity")
        col = layout.column(align=True)
        col.prop(look, "glint")
        col.prop(look, "caustic_width")


class HAIRLOOK_PT_multiple(_SubPanel, bpy.types.Panel):
    bl_label = "Multiple Scattering"

    def draw(self, context):
        layout, look = settings_layout(self, context)
        col = layout.column(align=True)
        col.active = look.use_multiple
        col.prop(look, "density_front")
        col.prop(look, "density_back")
        col.prop(look, "gain_MS")
        col.prop(look, "ms_half_rate")
        renderer = viewport.STATE.renderer
        if renderer is not None and context.object.name in renderer.ms_skipped:
            col.label(text=f"multiple scattering skipped: negligible here (weight "
                           f"{renderer.ms_skipped[context.object.name]:.4f})", icon='INFO')


def draw_fit_report(layout, name):
    """The object's fitted lights: count, error, time, and how many the culling kept."""
    fitted = viewport.STATE.lights.get(name)
    if fitted is None:
        return
    report = fitted[2]
    box = layout.box()
    box.label(text=f"{report.n_lights} lights, image error {report.seen_l2:.3f} (map {report.rel_l2:.3f})")
    box.label(text=f"fit {'cache hit' if report.cache_hit else 'computed'} in {report.seconds:.2f} s")
    culled = viewport.STATE.light_reports.get(name)
    if culled is not None:
        box.label(text=f"{culled[0]} of {culled[1]} lights drawn ({culled[2] * 100:.1f} % of the power "
                       f"culled, {culled[3]} merged)")


class HAIRLOOK_PT_lighting(_SubPanel, bpy.types.Panel):
    bl_label = "Lighting"

    def draw(self, context):
        layout, look = settings_layout(self, context)
        col = layout.column(align=True)
        col.prop(look, "environment")
        if look.environment == 'FILE':
            col.prop(look, "environment_file")
        elif look.environment == 'STUDIO':
            col.prop(look, "studio_light")
            col.prop(look, "studio_rotation")
            col.prop(look, "studio_strength")
        col = layout.column(align=True)
        col.prop(look, "n_lights")
        col.prop(look, "fit_target")
        col.prop(look, "light_cull")
        layout.operator("hair_look.refit")
        draw_fit_report(layout, context.object.name)


class HAIRLOOK_PT_quality(_SubPanel, bpy.types.Panel):
    bl_label = "Quality"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        layout, look = settings_layout(self, context)
        col = layout.column(align=True)
        col.prop(look, "quality")
        col.prop(look, "thin_far_hair")
        col = layout.column(align=True)
        col.active = look.use_multiple or look.use_shadows
        col.prop(look, "shadow_map_size")
        if viewport.STATE.frame_seconds is not None:
            layout.label(text=f"last frame {viewport.STATE.frame_seconds * 1e3:.0f} ms")


class HAIRLOOK_PT_attributes(_SubPanel, bpy.types.Panel):
    bl_label = "Attributes"
    bl_options = {'DEFAULT_CLOSED'}

    def draw(self, context):
        """The attribute mappings: name, driven parameter and From/To range each, with add and remove."""
        layout, look = settings_layout(self, context)
        layout.operator("hair_look.attribute_map", text="Add Mapping", icon='ADD')
        for i, m in enumerate(look.attribute_maps):
            box = layout.box()
            row = box.row(align=True)
            row.prop(m, "attribute", text="")
            row.prop(m, "target", text="")
            row.operator("hair_look.attribute_map", text="", icon='X').remove = i
            row = box.row(align=True)
            for name in ("from_min", "from_max", "to_min", "to_max"):
                row.prop(m, name, text="")


CLASSES = (HAIRLOOK_PT_panel, HAIRLOOK_PT_lobes, HAIRLOOK_PT_multiple, HAIRLOOK_PT_lighting, HAIRLOOK_PT_quality,
           HAIRLOOK_PT_attributes)
