"""The one GPU hair renderer: viewport, batch renders and tests all go through ``HairRenderer``.

Deferred layout (docs/platform.md §8): occluders (and, in the viewport, the scene's depth) go into the
depth buffer; a coverage pass sums every strand's optical depth; a G-buffer pass keeps the nearest
strand's camera-facing ribbon (tangent, major axis, position, per-strand overrides);
then one full-screen pass evaluates the closed forms of ``shaders/single_scattering.glsl`` and
``shaders/dual_scattering.glsl`` once per hair pixel and writes the R, TT, TRT and multiple-scattering
(MS) outputs to four float targets.  Self-shadowing and the hair counts of multiple scattering come
from per-light deep opacity maps (``opacity_maps``), rebuilt only when the groom or the lights' axes
and bandwidths change.  Parameters and lights live in one std140 uniform buffer, so a parameter edit
is a buffer update and a redraw; geometry is uploaded once per groom change.
"""
from __future__ import annotations

import dataclasses
import hashlib
import math

import numpy as np

from ...precompute import closed_form, dual_scattering, tables as tables_mod
from ...precompute.params import LOBES
from .geometry import NO_GROOM, VERTEX_CORE, VERTEX_STRANDS, GroomSummary, HairGeometry
from .gpu_util import compile_shader, read_rgba, require_context, rgba_texture, shader_source
from .opacity_maps import OPACITY_TEXTURES, Bounds, OpacityMaps, OpacityPasses, ShadowSettings

MAX_LIGHTS = 128
LOD_STRIDES = (4, 2)               # far hair: every k-th strand, k times its optical depth ("Thin Far Hair")
LOD_STRANDS_PER_PIXEL = 8.0        # ... while k x this many strands (estimated) share a pixel (bench/results/lod.md)
CLOSED_FORM_CONSTANTS = ("TT_WINDOW", "TT_KEPT_MIN")   # stated in closed_form.py, #defined for the shader
LOBE_BITS = {"R": 1, "TT": 2, "TRT": 4}
MULTIPLE_BIT, SHADOWS_BIT, MAPS_BIT, UPSAMPLE_BIT, DIRECTIONAL_BIT = 8, 16, 32, 64, 128   # SHADE_FLAGS bits
ECCENTRIC_BIT = 1024                            # eta*(phi_h) of elliptical fibres; without it eta* = eta
SEGMENT_CAP_BITS = {8: 0, 4: 256, 2: 512}       # the quality setting: most single-scattering segments
OUTPUTS = LOBES + ("MS",)
# G-buffer (six RGBA32F attachments, the most Blender's Python framebuffer takes, and coverage): tangent (w:
# 1 + d_b scale, > 0 marks hair), major axis (w: glint scale), per-lobe shift scales (w: caustic width
# scale), absorption override (rgb, < 0: none; w: IOR or 0), per-lobe width scales (w: eccentricity or 0),
# position (w: d_f scale).  The direction to the viewer is not stored: the shading passes take it from
# the position and u_eye, as the G-buffer pass does.
GBUFFER = ("gb_tangent", "gb_normal", "gb_shift", "gb_sigma", "gb_width", "gb_position", "gb_coverage")
OPACITY = tuple("om_" + name for name in OPACITY_TEXTURES)
OPAQUE_TAU = 80.0                   # optical depth of a fully covered pixel: 1 - exp(-80) = 1 in float32
UBO_STRUCT = f"""
struct HairUBO {{
  vec4 alpha_sm;
  vec4 beta_eta;
  vec4 sigma_a;
  vec4 ecc_kg_wc_de;
  vec4 dhm_df_db;
  ivec4 counts;
  vec4 light_axis_lam[{MAX_LIGHTS}];
  vec4 light_amp[{MAX_LIGHTS}];
}};
"""
UBO_FLOATS = 4 * (6 + 2 * MAX_LIGHTS)


@dataclasses.dataclass
class Counters:
    """What the renderer did: tests assert that a parameter edit only updates the uniform buffer."""
    shader_compiles: int = 0
    table_uploads: int = 0
    batch_builds: int = 0
    uniform_updates: int = 0
    shadow_builds: int = 0
    frames: int = 0


def pack_uniforms(prm, lights, chunk=0) -> np.ndarray:
    """The std140 HairUBO as float32 for at most MAX_LIGHTS lights, the light count and the chunk index
    (0: the first pass over the G-buffer, which writes alpha; later ones add colour) bit-exact in the
    counts row."""
    n = len(lights.lam)
    if n > MAX_LIGHTS:
        raise ValueError(f"{n} lights exceed one uniform buffer's {MAX_LIGHTS}: pass them in chunks")
    u = np.zeros(UBO_FLOATS, np.float32)
    u[0:4] = (prm.alpha_R, prm.alpha_TT, prm.alpha_TRT, prm.s_M)
    u[4:8] = (prm.beta_R, prm.beta_TT, prm.beta_TRT, prm.eta)
    u[8:11] = np.asarray(prm.sigma_a, np.float32).reshape(3)
    u[12:16] = (prm.ecc, prm.k_G, prm.w_c, prm.d_eta_star)
    u[16:20] = (prm.dh_M, prm.d_f, prm.d_b, 0.0)
    u[20:24].view(np.int32)[:] = (n, chunk, 0, 0)
    base = 24
    axis_lam = u[base:base + 4 * MAX_LIGHTS].reshape(MAX_LIGHTS, 4)
    axis_lam[:n, :3] = lights.axes
    axis_lam[:n, 3] = lights.lam
    amp = u[base + 4 * MAX_LIGHTS:].reshape(MAX_LIGHTS, 4)
    amp[:n, :3] = lights.amp
    return u


def segment_cap(flags) -> int:
    """The single-scattering segment cap a variant's SHADE_FLAGS carry."""
    return next((cap for cap, bit in SEGMENT_CAP_BITS.items() if bit and flags & bit), 8)


def _glsl_float(x: float) -> str:
    s = repr(float(x))
    return s if ("." in s or "e" in s) else s + ".0"


def table_axis_defines() -> str:
    """#defines of every table axis (lo, hi, n) from precompute.tables.LAYOUT, for shaders/tables.glsl."""
    lines = []
    for name, (x, y, _) in tables_mod.LAYOUT.items():
        for tag, axis in (("X", x), ("Y", y)):
            lines.append(f"#define TABLE_AXES_{name}_{tag} vec3({_glsl_float(axis.lo)}, "
                         f"{_glsl_float(axis.hi)}, {_glsl_float(axis.n)})")
    return "\n".join(lines) + "\n"


def closed_form_defines() -> str:
    """#defines of the closed form's constants that only Python states (precompute/closed_form.py)."""
    return "".join(f"#define {name} {_glsl_float(getattr(closed_form, name))}\n"
                   for name in CLOSED_FORM_CONSTANTS)


def _ribbon_indices(offsets: np.ndarray) -> np.ndarray:
    """Two triangles per segment of each curve, over two ribbon vertices per point."""
    starts, ends = offsets[:-1], offsets[1:]
    counts = np.maximum(ends - starts - 1, 0)
    seg = np.repeat(starts, counts) + (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts))
    a, b = 2 * seg, 2 * seg + 2
    return np.stack([a, a + 1, b, a + 1, b + 1, b], -1).reshape(-1, 3).astype(np.int32)


def beauty(images, gains=(1.0, 1.0, 1.0, 1.0)):
    """Gain-weighted R + TT + TRT + MS with the common alpha: (H, W, 4) premultiplied."""
    out = images["R"].copy()
    out[..., :3] *= gains[0]
    for t, g in zip(OUTPUTS[1:], gains[1:]):
        out[..., :3] += g * images[t][..., :3]
    return out


class HairRenderer:
    """Offscreen deferred hair renderer (background or viewport GPU context)."""

    def __init__(self, tabs, shadow_settings=ShadowSettings(), ms_half_rate=True, cull_fraction=0.0,
                 segment_cap=8):
        require_context()
        import gpu
        needed = len(tables_mod.LAYOUT) + len(GBUFFER) + len(OPACITY) + 1
        if gpu.capabilities.max_textures_frag_get() < needed:
            raise RuntimeError(f"this GPU binds {gpu.capabilities.max_textures_frag_get()} textures per fragment "
                               f"shader; the hair shading pass needs {needed}: use a GPU/driver with more")
        self.counters = Counters()
        self.shadow_settings = shadow_settings.validated()
        self._tables = tabs
        self._gbuffer_shaders = {strands: self._compile_ribbons(
            "hair G-buffer" + (" with strand parameters" if strands else ""), ("gbuffer_frag.glsl",),
            ("o_tangent", "o_normal", "o_shift", "o_sigma", "o_width", "o_position"), strands)
            for strands in (False, True)}
        self._coverage_shader = self._compile_ribbons("hair coverage", ("view_depth.glsl", "coverage_frag.glsl"),
                                                      ("o_tau",), False)
        self._occluder_shader = self._compile_occluder()
        self._depth_prime_shader = self._compile_fullscreen("depth prime", "depth_prime_frag.glsl",
                                                            ("u_scene_depth",), (), ("o_tau",), True)
        self._composite_shader = self._compile_fullscreen("composite", "composite_frag.glsl",
                                                          ("u_r", "u_tt", "u_trt", "u_ms"), ("u_lobes",),
                                                          ("o_color",))
        self._occluders = None
        self._occluder_digest = None    # content hash of the occluder triangles (the maps follow it)
        self._resting_shader = gpu.shader.from_builtin('UNIFORM_COLOR')
        self._opacity_passes = OpacityPasses(self._compile, MAX_LIGHTS)
        self._variants = {}             # the default look's two passes, compiled now so GLSL errors show at once
        self._variant("ms_half_frag.glsl", MULTIPLE_BIT | SHADOWS_BIT | MAPS_BIT)
        self._variant("shade_frag.glsl", sum(LOBE_BITS.values()) | SHADOWS_BIT | MAPS_BIT | UPSAMPLE_BIT)
        self.ms_half_rate = ms_half_rate
        self.cull_fraction = cull_fraction
        self.segment_cap = segment_cap  # quality: most quadrature segments of R, TT, TRT (8, 4 or 2)
        self.light_report = None
        self.last_flags = None          # SHADE_FLAGS of the last shading pass (which variant ran)
        self._textures = {name: rgba_texture(t["array"]) for name, t in self._tables.texture_layout().items()}
        self._no_maps = {name: gpu.types.GPUTexture((1, 1), format='R32F' if name == "om_depth" else 'RGBA32F')
                         for name in OPACITY}
        self._no_shadow_ubo = gpu.types.GPUUniformBuf(np.zeros(4 * (4 + 3 * MAX_LIGHTS), np.float32))
        self.counters.table_uploads += 1
        self._ubos = []                 # one HairUBO per MAX_LIGHTS lights
        self._prepared = (None, None)   # (lights, cull fraction, kept, merged, dropped): a parameter edit
                                        # re-uses the culled and merged set of the same lights
        self._lighting = None           # (params, lights, lobes, multiple, shadows, directional) of the buffers
        self._batches = {}
        self._bounds = {}
        self._lod_batches = {}          # key -> {k: batch of every k-th strand}
        self.thin_far_hair = False      # draw far hair from every k-th strand (LOD_STRIDES)
        self.last_stride = 1            # the strand stride of the last frame
        self._last_eye = (0.0, 0.0, 1.0, 0.0)   # the eye of the last frame (read_gbuffer's views)
        self._summaries = {}            # key -> GroomSummary
        self._strand_formats = {}       # key -> whether its vertices carry the per-strand parameters
        self.ms_skipped = {}            # key -> ms_weight of the objects whose MS pass the last frame skipped
        self._ms_weights = {}           # worst-case HairParams -> ms_weight
        self._versions = {}
        self._maps = {}
        self._targets = {}
        from gpu_extras.batch import batch_for_shader
        self._fullscreen = batch_for_shader(self._composite_shader, 'TRIS',
                                            {"a_corner": [(-1.0, -1.0), (3.0, -1.0), (-1.0, 3.0)]})
        self._gpu = gpu

    # ---------------------------------------------------------------- shaders

    def _compile_ribbons(self, name, fragments, outputs, strands):
        """A shader over the strand ribbons (shaders/gbuffer_vert.glsl) with the given fragment stage, over
        the full vertex (``strands``, with STRAND_PARAMETERS defined) or its geometry only."""
        import gpu
        info = gpu.types.GPUShaderCreateInfo()
        info.push_constant('MAT4', "u_view_proj")
        info.push_constant('VEC4', "u_eye")
        info.push_constant('VEC4', "u_pixel")
        for slot, (attr, length) in enumerate(VERTEX_CORE + (VERTEX_STRANDS if strands else ())):
            info.vertex_in(slot, 'FLOAT' if length == 1 else f'VEC{length}', attr)
        io = gpu.types.GPUStageInterfaceInfo("hair_ribbon_io" + ("_strands" if strands else ""))
        varyings = (('VEC3', "v_tan"), ('VEC3', "v_nrm"), ('VEC3', "v_pos"), ('VEC2', "v_footprint"))
        if strands:
            varyings += (('VEC4', "v_sigma"), ('VEC3', "v_shift"), ('VEC3', "v_width"), ('VEC2', "v_optics"),
                         ('VEC4', "v_scatter"))
        for kind, var in varyings:
            io.smooth(kind, var)
        info.vertex_out(io)
        return self._compile(name, info, outputs, "gbuffer_vert.glsl", fragments,
                             "#define STRAND_PARAMETERS\n" if strands else "")

    def _compile(self, name, info, outputs, vertex, fragments, prefix=""):
        """Finish a create-info (outputs: names of VEC4s or (type, name) pairs; the vertex file; the
        fragment files; both stages after ``prefix``), compile and count it."""
        for slot, out in enumerate(outputs):
            kind, out = out if isinstance(out, tuple) else ('VEC4', out)
            info.fragment_out(slot, kind, out)
        info.vertex_source(prefix + shader_source(vertex))
        info.fragment_source(prefix + shader_source(*fragments))
        self.counters.shader_compiles += 1
        return compile_shader(name, info)

    def _compile_occluder(self):
        import gpu
        info = gpu.types.GPUShaderCreateInfo()
        info.push_constant('MAT4', "u_view_proj")
        info.vertex_in(0, 'VEC3', "a_pos")
        return self._compile("occluder", info, ("o_tau",), "occluder_vert.glsl", ("occluder_frag.glsl",))

    def _compile_fullscreen(self, name, fragment, samplers, vec4_constants, outputs, writes_depth=False):
        """A full-screen-triangle shader with the given samplers, vec4 push constants and outputs."""
        import gpu
        info = gpu.types.GPUShaderCreateInfo()
        for slot, sampler in enumerate(samplers):
            info.sampler(slot, 'FLOAT_2D', sampler)
        for constant in vec4_constants:
            info.push_constant('VEC4', constant)
        info.vertex_in(0, 'VEC2', "a_corner")
        if writes_depth:
            info.depth_write('ANY')
        return self._compile(name, info, outputs, "fullscreen_vert.glsl", (fragment,))

    def _variant(self, main, flags):
        """The shading pass ``main`` compiled for SHADE_FLAGS = flags (lobe bits, MS, shadows, maps,
        upsampled MS): code a frame does not need is not in its shader (llvmpipe, like many GPUs, pays for
        branches not taken).  Compiled once per (main, flags) and cached."""
        key = (main, flags)
        if key not in self._variants:
            outputs = ("o_ms_half",) if main == "ms_half_frag.glsl" else ("o_r", "o_tt", "o_trt", "o_ms")
            self._variants[key] = self._compile_shading(f"hair shading {main} flags {flags}", main, outputs, flags)
        return self._variants[key]

    def _compile_shading(self, name, main, outputs, flags):
        """A shading pass: the closed-form library with the fragment main ``main``."""
        import gpu
        info = gpu.types.GPUShaderCreateInfo()
        info.typedef_source(UBO_STRUCT + self._opacity_passes.struct)
        info.uniform_buf(0, "HairUBO", "hair")
        info.uniform_buf(1, "ShadowUBO", "shadow")
        info.push_constant('VEC4', "u_eye")
        for slot, sampler in enumerate(["tex_" + n for n in tables_mod.LAYOUT] + list(GBUFFER) + list(OPACITY)
                                       + ["u_ms_half"]):
            info.sampler(slot, 'FLOAT_2D', sampler)
        info.vertex_in(0, 'VEC2', "a_corner")
        return self._compile(name, info, outputs, "fullscreen_vert.glsl",
                             ("gaussians.glsl", "marschner.glsl", "tables.glsl", "single_scattering.glsl",
                              "opacity.glsl", "dual_scattering.glsl", "view_depth.glsl", "gbuffer_read.glsl",
                              main),
                             table_axis_defines() + closed_form_defines() + f"#define SHADE_FLAGS {int(flags)}\n"
                             f"#define SEGMENT_CAP {segment_cap(flags)}\n")

    # ---------------------------------------------------------------- state updates

    def set_lighting(self, prm, lights, lobes=LOBES, multiple=True, shadows=True) -> None:
        """Hair parameters, SRBF lights (or directional ones, lam = 0) and the single-scattering lobes /
        multiple scattering / shadow switches: one uniform-buffer update per MAX_LIGHTS lights, nothing
        else (opacity maps follow at the next render, and only when the lights' axes or bandwidths
        changed).  More than MAX_LIGHTS lights shade in several passes over one G-buffer, single
        scattering only.  The weakest lights holding ``cull_fraction`` of the power are dropped first and
        near-duplicates merged (SRBFLights.merged); ``light_report`` = (kept, given, dropped power
        fraction, merged count)."""
        prm.validate()
        directional = np.asarray(lights.lam) == 0.0
        if directional.any() and not directional.all():
            raise ValueError("a light set is either directional (every lam = 0) or SRBF (every lam > 0)")
        directional = bool(directional.any())
        if self._prepared[0] is not lights or self._prepared[1] != self.cull_fraction:
            kept, dropped = lights.culled(self.cull_fraction)
            self._prepared = (lights, self.cull_fraction, *kept.merged(), dropped)
        kept, merged, dropped = self._prepared[2:]
        if (multiple or shadows) and (len(kept) > MAX_LIGHTS or directional):
            raise ValueError(f"multiple scattering and shadows take at most {MAX_LIGHTS} SRBF lights, got "
                             f"{len(kept)} {'directional' if directional else 'SRBF'} lights: fit fewer "
                             f"SRBF lights or switch both off")
        self.light_report = (len(kept), len(lights.lam), dropped, merged)
        self._lighting = (prm, kept, tuple(lobes), bool(multiple), bool(shadows), directional)
        chunks = [pack_uniforms(prm, kept[k:k + MAX_LIGHTS], k // MAX_LIGHTS)
                  for k in range(0, max(len(kept), 1), MAX_LIGHTS)]
        for k, data in enumerate(chunks):
            if k < len(self._ubos):
                self._ubos[k].update(data)
            else:
                self._ubos.append(self._gpu.types.GPUUniformBuf(data))
        del self._ubos[len(chunks):]
        self.counters.uniform_updates += 1

    def set_geometry(self, geom: HairGeometry, key=None) -> None:
        """Upload a groom under ``key`` (one per hair object): two ribbon vertices per point, two
        triangles per segment; the per-strand parameters only when it has any."""
        gpu = self._gpu
        n = len(geom.positions)
        strands = geom.strand_parameters
        fmt = gpu.types.GPUVertFormat()
        for name, length in VERTEX_CORE + (VERTEX_STRANDS if strands else ()):
            fmt.attr_add(id=name, comp_type='F32', len=length, fetch_mode='FLOAT')
        vbo = gpu.types.GPUVertBuf(fmt, 2 * n)

        def doubled(a):
            return np.repeat(np.ascontiguousarray(a, np.float32), 2, axis=0)

        vbo.attr_fill("a_pos", doubled(geom.positions))
        vbo.attr_fill("a_tan", doubled(geom.tangents))
        vbo.attr_fill("a_nrm", doubled(geom.normals))
        vbo.attr_fill("a_side", np.tile(np.array([-1.0, 1.0], np.float32), n))
        vbo.attr_fill("a_radius", doubled(geom.radius))
        if strands:
            for name, values in (("a_sigma", geom.sigma), ("a_shift", geom.shift), ("a_width", geom.width),
                                 ("a_optics", geom.optics), ("a_scatter", geom.scatter)):
                vbo.attr_fill(name, doubled(values))
        self._strand_formats[key] = strands
        offsets = np.asarray(geom.offsets, np.int64)
        tris = _ribbon_indices(offsets)
        self._batches[key] = None if len(tris) == 0 else gpu.types.GPUBatch(
            type='TRIS', buf=vbo, elem=gpu.types.GPUIndexBuf(type='TRIS', seq=tris))
        curve_of_tri = np.repeat(np.repeat(np.arange(len(offsets) - 1), np.maximum(np.diff(offsets) - 1, 0)), 2)
        self._lod_batches[key] = {k: gpu.types.GPUBatch(type='TRIS', buf=vbo, elem=gpu.types.GPUIndexBuf(
            type='TRIS', seq=tris[curve_of_tri % k == 0])) for k in LOD_STRIDES if np.any(curve_of_tri % k == 0)}
        self._bounds[key] = Bounds.of(np.asarray(geom.positions, np.float64), np.asarray(geom.radius, np.float64))
        self._summaries[key] = GroomSummary.of(geom)
        self._versions[key] = self._versions.get(key, 0) + 1
        self.counters.batch_builds += 1

    def drop_geometry(self, key) -> None:
        """Forget a groom (object deleted or look disabled) and its opacity maps."""
        for table in (self._batches, self._lod_batches, self._bounds, self._maps, self._summaries,
                      self._strand_formats, self.ms_skipped):
            table.pop(key, None)

    def opacity_maps(self, key=None):
        """The groom's opacity maps for the current lights, rebuilt when stale; None without a groom."""
        batch = self._batches.get(key)
        if batch is None or self._lighting is None:
            return None
        lights = self._lighting[1]
        state = (self._versions[key], np.asarray(lights.axes, np.float32).tobytes(),
                 np.asarray(lights.lam, np.float32).tobytes(), self.shadow_settings, self._occluder_digest)
        maps = self._maps.get(key)
        if maps is None:
            maps = self._maps[key] = OpacityMaps(self._opacity_passes)
        if maps.key != state:
            self._neutral_state()
            maps.build(batch, self._bounds[key], lights, self.shadow_settings, self._fullscreen, self._occluders)
            self._park()
            maps.key = state
            self.counters.shadow_builds += 1
        return maps

    def set_occluders(self, triangles) -> None:
        """Opaque meshes that hide hair (world-space triangles (T, 3, 3)): they render as holdouts and
        shadow the hair (the opacity maps are rebuilt when the triangles change)."""
        from gpu_extras.batch import batch_for_shader
        tri = np.ascontiguousarray(triangles, np.float32).reshape(-1, 3)
        digest = hashlib.sha1(tri.tobytes()).digest()
        if digest == self._occluder_digest:
            return
        self._occluder_digest = digest
        self._occluders = None if len(tri) == 0 else batch_for_shader(self._occluder_shader, 'TRIS',
                                                                     {"a_pos": tri})

    # ---------------------------------------------------------------- passes

    def _target(self, key, width, height, n_colour, depth, shared_depth=None):
        """(framebuffer, colour textures, depth texture or None) cached per size; depth=True makes a
        depth texture, or shared_depth attaches an existing one."""
        k = (key, width, height)
        if k not in self._targets:
            gpu = self._gpu
            colours = tuple(gpu.types.GPUTexture((width, height), format='RGBA32F') for _ in range(n_colour))
            depth_tex = shared_depth if shared_depth is not None else (
                gpu.types.GPUTexture((width, height), format='DEPTH_COMPONENT32F') if depth else None)
            fb = gpu.types.GPUFrameBuffer(depth_slot=depth_tex, color_slots=colours)
            self._targets[k] = (fb, colours, depth_tex)
        return self._targets[k]

    def _neutral_state(self):
        """The state every pass assumes, whatever the caller left set (Blender's viewport, another add-on,
        a render engine): no face culling, every colour channel written, no scissor (inherited front-face
        culling or an alpha write mask leaves the frame empty, back-face culling drops half the ribbons),
        and a live shader bound (``_park``)."""
        gpu = self._gpu
        gpu.state.face_culling_set('NONE')
        gpu.state.color_mask_set(True, True, True, True)
        gpu.state.scissor_test_set(False)
        self._park()

    def _park(self):
        """Bind Blender's built-in UNIFORM_COLOR shader, which outlives every renderer.  Blender skips a
        bind when the context's shader pointer equals the new one, and that pointer dangles after a bound
        shader is freed: a new shader of ours allocated at the freed address then never got bound, and its
        pass ran the freed program (empty frames in a third of the tries, tests/blender/test_render.py).
        Parking before and after our passes means neither can happen."""
        self._resting_shader.bind()

    def _bind_shading(self, shader, gbuffer, eye, maps, chunk=0):
        """Uniform buffers, the eye, tables, G-buffer and opacity maps (or stand-ins) of a shading pass."""
        shader.bind()
        shader.uniform_block("hair", self._ubos[chunk])
        shader.uniform_float("u_eye", [float(x) for x in eye])
        for name, tex in self._textures.items():
            shader.uniform_sampler("tex_" + name, tex)
        for name, tex in zip(GBUFFER, gbuffer):
            shader.uniform_sampler(name, tex)
        if maps is not None:
            maps.bind(shader)
        else:
            shader.uniform_block("shadow", self._no_shadow_ubo)
            for name, tex in self._no_maps.items():
                shader.uniform_sampler(name, tex)

    def multiple_needed(self, key=None) -> bool:
        """Whether the groom ``key`` needs its multiple-scattering pass: dual_scattering.ms_weight of its
        least absorbing strand and largest density scales is at least MS_OBJECT_SKIP (below it the MS layer
        stays under 1 % of the single scattering: bench/results/ms_skip.md); skipped keys are listed in
        ``ms_skipped`` with their weight."""
        prm = self._lighting[0]
        groom = self._summaries.get(key, NO_GROOM)
        least = groom.least_sigma if groom.least_sigma is not None else np.inf
        worst = dataclasses.replace(prm, d_f=min(prm.d_f * groom.d_f_scale, 1.0),
                                    d_b=min(prm.d_b * groom.d_b_scale, 1.0),
                                    sigma_a=tuple(np.minimum(prm.sigma(), least)))
        if worst not in self._ms_weights:
            if len(self._ms_weights) > 256:
                self._ms_weights.clear()
            self._ms_weights[worst] = dual_scattering.ms_weight(worst, self._tables)
        weight = self._ms_weights[worst]
        if weight < dual_scattering.MS_OBJECT_SKIP:
            self.ms_skipped[key] = weight
            return False
        self.ms_skipped.pop(key, None)
        return True

    def _shade(self, gbuffer, width, height, eye, maps=None, multiple=None, eccentric=True):
        """Full-screen closed-form passes over G-buffer textures seen from ``eye`` (as in ``render``) ->
        (framebuffer, R/TT/TRT/MS textures).  With ``ms_half_rate`` multiple scattering runs first on 2x2
        blocks and is upsampled."""
        if not self._ubos:
            raise RuntimeError("set_lighting() must be called before rendering")
        gpu = self._gpu
        self._neutral_state()
        gpu.state.depth_test_set('NONE')
        gpu.state.blend_set('NONE')
        _, _, lobes, lit_multiple, shadows, directional = self._lighting
        multiple = lit_multiple if multiple is None else multiple
        if self.segment_cap not in SEGMENT_CAP_BITS:
            raise ValueError(f"segment cap {self.segment_cap!r} must be one of 8, 4, 2 (the quality setting)")
        common = ((SHADOWS_BIT if shadows else 0) | (MAPS_BIT if maps is not None else 0) |
                  (DIRECTIONAL_BIT if directional else 0) | (ECCENTRIC_BIT if eccentric else 0))
        flags = (sum(LOBE_BITS[t] for t in lobes) | common | (MULTIPLE_BIT if multiple else 0) |
                 SEGMENT_CAP_BITS[self.segment_cap])
        ms_half = None
        if multiple and self.ms_half_rate:
            hw, hh = (width + 1) // 2, (height + 1) // 2
            fb, (ms_half,), _ = self._target("ms_half", hw, hh, 1, False)
            with fb.bind():
                gpu.state.viewport_set(0, 0, hw, hh)
                fb.clear(color=(0.0, 0.0, 0.0, 0.0))
                shader = self._variant("ms_half_frag.glsl", (common & ~ECCENTRIC_BIT) | MULTIPLE_BIT)
                self._bind_shading(shader, gbuffer, eye, maps)
                self._fullscreen.draw(shader)
            flags = (flags & ~MULTIPLE_BIT) | UPSAMPLE_BIT
        fb, colours, _ = self._target("shade", width, height, len(OUTPUTS), False)
        with fb.bind():
            gpu.state.viewport_set(0, 0, width, height)
            fb.clear(color=(0.0, 0.0, 0.0, 0.0))
            shader = self._variant("shade_frag.glsl", flags)
            self.last_flags = flags
            for chunk in range(len(self._ubos)):          # later chunks add their lights' colour
                gpu.state.blend_set('ADDITIVE_PREMULT' if chunk else 'NONE')
                self._bind_shading(shader, gbuffer, eye, maps, chunk)
                if ms_half is not None:
                    shader.uniform_sampler("u_ms_half", ms_half)
                self._fullscreen.draw(shader)
            gpu.state.blend_set('NONE')
        self._park()
        self.counters.frames += 1
        return fb, colours

    @staticmethod
    def _read(fb, width, height):
        with fb.bind():
            return {t: read_rgba(fb, width, height, slot)[::-1] for slot, t in enumerate(OUTPUTS)}

    def _draw_ribbons(self, shader, batch, view_proj, eye, pixel_factor, stride=1):
        """view_proj as the column-major list uniform_float takes; ``stride`` scales the optical depth of a
        batch of every stride-th strand."""
        shader.bind()
        shader.uniform_float("u_view_proj", view_proj)
        shader.uniform_float("u_eye", [float(x) for x in eye])
        shader.uniform_float("u_pixel", [float(pixel_factor), float(stride), 0.0, 0.0])
        batch.draw(shader)

    def strand_stride(self, key, eye, pixel_factor):
        """With ``thin_far_hair``: the largest k of LOD_STRIDES with k x LOD_STRANDS_PER_PIXEL strands per
        pixel, estimated as the strand count over the area of the groom's bounding disc in pixels (half of
        it covered); else 1."""
        bounds = self._bounds.get(key)
        if not self.thin_far_hair or bounds is None:
            return 1
        centre = np.asarray(bounds.centre)
        depth = float(np.linalg.norm(np.asarray(eye[:3]) - centre)) if eye[3] > 0.5 else 1.0
        pixel = 2.0 * pixel_factor * max(depth, 1e-6)                  # world size of a pixel at the groom
        covered = 0.5 * math.pi * (bounds.radius / pixel) ** 2
        per_pixel = self._summaries.get(key, NO_GROOM).n_curves / max(covered, 1.0)
        return next((k for k in LOD_STRIDES if k in self._lod_batches.get(key, {})
                     and per_pixel >= k * LOD_STRANDS_PER_PIXEL), 1)

    def render(self, view_proj, eye, width, height, pixel_factor, key=None):
        """Render the groom ``key``: view_proj (4, 4) world -> clip, eye (4,) = (camera position, 1) or
        (direction towards the camera, 0) for orthographic views, pixel_factor = 1 / (P[1][1] H).
        Returns {'R', 'TT', 'TRT', 'MS': (H, W, 4) premultiplied linear RGBA, rows top-down}, alpha the
        hair's coverage: colour and alpha 0 where no hair is, the occluders being holdouts."""
        fb, _ = self.render_textures(view_proj, eye, width, height, pixel_factor, key)
        return self._read(fb, width, height)

    def render_textures(self, view_proj, eye, width, height, pixel_factor, key=None, scene_depth=None):
        """The passes of ``render`` without the read-back: (framebuffer, (R, TT, TRT, MS) textures).
        ``scene_depth`` (an R32F texture of the viewport's depth) hides the hair behind the scene."""
        gpu = self._gpu
        self._neutral_state()
        batch = self._batches.get(key)
        view_proj = np.asarray(view_proj, np.float32).T.ravel().tolist()      # column-major for the GPU
        fb, gbuffer, depth = self._target("gbuffer", width, height, len(GBUFFER) - 1, True)
        cov_fb, (coverage,), _ = self._target("coverage", width, height, 1, False, depth)
        with fb.bind():
            gpu.state.viewport_set(0, 0, width, height)
            fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
        with cov_fb.bind():
            gpu.state.viewport_set(0, 0, width, height)
            cov_fb.clear(color=(0.0, 0.0, 0.0, 0.0))
            gpu.state.depth_mask_set(True)
            gpu.state.blend_set('NONE')
            if scene_depth is not None:         # depth of the viewport's scene, no holdout mark
                gpu.state.depth_test_set('ALWAYS')
                self._depth_prime_shader.bind()
                self._depth_prime_shader.uniform_sampler("u_scene_depth", scene_depth)
                self._fullscreen.draw(self._depth_prime_shader)
            if self._occluders is not None:     # occluder depth and holdout mark
                gpu.state.depth_test_set('LESS_EQUAL')
                self._occluder_shader.bind()
                self._occluder_shader.uniform_float("u_view_proj", view_proj)
                self._occluders.draw(self._occluder_shader)
        self.last_stride = self.strand_stride(key, eye, pixel_factor) if batch is not None else 1
        if self.last_stride > 1:
            batch = self._lod_batches[key][self.last_stride]
        if batch is not None:
            with cov_fb.bind():                 # summed optical depth of every strand before the occluders
                gpu.state.viewport_set(0, 0, width, height)
                gpu.state.depth_test_set('LESS_EQUAL')
                gpu.state.depth_mask_set(False)
                gpu.state.blend_set('ADDITIVE_PREMULT')
                self._draw_ribbons(self._coverage_shader, batch, view_proj, eye, pixel_factor, self.last_stride)
            with fb.bind():                     # nearest strand per pixel
                gpu.state.viewport_set(0, 0, width, height)
                gpu.state.depth_test_set('LESS_EQUAL')
                gpu.state.depth_mask_set(True)
                gpu.state.blend_set('NONE')
                self._draw_ribbons(self._gbuffer_shaders[self._strand_formats[key]], batch, view_proj, eye,
                                   pixel_factor, self.last_stride)
        gpu.state.depth_test_set('NONE')
        gpu.state.depth_mask_set(False)
        if self._lighting is None:
            raise RuntimeError("set_lighting() must be called before rendering")
        prm, _, _, multiple, shadows, _ = self._lighting
        multiple = multiple and self.multiple_needed(key)
        maps = self.opacity_maps(key) if (multiple or shadows) else None
        eccentric = prm.ecc != 1.0 or self._summaries.get(key, NO_GROOM).eccentric
        self._last_eye = tuple(float(x) for x in eye)
        return self._shade(tuple(gbuffer) + (coverage,), width, height, eye, maps, multiple, eccentric)

    def composite(self, textures, gains=(1.0, 1.0, 1.0, 1.0)) -> None:
        """Blend R, TT, TRT, MS textures (times per-output gains) over the bound framebuffer (the viewport)."""
        gpu = self._gpu
        shader = self._composite_shader
        self._neutral_state()
        gpu.state.blend_set('ALPHA_PREMULT')
        gpu.state.depth_test_set('NONE')
        shader.bind()
        for name, tex in zip(("u_r", "u_tt", "u_trt", "u_ms"), textures):
            shader.uniform_sampler(name, tex)
        shader.uniform_float("u_lobes", [float(g) for g in gains])
        self._fullscreen.draw(shader)
        gpu.state.blend_set('NONE')
        self._park()

    def read_gbuffer(self, width, height):
        """The last frame's G-buffer at (width, height): {name without 'gb_': (H, W, 4)}, rows top-down,
        with the 'view' (the unit direction to the viewer the shading passes derive) added."""
        fb, _, _ = self._target("gbuffer", width, height, len(GBUFFER) - 1, True)
        cov_fb, _, _ = self._target("coverage", width, height, 1, False)
        with fb.bind():
            out = {name[3:]: read_rgba(fb, width, height, slot)[::-1] for slot, name in enumerate(GBUFFER[:-1])}
        with cov_fb.bind():
            out["coverage"] = read_rgba(cov_fb, width, height, 0)[::-1]
        eye, pos = np.asarray(self._last_eye, np.float32), out["position"][..., :3]
        wo = eye[:3] - pos if eye[3] > 0.5 else np.broadcast_to(eye[:3], pos.shape)
        out["view"] = np.concatenate([wo / np.maximum(np.linalg.norm(wo, axis=-1, keepdims=True), 1e-30),
                                      np.zeros(wo.shape[:-1] + (1,), np.float32)], -1)
        return out

    def shade_gbuffer(self, tangent, normal, view, sigma=None, shift=None, width=None, optics=None, scatter=None):
        """Run the shading pass (no opacity maps: V = 1, n = 0) on a G-buffer given as arrays, rows top-down:
        tangent, major axis, direction to the viewer (H, W, 3); absorption override (H, W, 4: rgb, weight),
        shift and width scales per lobe (H, W, 3 each), optics overrides (H, W, 2: IOR or 0, eccentricity
        or 0) and scattering scales (H, W, 4: glint, caustic width, d_f, d_b); every pixel a fully
        covered hair pixel.  The views come from an eye at the origin and positions -view.  The
        shader-vs-numpy tests drive it."""
        h, w = tangent.shape[:2]

        def given(a, fill, n):
            return np.broadcast_to(np.asarray(fill, np.float32), (h, w, n)) if a is None else np.asarray(a, np.float32)

        sigma, shift, width = given(sigma, 0.0, 4), given(shift, 1.0, 3), given(width, 1.0, 3)
        optics, scatter = given(optics, 0.0, 2), given(scatter, 1.0, 4)

        def texture(xyz, w_channel):
            return rgba_texture(np.concatenate([np.asarray(xyz, np.float32)[..., :3],
                                                np.asarray(w_channel, np.float32)[..., None]], -1)[::-1])

        textures = (texture(tangent, 1.0 + scatter[..., 3]), texture(normal, scatter[..., 0]),
                    texture(shift, scatter[..., 1]),
                    texture(np.where(sigma[..., 3:] > 0.5, sigma[..., :3], -1.0), optics[..., 0]),
                    texture(width, optics[..., 1]), texture(-np.asarray(view, np.float32), scatter[..., 2]),
                    texture(np.pad(np.full((h, w, 1), OPAQUE_TAU), ((0, 0), (0, 0), (0, 2))), np.zeros((h, w))))
        return self._read(self._shade(textures, w, h, (0.0, 0.0, 0.0, 1.0))[0], w, h)
