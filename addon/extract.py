"""Scene extraction: hair from evaluated Curves objects, the environment from the world, camera matrices.

Data flows one way: Blender data -> these functions -> numpy -> the renderer.  Only float32/int32
``foreach_get`` reads (docs/platform.md §4.1).
"""
from __future__ import annotations

import collections
import math
import os
import warnings

import numpy as np

from ..precompute import curves, principled
from ..precompute.envmap import EXR_MAGIC, EnvMap, EnvMapError
from ..precompute.params import LOBES
from .render.geometry import GEOMETRY_BUDGET, GeometryTooLarge, HairGeometry, geometry_bytes

DEFAULT_RADIUS = 0.00004            # metres: a human hair radius (40 micrometres) where none is given
DEFAULT_RESOLUTION = 12             # Blender's points per curve segment where a Curves has no resolution
MAX_RESOLUTION = 4                  # points per segment we draw at most (docs/hair_geometry.md: the least error)
SIGMA_ATTRIBUTE = "sigma_a"          # per-point or per-curve RGB absorption override
# Per-point or per-curve FLOAT modifiers: (target, built-in attribute name, the value that changes nothing).
# Scales multiply the look's value (a lobe's shift and width: the common scale times the lobe's own); IOR and
# eccentricity replace it (0 keeps it) and are clamped to the model's limits.
STRAND_MODIFIERS = (('SHIFT', "shift_scale", 1.0), ('WIDTH', "width_scale", 1.0),
                    *((f'{kind}_{t}', f"{kind.lower()}_scale_{t.lower()}", 1.0)
                      for kind in ('SHIFT', 'WIDTH') for t in LOBES),
                    ('IOR', "ior", 0.0), ('ECCENTRICITY', "eccentricity", 0.0), ('GLINT', "glint_scale", 1.0),
                    ('CAUSTIC_WIDTH', "caustic_width_scale", 1.0), ('DENSITY_FRONT', "density_front_scale", 1.0),
                    ('DENSITY_BACK', "density_back_scale", 1.0))
MODIFIER_INDEX = {t: i for i, (t, _, _) in enumerate(STRAND_MODIFIERS)}
NEUTRAL = {t: d for t, _, d in STRAND_MODIFIERS}
OVERRIDE_LIMITS = {'IOR': (1.01, 3.0), 'ECCENTRICITY': (0.5, 1.0)}


class Mapping(collections.namedtuple("Mapping", "target attribute source target_range")):
    """A parameter driven by a Curves attribute: ``target`` one of 'ABSORPTION' (a colour or vector
    attribute, per channel), 'MELANIN' (a float, through Cycles' melanin formula) or a STRAND_MODIFIERS
    target; the value maps linearly from ``source`` (lo, hi), clamped, onto ``target_range``; a ``source``
    of None passes it through unchanged (the built-in names of SIGMA_ATTRIBUTE and STRAND_MODIFIERS)."""


BUILT_IN = (Mapping('ABSORPTION', SIGMA_ATTRIBUTE, None, None),
            *(Mapping(t, n, None, None) for t, n, _ in STRAND_MODIFIERS))


def attribute_mappings(look):
    """The mappings of a look's ``attribute_maps`` (None: no look), then the built-in attribute names for
    the targets no mapping drives (a MELANIN mapping drives the absorption)."""
    user = tuple(Mapping(m.target, m.attribute, (m.from_min, m.from_max), (m.to_min, m.to_max))
                 for m in (look.attribute_maps if look is not None else ()) if m.attribute)
    driven = {('ABSORPTION' if m.target == 'MELANIN' else m.target) for m in user}
    return user + tuple(m for m in BUILT_IN if m.target not in driven)


def map_range(values, source, target_range):
    """``values`` mapped linearly from ``source`` onto ``target_range``, clamped to it (None: unchanged)."""
    if source is None:
        return values
    (a, b), (lo, hi) = source, target_range
    t = np.clip((values - a) / (b - a), 0.0, 1.0) if b != a else (values >= a).astype(np.float32)
    return (lo + t * (hi - lo)).astype(np.float32)


class ExtractionWarning(UserWarning):
    """Degenerate hair was skipped; the message says how much and why."""


def _read(collection, attr, n, width, dtype=np.float32):
    out = np.empty(n * width, dtype)
    collection.foreach_get(attr, out)
    return out.reshape(n, width) if width > 1 else out


def attribute_values(curves, name):
    """(values (n, k) float32, domain) of a float, vector or colour attribute on points or curves, or None."""
    a = curves.attributes.get(name)
    if a is None or a.domain not in ('POINT', 'CURVE'):
        return None
    n = len(a.data)
    if a.data_type == 'FLOAT':
        return _read(a.data, "value", n, 1)[:, None], a.domain
    if a.data_type == 'FLOAT_VECTOR':
        return _read(a.data, "vector", n, 3), a.domain
    if a.data_type == 'FLOAT_COLOR':
        return _read(a.data, "color", n, 4)[:, :3], a.domain
    return None


def _attribute(curves, name):
    """attribute_values, with a warning when the attribute exists but cannot drive a parameter."""
    found = attribute_values(curves, name)
    a = curves.attributes.get(name)
    if found is None and a is not None:
        warnings.warn(f"attribute {name!r} ({a.data_type} on {a.domain}) is ignored: use a float, vector or "
                      "colour attribute on points or curves", ExtractionWarning, stacklevel=4)
    return found


def curve_tangents(positions, offsets):
    """Unit tangents root -> tip by central differences inside each curve (one-sided at the ends);
    points on zero-length steps take the nearest valid tangent of their curve."""
    n = len(positions)
    index = np.arange(n)
    curve = np.repeat(np.arange(len(offsets) - 1), np.diff(offsets))
    nxt, prv = np.minimum(index + 1, n - 1), np.maximum(index - 1, 0)
    nxt = np.where(curve[nxt] == curve, nxt, index)
    prv = np.where(curve[prv] == curve, prv, index)
    t = positions[nxt] - positions[prv]
    length = np.linalg.norm(t, axis=1)
    valid = length > 1e-12
    t = np.where(valid[:, None], t / np.where(valid, length, 1.0)[:, None], 0.0)
    last = np.maximum.accumulate(np.where(valid, index, -1))              # forward fill
    src = np.maximum(last, 0)
    fill = ~valid & (last >= 0) & (curve[src] == curve)
    t[fill], valid = t[src[fill]], valid | fill
    first = np.minimum.accumulate(np.where(valid, index, n)[::-1])[::-1]  # backward fill
    src = np.minimum(first, n - 1)
    fill = ~valid & (first < n) & (curve[src] == curve)
    t[fill] = t[src[fill]]
    return t.astype(np.float32)


def perpendicular(t):
    """A stable unit vector perpendicular to each tangent (the major axis when none is given)."""
    ref = np.where(np.abs(t[:, 2:3]) < 0.9, np.array([[0.0, 0.0, 1.0]]), np.array([[1.0, 0.0, 0.0]]))
    v = np.cross(t, ref)
    return (v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-12)).astype(np.float32)


def hair_geometry(positions, offsets, radius=None, sigma=None, matrix=None, modifiers=None):
    """HairGeometry from raw arrays: drops curves with < 2 points, non-finite positions or zero length
    (with an ExtractionWarning), transforms to world space and computes tangents and axes."""
    positions = np.asarray(positions, np.float32).reshape(-1, 3)
    offsets = np.asarray(offsets, np.int64)
    counts = np.diff(offsets)
    n_curves = len(counts)
    curve = np.repeat(np.arange(n_curves), counts)
    finite = np.bincount(curve, weights=~np.all(np.isfinite(positions), axis=1), minlength=n_curves) == 0
    span = np.zeros(n_curves)
    if len(positions):
        lo = np.full((n_curves, 3), np.inf); hi = np.full((n_curves, 3), -np.inf)
        safe = np.where(np.isfinite(positions), positions, 0.0)
        np.minimum.at(lo, curve, safe); np.maximum.at(hi, curve, safe)
        span = np.where(counts > 0, np.max(hi - lo, axis=1, initial=0.0), 0.0)
    keep = (counts >= 2) & finite & (span > 0.0)
    dropped = {"fewer than 2 points": int(np.sum(counts < 2)),
               "non-finite positions": int(np.sum((counts >= 2) & ~finite)),
               "zero length": int(np.sum((counts >= 2) & finite & ~(span > 0.0)))}
    if n_curves == 0:
        warnings.warn("the hair object has no curves: nothing to draw", ExtractionWarning, stacklevel=2)
    elif not keep.all():
        why = ", ".join(f"{v} with {k}" for k, v in dropped.items() if v)
        warnings.warn(f"skipped {int((~keep).sum())} of {n_curves} curves ({why})", ExtractionWarning,
                      stacklevel=2)
    point_keep = keep[curve] if len(curve) else np.zeros(0, bool)
    pos = positions[point_keep]
    new_offsets = np.concatenate([[0], np.cumsum(counts[keep])]).astype(np.int32)
    rad = (np.full(len(positions), DEFAULT_RADIUS, np.float32) if radius is None
           else np.asarray(radius, np.float32).reshape(-1))[point_keep]
    sig = np.zeros((len(pos), 4), np.float32)
    if sigma is not None:                       # a non-finite override keeps the look's absorption (weight 0)
        given = np.asarray(sigma, np.float32).reshape(-1, 3)[point_keep]
        finite = np.all(np.isfinite(given), axis=1)
        sig[:, :3] = np.where(finite[:, None], given, 0.0)
        sig[:, 3] = finite
    n_mod = len(STRAND_MODIFIERS)
    mods = (np.broadcast_to(np.array(list(NEUTRAL.values()), np.float32), (len(pos), n_mod))
            if modifiers is None else np.asarray(modifiers, np.float32).reshape(-1, n_mod)[point_keep])
    if matrix is not None:
        m = np.asarray(matrix, np.float64)
        pos = (pos @ m[:3, :3].T + m[:3, 3]).astype(np.float32)
        rad = rad * np.float32(abs(np.linalg.det(m[:3, :3])) ** (1.0 / 3.0))
    tan = curve_tangents(pos.astype(np.float64), new_offsets) if len(pos) else np.zeros((0, 3), np.float32)
    bad_radius = ~(np.isfinite(rad) & (rad >= 0))              # zero: a tapered tip, drawn as thin as it is
    if bad_radius.any():
        warnings.warn(f"{int(bad_radius.sum())} of {len(rad)} points have a negative or non-finite radius: "
                      f"drawn with {DEFAULT_RADIUS * 1e6:.0f} micrometres (set the Curves' radius attribute)",
                      ExtractionWarning, stacklevel=2)
    rad = np.where(bad_radius, DEFAULT_RADIUS, rad).astype(np.float32)
    return HairGeometry(pos, tan, perpendicular(tan.astype(np.float64)), rad, sig, *strand_columns(mods),
                        new_offsets)


def strand_columns(mods):
    """STRAND_MODIFIERS (P, M) -> HairGeometry's per-lobe shift and width scales (P, 3 each: the common
    scale times the lobe's), optics (P, 2: IOR, eccentricity) and scattering scales (P, 4)."""
    def cols(*targets):
        return mods[:, [MODIFIER_INDEX[t] for t in targets]]
    shift = cols('SHIFT') * cols(*(f'SHIFT_{t}' for t in LOBES))
    width = cols('WIDTH') * cols(*(f'WIDTH_{t}' for t in LOBES))
    return tuple(np.ascontiguousarray(a, np.float32) for a in (
        shift, width, cols('IOR', 'ECCENTRICITY'), cols('GLINT', 'CAUSTIC_WIDTH', 'DENSITY_FRONT', 'DENSITY_BACK')))


def hair_from_object(obj, depsgraph, max_resolution=MAX_RESOLUTION):
    """World-space HairGeometry of a Curves object as evaluated (geometry-nodes hair included) and as
    Blender draws its curves (Catmull-Rom and Bezier curves at their resolution, at most
    ``max_resolution`` points per segment, None: Blender's; docs/hair_geometry.md), with the per-strand parameters its
    look's attribute mappings (or the built-in attribute names) give."""
    cv = obj.evaluated_get(depsgraph).data
    n_points, n_curves = len(cv.points), len(cv.curves)
    offsets = (_read(cv.curve_offset_data, "value", n_curves + 1, 1, np.int32) if n_curves
               else np.zeros(1, np.int32))                 # an empty Curves has no offset entries
    kinds = _curve_values(cv, "curve_type", n_curves, curves.CATMULL_ROM)
    resolution = _curve_values(cv, "resolution", n_curves, DEFAULT_RESOLUTION)
    if max_resolution is not None:
        resolution = np.minimum(resolution, max_resolution)
    evaluated = curves.evaluated_counts(offsets, kinds, resolution)
    check_budget(obj.name, int(evaluated.sum()), n_curves)
    positions = _read(cv.position_data, "vector", n_points, 3)
    r = cv.attributes.get("radius")
    radius = (_read(r.data, "value", n_points, 1) if r is not None and r.domain == 'POINT'
              else np.full(n_points, DEFAULT_RADIUS, np.float32))
    look = getattr(obj, "hair_look", None)
    sigma, modifiers = strand_parameters(cv, np.diff(offsets), attribute_mappings(look),
                                         look.melanin_redness if look is not None else 0.5)
    handles = None
    if np.any(kinds == curves.BEZIER):
        handles = tuple(_read(cv.attributes[n].data, "vector", n_points, 3) for n in ("handle_left", "handle_right"))
    columns = [positions, radius[:, None], *(c for c in (sigma, modifiers) if c is not None)]
    offsets, (positions, radius, *rest) = curves.evaluate(offsets, kinds, resolution, columns, handles)
    if not np.any(columns[1] < 0):
        radius = np.maximum(radius, 0.0)       # a Catmull-Rom tip tapering to 0 may dip below it
    sigma = rest.pop(0) if sigma is not None else None
    modifiers = rest.pop(0) if modifiers is not None else None
    return hair_geometry(positions, offsets, radius[:, 0], sigma, np.array(obj.matrix_world), modifiers)


def _curve_values(cv, name, n_curves, default):
    """An integer attribute per curve (curve_type, resolution) as int64, or ``default`` where absent."""
    a = cv.attributes.get(name)
    if a is None or a.domain != 'CURVE' or a.data_type not in ('INT8', 'INT'):
        return np.full(n_curves, default, np.int64)
    return _read(a.data, "value", n_curves, 1, np.int8 if a.data_type == 'INT8' else np.int32).astype(np.int64)


def check_budget(name, n_points, n_curves, budget=None):
    """GeometryTooLarge (naming the size, the budget and the fix) before a too large groom is read."""
    budget = GEOMETRY_BUDGET if budget is None else budget
    need = geometry_bytes(n_points, n_curves)
    if need > budget:
        raise GeometryTooLarge(
            f"hair object {name!r} draws {n_points:,} points in {n_curves:,} curves: its GPU buffers would take "
            f"{need / 2 ** 30:.2f} GiB, over the {budget / 2 ** 30:.2f} GiB budget (about "
            f"{budget // geometry_bytes(1, 0):,} points). Show fewer strands or points in the viewport "
            "(e.g. the Curves' Density or a Resample Curves node) and render the full groom with Cycles")


def strand_parameters(curves, counts, mappings, redness):
    """(sigma (P, 3) or None, STRAND_MODIFIERS (P, M) or None) per point from the mapped attributes; a
    mapping whose attribute is missing (user mappings only) or has the wrong kind is ignored with a warning."""
    sigma, modifiers = None, {}
    for m in mappings:
        width = 3 if m.target == 'ABSORPTION' else 1
        values = _per_point(curves, m.attribute, counts, width, user=m.source is not None)
        if values is None:
            continue
        values = map_range(values, m.source, m.target_range)
        bad = ~np.all(np.isfinite(values), axis=1)
        if bad.any():
            warnings.warn(f"attribute {m.attribute!r} has {int(bad.sum())} of {len(bad)} point values that are NaN "
                          "or infinite: those points keep the look's value (fix the attribute or the node "
                          "that makes it)", ExtractionWarning, stacklevel=2)
        if m.target == 'MELANIN':
            mt = -np.log(np.maximum(1.0 - np.clip(values, 0.0, 1.0), 1e-4))
            sigma = (mt * ((1.0 - redness) * np.asarray(principled.EUMELANIN)
                           + redness * np.asarray(principled.PHEOMELANIN))).astype(np.float32)
        elif m.target == 'ABSORPTION':
            sigma = np.maximum(values, 0.0)
        else:
            v = values[:, 0]
            if m.target in OVERRIDE_LIMITS:                   # 0 keeps the look's value
                v = np.where(v > 0.0, np.clip(v, *OVERRIDE_LIMITS[m.target]), 0.0)
            elif not m.target.startswith('SHIFT'):            # scales of non-negative parameters
                v = np.maximum(v, 0.0)
            modifiers[m.target] = np.where(bad, NEUTRAL[m.target], v).astype(np.float32)
    if not modifiers:
        return sigma, None
    n = int(counts.sum())
    return sigma, np.stack([modifiers.get(t, np.full(n, d, np.float32)) for t, d in NEUTRAL.items()], -1)


def _per_point(curves, name, counts, width, user=False):
    """Attribute ``name`` as (P, width) per point (curve values repeated), or None when the Curves lack
    it (with a warning for a mapping the artist set up); a float drives all three absorption channels."""
    found = _attribute(curves, name)
    if found is None:
        if user and curves.attributes.get(name) is None:
            warnings.warn(f"attribute {name!r} not found on the hair: its mapping is ignored (check the name "
                          f"in the Attribute Mappings)", ExtractionWarning, stacklevel=3)
        return None
    values, domain = found
    values = np.broadcast_to(values[:, :width], (len(values), width))
    return np.repeat(values, counts, axis=0) if domain == 'CURVE' else values


def camera_view(camera, width, height):
    """(view_proj (4, 4), eye (4,), pixel_factor) of a camera object at a resolution."""
    import bpy
    dg = bpy.context.evaluated_depsgraph_get()
    proj = np.array(camera.calc_matrix_camera(dg, x=width, y=height, scale_x=1.0, scale_y=1.0))
    world = np.array(camera.matrix_world)
    view = np.linalg.inv(world)
    return view_from_matrices(view, proj, height)


def view_from_matrices(view, proj, height):
    """(view_proj, eye, pixel_factor) of any view/projection pair (perspective or orthographic)."""
    view = np.asarray(view, np.float64)
    proj = np.asarray(proj, np.float64)
    world = np.linalg.inv(view)
    perspective = abs(proj[3, 3]) < 0.5
    eye = np.append(world[:3, 3], 1.0) if perspective else np.append(world[:3, 2], 0.0)
    return proj @ view, eye, 1.0 / (abs(proj[1, 1]) * height)


# ---------------------------------------------------------------- world environment

def _upstream(socket):
    """(node, output socket) linked into ``socket`` through an unmuted link, or (None, None)."""
    links = [lk for lk in socket.links if not lk.is_muted]
    return (links[0].from_node, links[0].from_socket) if links else (None, None)


def environment_from_world(world):
    """(EnvMap, rotation R (3, 3) with d_img = R d_world, strength) of the light of the world's node tree.

    A World Output fed by a Background whose colour is one equirectangular Environment Texture of a float
    image (optionally turned by a Mapping node on Generated coordinates) is read directly: its pixels, the
    Mapping's rotation and the Background's strength.  Every other tree is baked by Cycles into a map
    (``world_bake``, docs/lighting.md).
    """
    if world is None or world.node_tree is None:
        raise ValueError("the scene has no world node tree: add a world (World properties > Use Nodes)")
    fast = _environment_texture(world.node_tree)
    if fast is not None:
        image, rotation, strength = fast
        return _image_environment(image), rotation, strength
    from . import world_bake
    return EnvMap.from_array(world_bake.baked_radiance(world)), np.eye(3), 1.0


def _environment_texture(tree):
    """(image, rotation, strength) when the active World Output is one Background <- Environment
    Texture [<- Mapping <- Generated] with nothing else in the way, else None."""
    outputs = [n for n in tree.nodes if n.bl_idname == 'ShaderNodeOutputWorld' and not n.mute]
    out = next((n for n in outputs if n.is_active_output), outputs[0] if outputs else None)
    if out is None:
        raise ValueError("the world has no World Output node: add one and connect a Background to it")
    background, _ = _upstream(out.inputs["Surface"])
    if (background is None or background.bl_idname != 'ShaderNodeBackground' or background.mute
            or background.inputs["Strength"].is_linked):
        return None
    tex, socket = _upstream(background.inputs["Color"])
    if (tex is None or tex.bl_idname != 'ShaderNodeTexEnvironment' or tex.mute or socket.name != "Color"
            or tex.projection != 'EQUIRECTANGULAR' or tex.image is None or not tex.image.is_float):
        return None
    rotation = _generated_rotation(tex.inputs["Vector"])
    if rotation is None:
        return None
    return tex.image, rotation, float(background.inputs["Strength"].default_value)


def _generated_rotation(vector):
    """The rotation R (d_img = R d_world) an Environment Texture's Vector input applies: identity
    unlinked or from Generated, a point Mapping's rotation (no location, unit scale) on Generated; else
    None (a bake follows what Blender does)."""
    from mathutils import Euler
    node, socket = _upstream(vector)
    if node is None or (node.bl_idname == 'ShaderNodeTexCoord' and socket.name == "Generated"):
        return np.eye(3)
    if node.bl_idname != 'ShaderNodeMapping' or node.mute or node.vector_type != 'POINT':
        return None
    inputs = node.inputs
    if (any(i.is_linked for i in inputs[1:]) or any(inputs["Location"].default_value)
            or tuple(inputs["Scale"].default_value) != (1.0, 1.0, 1.0)):
        return None
    source, socket = _upstream(inputs["Vector"])
    if source is None or source.bl_idname != 'ShaderNodeTexCoord' or socket.name != "Generated":
        return None
    return np.array(Euler(inputs["Rotation"].default_value, 'XYZ').to_matrix())


def image_radiance(img):
    """(H, W, channels) float32 pixels of a Blender image, rows top-down."""
    w, h = img.size
    if w == 0 or h == 0:
        raise ValueError(f"the environment image {img.name!r} has no pixels (missing file?)")
    a = np.empty(w * h * img.channels, np.float32)
    img.pixels.foreach_get(a)
    return a.reshape(h, w, img.channels)[::-1]


def _image_environment(img):
    return EnvMap.from_array(image_radiance(img))


def environment_file(path):
    """EnvMap of an environment image file: OpenEXR through its own reader, any other HDR image Blender
    reads (Radiance .hdr, ...) through Blender's image loader."""
    if not os.path.isfile(path):
        raise EnvMapError(f"environment file {path!r} does not exist: check the path or re-link the image")
    with open(path, "rb") as f:
        if f.read(4) == EXR_MAGIC:
            return EnvMap.from_file(path)
    import bpy
    try:
        img = bpy.data.images.load(path, check_existing=False)
    except RuntimeError as e:
        raise EnvMapError(f"{path!r} is not an image Blender can read ({e}): use an EXR or HDR file") from None
    try:
        if not img.is_float:
            raise EnvMapError(f"{path!r} holds 8-bit, display-referred colours, not linear radiance: use a "
                              "float HDR image (EXR or HDR)")
        return _image_environment(img)
    finally:
        bpy.data.images.remove(img)


def environment_from_studio_light(name, rotation_z=0.0, strength=1.0):
    """(EnvMap, rotation R with d_img = R d_world, strength) of a world studio light turned by rotation_z."""
    import bpy
    from mathutils import Euler
    light = next((s for s in bpy.context.preferences.studio_lights if s.type == 'WORLD' and s.name == name), None)
    if light is None:
        raise ValueError(f"no world studio light named {name!r}: pick one of Blender's studio lights")
    rotation = np.array(Euler((0.0, 0.0, float(rotation_z)), 'XYZ').to_matrix())
    return environment_file(light.path), rotation, float(strength)


def look_at(eye, target, up=(0.0, 0.0, 1.0)):
    """World -> camera view matrix looking from eye to target (camera looks down -Z)."""
    eye, target, up = (np.asarray(x, np.float64) for x in (eye, target, up))
    f = target - eye
    f /= np.linalg.norm(f)
    s = np.cross(f, up)
    s /= np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def perspective(fov_y, aspect, near, far):
    """OpenGL perspective projection."""
    f = 1.0 / math.tan(0.5 * fov_y)
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = f / aspect, f
    m[2, 2], m[2, 3] = (far + near) / (near - far), 2.0 * far * near / (near - far)
    m[3, 2] = -1.0
    return m
