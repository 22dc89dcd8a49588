"""Look-dev settings, one PropertyGroup per hair object (``Object.hair_look``).

Per object rather than per material: a Curves object's hair material comes from its geometry nodes
("Hair Material" input), not from a slot the viewport overlay can rely on, and the overlay, its
cached buffers and the SRBF fit follow the object.  Angles are radians (subtype 'ANGLE', shown in the
scene's rotation unit), as everywhere in Blender: drivers, keyframes and scripts see the model's values.

Versioning: looks stored with ``data_version`` 1 (every look saved before the stamp existed) hold their
angles in degrees; they are converted once, values and the F-curves animating them, when a file is
opened, when objects are appended, and when the add-on is enabled with a file open (an update in place).
Saving stamps every stored look with ``LOOK_VERSION``.
"""
import math
import warnings

import bpy
from bpy_extras import anim_utils

from ..precompute import principled
from ..precompute.params import DEG, LOBES, HairParams

_DEFAULT = HairParams()
_DEFAULT_MELANIN = principled.absorption_melanin(_DEFAULT.sigma_a)
LOOK_VERSION = 2                # 1: angles in degrees; 2: radians
ANGLES = (*(f"{kind}_{t}" for kind in ("shift", "width") for t in LOBES), "caustic_width")   # degrees in 1
QUALITY_SEGMENTS = (("FULL", 8, " (the reference rule)"),           # (key, segment cap, measured cost note)
                    ("MEDIUM", 4, ": about 5 % less shading time; up to 7 % error under wide lights"),
                    ("DRAFT", 2, ": about 35 % less shading time; up to 18 % error (TRT) under wide lights"))


def _redraw(self, context):
    for window in getattr(context.window_manager, "windows", ()):
        for area in window.screen.areas:
            if area.type == 'VIEW_3D':
                area.tag_redraw()


def _angle_set(self, context):
    """An angle set through RNA (panel, script, preset, import) is radians: the look is of this version."""
    self.data_version = LOOK_VERSION
    _redraw(self, context)


def _angle(name, default_rad, soft_deg, hard_deg, description):
    return bpy.props.FloatProperty(name=name, default=default_rad, subtype='ANGLE', unit='ROTATION',
                                   soft_min=math.radians(soft_deg[0]), soft_max=math.radians(soft_deg[1]),
                                   min=math.radians(hard_deg[0]), max=math.radians(hard_deg[1]), precision=2,
                                   description=description, update=_angle_set)


_STUDIO_ITEMS = []          # Blender needs the dynamic enum's items kept alive by Python


def _studio_items(self, context):
    """The world studio lights Blender knows (bundled and user-installed)."""
    lights = getattr(getattr(context, "preferences", None), "studio_lights", ())
    _STUDIO_ITEMS[:] = [(s.name, s.name.rsplit(".", 1)[0], s.path) for s in lights if s.type == 'WORLD'] or [
        ('NONE', "(none)", "Blender has no world studio lights")]
    return _STUDIO_ITEMS


def _from_melanin(self, context):
    """Melanin and redness are an artist's way to pick the absorption (Cycles' melanin formula, docs/algorithm.md §11): they
    overwrite it; the absorption stays the one value the look, presets and Cycles export carry.  Written
    as the stored value, so that ``_to_melanin`` does not move the sliders being dragged."""
    self["absorption"] = principled.melanin_absorption(self.melanin, self.melanin_redness)
    _redraw(self, context)


def _to_melanin(self, context):
    """An absorption set directly (preset, Import from Cycles, panel, script) moves the sliders to the
    nearest melanin and redness (exact for a melanin absorption); stored values, so the absorption stays."""
    self["melanin"], self["melanin_redness"] = principled.absorption_melanin(self.absorption,
                                                                             self.melanin_redness)
    _redraw(self, context)


def _toggle(self, context):
    """Blender draws the hair until the overlay is ready to (viewport.py hides it then), and again when the
    look is switched off."""
    if not self.enabled:
        from . import viewport
        viewport.show_blender_hair(self.id_data)
    _redraw(self, context)


class HairLookAttributeMap(bpy.types.PropertyGroup):
    """One parameter driven by a named Curves attribute (painted, or made by geometry nodes)."""
    attribute: bpy.props.StringProperty(name="Attribute", update=_redraw,
                                        description="Name of a point or curve attribute of the hair (float or colour)")
    target: bpy.props.EnumProperty(
        name="Drives", default='MELANIN', update=_redraw,
        items=(('MELANIN', "Melanin", "A float: melanin 0-1 per strand (Cycles' formula, with the look's redness)"),
               ('ABSORPTION', "Absorption", "A colour or vector: absorption per channel (a float: all three)"),
               ('SHIFT', "Shift Scale", "A float scaling the three lobe shifts"),
               ('WIDTH', "Width Scale", "A float scaling the three lobe widths"),
               ('IOR', "IOR", "A float: the index of refraction (1.01-3)"),
               ('ECCENTRICITY', "Eccentricity", "A float: the fibre's minor/major axis ratio (0.5-1)"),
               ('GLINT', "Glint Scale", "A float scaling the glint intensity"),
               ('CAUSTIC_WIDTH', "Caustic Width Scale", "A float scaling the caustic width"),
               ('DENSITY_FRONT', "Front Density Scale", "A float scaling d_f (forward multiple scattering)"),
               ('DENSITY_BACK', "Back Density Scale", "A float scaling d_b (backward multiple scattering)"),
               *((f'{kind}_{t}', f"{t} {name} Scale", f"A float scaling the {t} lobe's {name.lower()} (times the "
                  f"common {name} Scale)") for kind, name in (('SHIFT', "Shift"), ('WIDTH', "Width"))
                 for t in LOBES)),
        description="The parameter the attribute drives")
    from_min: bpy.props.FloatProperty(name="From Min", default=0.0, update=_redraw,
                                      description="Attribute value mapped to To Min")
    from_max: bpy.props.FloatProperty(name="From Max", default=1.0, update=_redraw,
                                      description="Attribute value mapped to To Max")
    to_min: bpy.props.FloatProperty(name="To Min", default=0.0, update=_redraw,
                                    description="Parameter value at From Min (values beyond the range are clamped)")
    to_max: bpy.props.FloatProperty(name="To Max", default=1.0, update=_redraw,
                                    description="Parameter value at From Max")


class HairLookSettings(bpy.types.PropertyGroup):
    enabled: bpy.props.BoolProperty(name="Hair Look", default=False, update=_toggle,
                                    description="Draw this hair with the real-time Marschner shader")
    previous_display: bpy.props.StringProperty(options={'HIDDEN'}, default='',
                                               description="The display the overlay hid (empty: none)")
    data_version: bpy.props.IntProperty(
        name="Data Version", default=1, min=1, options={'HIDDEN'},
        description="Layout of the stored look: 1 (no stamp; saved before version 2) angles in degrees, "
                    "2 radians; converted on load")
    shift_R: _angle("R Shift", _DEFAULT.alpha_R, (-10, -5), (-30, 30), "Longitudinal shift of the R lobe")
    shift_TT: _angle("TT Shift", _DEFAULT.alpha_TT, (2, 6), (-30, 30), "Longitudinal shift of the TT lobe")
    shift_TRT: _angle("TRT Shift", _DEFAULT.alpha_TRT, (7, 15), (-45, 45), "Longitudinal shift of the TRT lobe")
    width_R: _angle("R Width", _DEFAULT.beta_R, (5, 10), (0.1, 60), "Longitudinal width of the R lobe")
    width_TT: _angle("TT Width", _DEFAULT.beta_TT, (2, 6), (0.1, 60), "Longitudinal width of the TT lobe")
    width_TRT: _angle("TRT Width", _DEFAULT.beta_TRT, (10, 20), (0.1, 60), "Longitudinal width of the TRT lobe")
    absorption: bpy.props.FloatVectorProperty(
        name="Absorption", size=3, default=_DEFAULT.sigma_a, min=0.0, max=1000.0, soft_max=10.0,
        description="Absorption coefficient per unit fibre radius, RGB (Cycles' Absorption Coefficient); "
                    "sets Melanin and Redness to the nearest match",
        update=_to_melanin)
    melanin: bpy.props.FloatProperty(name="Melanin", default=_DEFAULT_MELANIN[0], min=0.0, max=1.0,
                                     subtype='FACTOR', update=_from_melanin,
                                     description="Sets the absorption from a melanin amount (0 white, 0.25 blond, "
                                                 "0.5 reddish to brown, 1 black), as Cycles' Principled Hair; "
                                                 "follows an absorption set directly (its nearest melanin)")
    melanin_redness: bpy.props.FloatProperty(name="Redness", default=_DEFAULT_MELANIN[1], min=0.0, max=1.0,
                                             subtype='FACTOR', update=_from_melanin,
                                             description="Share of pheomelanin (red) in the melanin")
    ior: bpy.props.FloatProperty(name="IOR", default=_DEFAULT.eta, min=1.01, max=3.0, soft_min=1.3, soft_max=1.8,
                                 description="Index of refraction of the fibre", update=_redraw)
    eccentricity: bpy.props.FloatProperty(name="Eccentricity", default=_DEFAULT.ecc, min=0.5, max=1.0,
                                          soft_min=0.85, description="Minor/major axis ratio of the cross-section",
                                          update=_redraw)
    glint: bpy.props.FloatProperty(name="Glint", default=_DEFAULT.k_G, min=0.0, max=10.0, soft_min=0.5, soft_max=5.0,
                                   description="Scale of the TRT glints", update=_redraw)
    caustic_width: _angle("Caustic Width", _DEFAULT.w_c, (10, 25), (1, 45), "Width of the TRT caustic")
    lobe_R: bpy.props.BoolProperty(name="R", default=True, update=_redraw, description="Primary reflection")
    lobe_TT: bpy.props.BoolProperty(name="TT", default=True, update=_redraw, description="Transmission")
    lobe_TRT: bpy.props.BoolProperty(name="TRT", default=True, update=_redraw, description="Internal reflection")
    gain_R: bpy.props.FloatProperty(name="R Gain", default=1.0, min=0.0, max=100.0, soft_max=4.0, update=_redraw,
                                    description="Scale of the R lobe in the beauty")
    gain_TT: bpy.props.FloatProperty(name="TT Gain", default=1.0, min=0.0, max=100.0, soft_max=4.0, update=_redraw,
                                     description="Scale of the TT lobe in the beauty")
    gain_TRT: bpy.props.FloatProperty(name="TRT Gain", default=1.0, min=0.0, max=100.0, soft_max=4.0,
                                      update=_redraw, description="Scale of the TRT lobe in the beauty")
    solo: bpy.props.EnumProperty(
        name="Solo", default='ALL', update=_redraw,
        items=(('ALL', "All", "Show every enabled term"), ('R', "R", "Show only the primary reflection"),
               ('TT', "TT", "Show only the transmission"), ('TRT', "TRT", "Show only the internal reflection"),
               ('MS', "MS", "Show only the multiple scattering")),
        description="Show one term alone in the viewport (only its shader code runs); batch renders keep all")
    use_single: bpy.props.BoolProperty(name="Single Scattering", default=True, update=_redraw,
                                        description="R, TT and TRT (the enabled lobes) under the SRBF lights")
    use_multiple: bpy.props.BoolProperty(name="Multiple Scattering", default=True, update=_redraw,
                                          description="Dual scattering (global forward + local backscatter): "
                                                      "light hair brightens and saturates")
    use_shadows: bpy.props.BoolProperty(name="Self-Shadowing", default=True, update=_redraw,
                                         description="Per-light deep opacity maps darken hair behind hair")
    density_front: bpy.props.FloatProperty(name="Forward Density", default=_DEFAULT.d_f, min=0.0, max=1.0,
                                           update=_redraw,
                                           description="Dual scattering d_f: how much forward-scattered light survives")
    density_back: bpy.props.FloatProperty(name="Backward Density", default=_DEFAULT.d_b, min=0.0, max=1.0,
                                          update=_redraw, description="Dual scattering d_b: strength of backscatter")
    gain_MS: bpy.props.FloatProperty(name="MS Gain", default=1.0, min=0.0, max=100.0, soft_max=4.0, update=_redraw,
                                     description="Scale of the multiple scattering in the beauty")
    ms_half_rate: bpy.props.BoolProperty(
        name="Half-Rate MS", default=True, update=_redraw,
        description="Evaluate multiple scattering once per 2x2 pixels and upsample: about 2.5x cheaper, "
                    "about 10 % RMSE on the MS layer at 512 px (bench/results/ms.md)")
    quality: bpy.props.EnumProperty(
        name="Quality", default='FULL', update=_redraw,
        items=[(key, key.title(), f"At most {n} quadrature segments per lobe and light in single scattering"
                + note) for key, n, note in QUALITY_SEGMENTS],
        description="Quadrature nodes of the closed form's longitudinal integral (single scattering); "
                    "multiple scattering keeps its full rule")
    thin_far_hair: bpy.props.BoolProperty(
        name="Thin Far Hair", default=False, update=_redraw,
        description="In the viewport, draw a far groom from every 2nd or 4th strand, each counting for the "
                    "strands left out, where many strands share a pixel: measured 45 % less frame time for "
                    "6.7 % pixel RMSE at 6x the demo distance (bench/results/lod.md); batch renders draw "
                    "every strand")
    light_cull: bpy.props.FloatProperty(
        name="Light Culling", default=0.01, min=0.0, max=0.5, soft_max=0.1, subtype='FACTOR', update=_redraw,
        description="Drop the weakest SRBF lights holding this share of the environment's power (the "
                    "image error is about the same share: 1 % gave 0.4-1 % RMSE on the bundled HDRIs)")
    shadow_map_size: bpy.props.EnumProperty(
        name="Shadow Maps", default='256', update=_redraw,
        items=tuple((str(n), f"{n} px", f"{n} x {n} texels per light") for n in (64, 128, 256, 512)),
        description="Resolution of each light's opacity map (memory grows with lights x size^2)")
    n_lights: bpy.props.IntProperty(name="SRBF Lights", default=30, min=1, max=128, soft_min=10, soft_max=64,
                                    description="Number of spherical Gaussian lights fitted to the environment "
                                                "(the most, with a target fit error)",
                                    update=_redraw)
    fit_target: bpy.props.FloatProperty(
        name="Target Fit Error", default=0.0, min=0.0, max=1.0, soft_max=0.5, subtype='FACTOR', update=_redraw,
        description="When above 0: the fewest SRBF lights (8, 16, 32, 64, then SRBF Lights as the most) whose "
                    "image error (the fit against the map as a hair sees them, both blurred by a hair lobe's "
                    "width; docs/fitting.md) is at most this; 0 fits exactly SRBF Lights")
    environment: bpy.props.EnumProperty(
        name="Environment", default='WORLD', update=_redraw,
        items=(('WORLD', "Scene World", "The world's Environment Texture (with Mapping and Strength)"),
               ('STUDIO', "Studio Light", "One of Blender's world studio lights (its HDRIs), rotated about Z"),
               ('FILE', "File", "An equirectangular EXR or HDR file")))
    studio_light: bpy.props.EnumProperty(name="Studio Light", items=_studio_items, update=_redraw,
                                         description="World studio light used when Environment is Studio Light")
    studio_rotation: bpy.props.FloatProperty(name="Rotation", default=0.0, subtype='ANGLE', update=_redraw,
                                             description="Rotation of the studio light about the world Z axis")
    studio_strength: bpy.props.FloatProperty(name="Strength", default=1.0, min=0.0, soft_max=10.0,
                                             update=_redraw, description="Scale of the studio light")
    environment_file: bpy.props.StringProperty(name="HDRI", subtype='FILE_PATH', update=_redraw,
                                               description="EXR or HDR file used when Environment is File")

    attribute_maps: bpy.props.CollectionProperty(type=HairLookAttributeMap, name="Attribute Mappings")

    def lobes(self, solo=True):
        """The single-scattering lobes to evaluate: none when single scattering is off, only the soloed one
        while a term is soloed (the viewport; batch renders pass solo=False and keep every layer)."""
        return tuple(t for t in ("R", "TT", "TRT") if getattr(self, "lobe_" + t) and self.use_single
                     and (not solo or self.solo in ('ALL', t)))

    def multiple(self, solo=True):
        """Whether multiple scattering is evaluated (on, and not hidden by a solo)."""
        return self.use_multiple and (not solo or self.solo in ('ALL', 'MS'))

    def gains(self, solo=True):
        """Weights of R, TT, TRT and MS in the beauty (0 for what is switched off or not soloed)."""
        lobes = self.lobes(solo)
        return tuple(float(getattr(self, "gain_" + t)) * (t in lobes) for t in ("R", "TT", "TRT")) + (
            float(self.gain_MS) * self.multiple(solo),)

    def segment_cap(self):
        """The renderer's single-scattering segment cap for the quality setting."""
        return next(n for key, n, _ in QUALITY_SEGMENTS if key == self.quality)

    def shadow_settings(self):
        from .render.opacity_maps import ShadowSettings
        return ShadowSettings(size=int(self.shadow_map_size))

    def to_params(self) -> HairParams:
        """Model parameters in radians, clamped to the model's limits with a warning (old files, scripts)."""
        values = dict(alpha_R=self.shift_R, alpha_TT=self.shift_TT, alpha_TRT=self.shift_TRT,
                      beta_R=self.width_R, beta_TT=self.width_TT, beta_TRT=self.width_TRT,
                      eta=self.ior, ecc=self.eccentricity, k_G=self.glint, w_c=self.caustic_width,
                      d_f=self.density_front, d_b=self.density_back)
        for name, lo, hi in HairParams.LIMITS:
            if name in values:
                v = values[name]
                clamped = min(max(v if math.isfinite(v) else lo, lo), hi)
                if not math.isclose(clamped, v, rel_tol=1e-6):      # beyond the float32 rounding of a limit
                    warnings.warn(f"hair look: {name}={v!r} clamped to {clamped:.4g}", RuntimeWarning, stacklevel=2)
                values[name] = clamped
        sigma = tuple(min(max(float(s), 0.0), 1000.0) for s in self.absorption)
        return HairParams(sigma_a=sigma, **values).validate()


def _action_fcurves(adt):
    """The F-curves of the action assigned to ``adt`` (Blender 4.4+ through its slot; 4.2-4.3: all)."""
    channelbag = getattr(anim_utils, "animdata_get_channelbag_for_assigned_slot", None)
    if channelbag is None:
        return list(adt.action.fcurves)
    bag = channelbag(adt)
    return list(bag.fcurves) if bag is not None else []


def _angle_fcurves(obj):
    """The F-curves (keyframes of the assigned action, drivers) that animate the look's angles."""
    adt = obj.animation_data
    if adt is None:
        return []
    paths = {f"hair_look.{key}" for key in ANGLES}
    curves = list(adt.drivers) + (_action_fcurves(adt) if adt.action is not None else [])
    return [fc for fc in curves if fc.data_path in paths]


def _fcurve_to_radians(fc):
    """Keys alone are scaled; a curve with modifiers or without keys (a driver) gets its output scaled by a
    Generator modifier (y = DEG x) added last, exact whatever the curve's shape."""
    if len(fc.keyframe_points) and not len(fc.modifiers):
        for k in fc.keyframe_points:
            k.co.y, k.handle_left.y, k.handle_right.y = k.co.y * DEG, k.handle_left.y * DEG, k.handle_right.y * DEG
        fc.update()
        return
    mod = fc.modifiers.new('GENERATOR')
    mod.mode, mod.poly_order, mod.use_additive = 'POLYNOMIAL', 1, False
    mod.coefficients = (0.0, DEG)


def version_look(obj, done):
    """Convert the look of ``obj`` stored by an older version (angles in degrees, their F-curves
    included; ``done`` holds the F-curves already converted, shared actions), then stamp it."""
    look = obj.hair_look
    if obj.library is not None or look.data_version >= LOOK_VERSION or not look.keys():
        return
    for key in ANGLES:
        if key in look:
            look[key] = look[key] * DEG          # the stored value: no update, no clamp
    for fc in _angle_fcurves(obj):
        if fc.as_pointer() not in done:
            done.add(fc.as_pointer())
            _fcurve_to_radians(fc)
    look.data_version = LOOK_VERSION


def version_objects(objects):
    done = set()
    for obj in objects:
        version_look(obj, done)


@bpy.app.handlers.persistent
def _version_loaded(*_):
    """load_post: the opened file's looks."""
    version_objects(bpy.data.objects)


@bpy.app.handlers.persistent
def _version_imported(context, *_):
    """blend_import_post: the looks of objects appended from another file (linked ones are read-only)."""
    version_objects(item.id for item in context.import_items
                    if isinstance(item.id, bpy.types.Object) and item.append_action in {'MAKE_LOCAL', 'COPY_LOCAL'})


@bpy.app.handlers.persistent
def _stamp(*_):
    """save_pre: every stored look is saved as this version (those only drivers or scripts wrote too)."""
    for obj in bpy.data.objects:
        if obj.library is None and obj.hair_look.keys():
            obj.hair_look.data_version = LOOK_VERSION


def _version_open_file():
    """Once after the add-on is enabled (an update in place: the open file was loaded by the old version)."""
    version_objects(bpy.data.objects)


HANDLERS = ((bpy.app.handlers.load_post, _version_loaded), (bpy.app.handlers.blend_import_post, _version_imported),
            (bpy.app.handlers.save_pre, _stamp))
CLASSES = (HairLookAttributeMap, HairLookSettings)


def register():
    bpy.types.Object.hair_look = bpy.props.PointerProperty(type=HairLookSettings)
    for handlers, fn in HANDLERS:
        handlers.append(fn)
    bpy.app.timers.register(_version_open_file, first_interval=0.0)


def unregister():
    if bpy.app.timers.is_registered(_version_open_file):
        bpy.app.timers.unregister(_version_open_file)
    for handlers, fn in HANDLERS:
        if fn in handlers:
            handlers.remove(fn)
    del bpy.types.Object.hair_look
