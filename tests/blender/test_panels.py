"""The look-dev panel's sub-panels (Blender's bl_parent_id), registered and drawn (background bpy)."""
import bpy
import test_addon

from hair_lookdev.addon import ui

draw_panel = test_addon.draw_panel
registered = test_addon.registered          # the fixture

SUB_PANELS = {"Lobes": "shift_TRT", "Multiple Scattering": "density_back", "Lighting": "n_lights",
              "Quality": "quality", "Attributes": None}     # label -> a setting it draws


def test_the_settings_are_in_sub_panels_of_the_look_panel(registered):
    """The look's panel keeps its switch, presets, solo and terms; the lobes, multiple scattering, lighting,
    quality and attribute mappings each have a sub-panel of it in the same tab, registered in that order."""
    children = [p for p in ui.CLASSES if getattr(p, "bl_parent_id", None) == ui.HAIRLOOK_PT_panel.__name__]
    assert [p.bl_label for p in children] == list(SUB_PANELS)
    obj = bpy.data.objects.new("Hair", bpy.data.hair_curves.new("Hair"))
    for panel in children:
        assert getattr(bpy.types, panel.__name__, None) is not None, f"{panel.__name__} is not registered"
        assert panel.bl_category == ui.HAIRLOOK_PT_panel.bl_category
        setting = SUB_PANELS[panel.bl_label]
        if setting is not None:
            assert ("prop", setting) in draw_panel(obj, (panel,)), (panel.bl_label, setting)
    assert ("operator", "hair_look.attribute_map") in draw_panel(obj, children[-1:])
    main = {name for kind, name in draw_panel(obj, (ui.HAIRLOOK_PT_panel,)) if kind == "prop"}
    assert main == {"enabled", "solo", "use_single", "use_multiple", "use_shadows", "lobe_R", "lobe_TT", "lobe_TRT"}
