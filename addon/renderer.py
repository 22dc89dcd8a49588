"""The one GPU hair renderer: viewport, batch renders and tests all go through ``HairRenderer``.

Deferred layout (PLATFORM.md §8): occluders (and, in the viewport, the scene's depth) go into the
depth buffer; a coverage pass sums every strand's optical depth; a G-buffer pass keeps the nearest
strand's camera-facing ribbon (tangent, major axis, direction to the viewer, per-strand overrides);
then one full-screen pass evaluates the closed form of ``shaders/single_scattering.glsl`` once per
hair pixel and writes the R, TT and TRT lobes to three float targets.  Parameters and lights live in one std140 uniform buffer,
so a parameter edit is a buffer update and a redraw; geometry is uploaded once per groom change.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..precompute import tables as tables_mod
from ..precompute.params import LOBES
from .gpu_util import compile_shader, ensure_gpu_context, read_rgba, rgba_texture, shader_source
from .paths import user_cache

MAX_LIGHTS = 128
LOBE_BITS = {"R": 1, "TT": 2, "TRT": 4}
GBUFFER = ("gb_tangent", "gb_normal", "gb_view", "gb_sigma", "gb_lobe", "gb_coverage")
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
class HairGeometry:
    """Strands in world space: points (P, 3) with tangents, major axes, radii, per-point absorption
    override (P, 4: rgb, weight 0 = use the global value), per-point lobe modifiers (P, 4: shift scale,
    width scale, IOR override or 0, unused) and curve offsets (C + 1,)."""
    positions: np.ndarray
    tangents: np.ndarray
    normals: np.ndarray
    radius: np.ndarray
    sigma: np.ndarray
    lobe: np.ndarray
    offsets: np.ndarray

    @property
    def n_curves(self):
        return len(self.offsets) - 1


@dataclasses.dataclass
class Counters:
    """What the renderer did: tests assert that a parameter edit only updates the uniform buffer."""
    shader_compiles: int = 0
    table_uploads: int = 0
    batch_builds: int = 0
    uniform_updates: int = 0
    frames: int = 0


def pack_uniforms(prm, lights, lobes=LOBES) -> np.ndarray:
    """The std140 HairUBO as float32 (ints stored bit-exact in the counts row)."""
    n = len(lights.lam)
    if n > MAX_LIGHTS:
        raise ValueError(f"{n} SRBF lights exceed the shader's {MAX_LIGHTS}: fit fewer lights")
    u = np.zeros(UBO_FLOATS, np.float32)
    u[0:4] = (prm.alpha_R, prm.alpha_TT, prm.alpha_TRT, prm.s_M)
    u[4:8] = (prm.beta_R, prm.beta_TT, prm.beta_TRT, prm.eta)
    u[8:11] = np.asarray(prm.sigma_a, np.float32).reshape(3)
    u[12:16] = (prm.ecc, prm.k_G, prm.w_c, prm.d_eta_star)
    u[16:20] = (prm.dh_M, prm.d_f, prm.d_b, 0.0)
    u[20:24].view(np.int32)[:] = (n, sum(LOBE_BITS[t] for t in lobes), 0, 0)
    base = 24
    axis_lam = u[base:base + 4 * MAX_LIGHTS].reshape(MAX_LIGHTS, 4)
    axis_lam[:n, :3] = lights.axes
    axis_lam[:n, 3] = lights.lam
    amp = u[base + 4 * MAX_LIGHTS:].reshape(MAX_LIGHTS, 4)
    amp[:n, :3] = lights.amp
    return u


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


def _ribbon_indices(offsets: np.ndarray) -> np.ndarray:
    """Two triangles per segment of each curve, over two ribbon vertices per point."""
    starts, ends = offsets[:-1], offsets[1:]
    counts = np.maximum(ends - starts - 1, 0)
    seg = np.repeat(starts, counts) + (np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts))
    a, b = 2 * seg, 2 * seg + 2
    return np.stack([a, a + 1, b, a + 1, b + 1, b], -1).reshape(-1, 3).astype(np.int32)


def beauty(images, gains=(1.0, 1.0, 1.0)):
    """Gain-weighted R + TT + TRT with the common alpha: (H, W, 4) premultiplied."""
    out = images["R"].copy()
    out[..., :3] *= gains[0]
    for t, g in zip(("TT", "TRT"), gains[1:]):
        out[..., :3] += g * images[t][..., :3]
    return out


class HairRenderer:
    """Offscreen deferred hair renderer (background or viewport GPU context)."""

    def __init__(self, tabs=None):
        ensure_gpu_context()
        self.counters = Counters()
        self._tables = tabs if tabs is not None else tables_mod.load_or_bake(user_cache())[0]
        self._gbuffer_shader = self._compile_ribbons("hair G-buffer", "gbuffer_frag.glsl",
                                                     ("o_tangent", "o_normal", "o_view", "o_sigma", "o_lobe"))
        self._coverage_shader = self._compile_ribbons("hair coverage", "coverage_frag.glsl", ("o_tau",))
        self._occluder_shader = self._compile_occluder()
        self._depth_prime_shader = self._compile_fullscreen("depth prime", "depth_prime_frag.glsl",
                                                            ("u_scene_depth",), (), ("o_tau",), True)
        self._composite_shader = self._compile_fullscreen("composite", "composite_frag.glsl",
                                                          ("u_r", "u_tt", "u_trt"), ("u_lobes",), ("o_color",))
        self._occluders = None
        self._shade_shader = self._compile_shading()
        self._textures = {name: rgba_texture(t["array"]) for name, t in self._tables.texture_layout().items()}
        self.counters.table_uploads += 1
        self._ubo = None
        self._batches = {}
        self._targets = {}
        import gpu
        from gpu_extras.batch import batch_for_shader
        self._fullscreen = batch_for_shader(self._shade_shader, 'TRIS',
                                            {"a_corner": [(-1.0, -1.0), (3.0, -1.0), (-1.0, 3.0)]})
        self._gpu = gpu

    # ---------------------------------------------------------------- shaders

    def _compile_ribbons(self, name, fragment, outputs):
        """A shader over the strand ribbons (shaders/gbuffer_vert.glsl) with the given fragment stage."""
        import gpu
        info = gpu.types.GPUShaderCreateInfo()
        info.push_constant('MAT4', "u_view_proj")
        info.push_constant('VEC4', "u_eye")
        info.push_constant('VEC4', "u_pixel")
        for slot, (kind, attr) in enumerate((('VEC3', "a_pos"), ('VEC3', "a_tan"), ('VEC3', "a_nrm"),
                                             ('FLOAT', "a_side"), ('FLOAT', "a_radius"),
                                             ('VEC4', "a_sigma"), ('VEC4', "a_lobe"))):
            info.vertex_in(slot, kind, attr)
        io = gpu.types.GPUStageInterfaceInfo("hair_ribbon_io")
        for kind, var in (('VEC3', "v_tan"), ('VEC3', "v_nrm"), ('VEC3', "v_pos"), ('FLOAT', "v_coverage"),
                          ('VEC4', "v_sigma"), ('VEC4', "v_lobe")):
            io.smooth(kind, var)
        info.vertex_out(io)
        return self._compile(name, info, outputs, "gbuffer_vert.glsl", shader_source(fragment))

    def _compile(self, name, info, outputs, vertex, fragment_source):
        """Finish a create-info (VEC4 outputs, vertex file, fragment source), compile and count it."""
        for slot, out in enumerate(outputs):
            info.fragment_out(slot, 'VEC4', out)
        info.vertex_source(shader_source(vertex))
        info.fragment_source(fragment_source)
        self.counters.shader_compiles += 1
        return compile_shader(name, info)

    def _compile_occluder(self):
        import gpu
        info = gpu.types.GPUShaderCreateInfo()
        info.push_constant('MAT4', "u_view_proj")
        info.vertex_in(0, 'VEC3', "a_pos")
        return self._compile("occluder", info, ("o_tau",), "occluder_vert.glsl",
                             shader_source("occluder_frag.glsl"))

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
        return self._compile(name, info, outputs, "fullscreen_vert.glsl", shader_source(fragment))

    def _compile_shading(self):
        import gpu
        info = gpu.types.GPUShaderCreateInfo()
        info.typedef_source(UBO_STRUCT)
        info.uniform_buf(0, "HairUBO", "hair")
        for slot, name in enumerate(list(tables_mod.LAYOUT) + list(GBUFFER)):
            info.sampler(slot, 'FLOAT_2D', name if name.startswith("gb_") else "tex_" + name)
        info.vertex_in(0, 'VEC2', "a_corner")
        return self._compile("hair closed-form shading", info, ("o_r", "o_tt", "o_trt"), "fullscreen_vert.glsl",
                             table_axis_defines() + shader_source("gaussians.glsl", "marschner.glsl", "tables.glsl",
                                                                  "single_scattering.glsl", "shade_frag.glsl"))

    # ---------------------------------------------------------------- state updates

    def set_lighting(self, prm, lights, lobes=LOBES) -> None:
        """Hair parameters and SRBF lights: one uniform-buffer update, nothing else."""
        data = pack_uniforms(prm.validate(), lights, lobes)
        if self._ubo is None:
            self._ubo = self._gpu.types.GPUUniformBuf(data)
        else:
            self._ubo.update(data)
        self.counters.uniform_updates += 1

    def set_geometry(self, geom: HairGeometry, key=None) -> None:
        """Upload a groom under ``key`` (one per hair object): two ribbon vertices per point, two
        triangles per segment."""
        gpu = self._gpu
        n = len(geom.positions)
        fmt = gpu.types.GPUVertFormat()
        for name, length in (("a_pos", 3), ("a_tan", 3), ("a_nrm", 3), ("a_side", 1), ("a_radius", 1),
                             ("a_sigma", 4), ("a_lobe", 4)):
            fmt.attr_add(id=name, comp_type='F32', len=length, fetch_mode='FLOAT')
        vbo = gpu.types.GPUVertBuf(fmt, 2 * n)

        def doubled(a):
            return np.repeat(np.ascontiguousarray(a, np.float32), 2, axis=0)

        vbo.attr_fill("a_pos", doubled(geom.positions))
        vbo.attr_fill("a_tan", doubled(geom.tangents))
        vbo.attr_fill("a_nrm", doubled(geom.normals))
        vbo.attr_fill("a_side", np.tile(np.array([-1.0, 1.0], np.float32), n))
        vbo.attr_fill("a_radius", doubled(geom.radius))
        vbo.attr_fill("a_sigma", doubled(geom.sigma))
        vbo.attr_fill("a_lobe", doubled(geom.lobe))
        tris = _ribbon_indices(np.asarray(geom.offsets, np.int64))
        self._batches[key] = None if len(tris) == 0 else gpu.types.GPUBatch(
            type='TRIS', buf=vbo, elem=gpu.types.GPUIndexBuf(type='TRIS', seq=tris))
        self.counters.batch_builds += 1

    def drop_geometry(self, key) -> None:
        """Forget a groom (object deleted or look disabled)."""
        self._batches.pop(key, None)

    def set_occluders(self, triangles) -> None:
        """Opaque meshes that hide hair (world-space triangles (T, 3, 3)); they render as holdouts."""
        from gpu_extras.batch import batch_for_shader
        tri = np.ascontiguousarray(triangles, np.float32).reshape(-1, 3)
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

    def _shade(self, gbuffer, width, height):
        """Full-screen closed-form pass over G-buffer textures -> (framebuffer, R/TT/TRT textures)."""
        if self._ubo is None:
            raise RuntimeError("set_lighting() must be called before rendering")
        gpu = self._gpu
        fb, colours, _ = self._target("shade", width, height, 3, False)
        with fb.bind():
            gpu.state.viewport_set(0, 0, width, height)
            fb.clear(color=(0.0, 0.0, 0.0, 0.0))
            gpu.state.depth_test_set('NONE')
            gpu.state.blend_set('NONE')
            shader = self._shade_shader
            shader.bind()
            shader.uniform_block("hair", self._ubo)
            for name, tex in self._textures.items():
                shader.uniform_sampler("tex_" + name, tex)
            for name, tex in zip(GBUFFER, gbuffer):
                shader.uniform_sampler(name, tex)
            self._fullscreen.draw(shader)
        self.counters.frames += 1
        return fb, colours

    @staticmethod
    def _read(fb, width, height):
        with fb.bind():
            return {t: read_rgba(fb, width, height, slot)[::-1] for slot, t in enumerate(LOBES)}

    def _draw_ribbons(self, shader, batch, view_proj, eye, pixel_factor):
        """view_proj as the column-major list uniform_float takes."""
        shader.bind()
        shader.uniform_float("u_view_proj", view_proj)
        shader.uniform_float("u_eye", [float(x) for x in eye])
        shader.uniform_float("u_pixel", [float(pixel_factor), 0.0, 0.0, 0.0])
        batch.draw(shader)

    def render(self, view_proj, eye, width, height, pixel_factor, key=None):
        """Render the groom ``key``: view_proj (4, 4) world -> clip, eye (4,) = (camera position, 1) or
        (direction towards the camera, 0) for orthographic views, pixel_factor = 1 / (P[1][1] H).
        Returns {'R', 'TT', 'TRT': (H, W, 4) premultiplied linear RGBA, rows top-down}."""
        fb, _ = self.render_textures(view_proj, eye, width, height, pixel_factor, key)
        return self._read(fb, width, height)

    def render_textures(self, view_proj, eye, width, height, pixel_factor, key=None, scene_depth=None):
        """The passes of ``render`` without the read-back: (framebuffer, (R, TT, TRT) textures).
        ``scene_depth`` (an R32F texture of the viewport's depth) hides the hair behind the scene."""
        gpu = self._gpu
        batch = self._batches.get(key)
        view_proj = np.asarray(view_proj, np.float32).T.ravel().tolist()      # column-major for the GPU
        fb, gbuffer, depth = self._target("gbuffer", width, height, 5, True)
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
        if batch is not None:
            with cov_fb.bind():                 # summed optical depth of every strand before the occluders
                gpu.state.viewport_set(0, 0, width, height)
                gpu.state.depth_test_set('LESS_EQUAL')
                gpu.state.depth_mask_set(False)
                gpu.state.blend_set('ADDITIVE_PREMULT')
                self._draw_ribbons(self._coverage_shader, batch, view_proj, eye, pixel_factor)
            with fb.bind():                     # nearest strand per pixel
                gpu.state.viewport_set(0, 0, width, height)
                gpu.state.depth_test_set('LESS_EQUAL')
                gpu.state.depth_mask_set(True)
                gpu.state.blend_set('NONE')
                self._draw_ribbons(self._gbuffer_shader, batch, view_proj, eye, pixel_factor)
        gpu.state.depth_test_set('NONE')
        gpu.state.depth_mask_set(False)
        return self._shade(tuple(gbuffer) + (coverage,), width, height)

    def composite(self, textures, gains=(1.0, 1.0, 1.0)) -> None:
        """Blend R, TT, TRT textures (times per-lobe gains) over the bound framebuffer (the viewport)."""
        gpu = self._gpu
        shader = self._composite_shader
        gpu.state.blend_set('ALPHA_PREMULT')
        gpu.state.depth_test_set('NONE')
        shader.bind()
        for name, tex in zip(("u_r", "u_tt", "u_trt"), textures):
            shader.uniform_sampler(name, tex)
        shader.uniform_float("u_lobes", [float(g) for g in gains] + [0.0])
        self._fullscreen.draw(shader)
        gpu.state.blend_set('NONE')

    def shade_gbuffer(self, tangent, normal, view, sigma=None, lobe=None):
        """Run the shading pass on a G-buffer given as (H, W, 3|4) arrays (rows top-down): tangent
        (xyz, w = 1 for hair, default 1), major axis, direction to the viewer, absorption override
        (rgb, weight), lobe modifiers (shift scale, width scale, IOR or 0); every pixel fully covered.
        The shader-vs-numpy tests drive it."""
        h, w = tangent.shape[:2]

        def rgba(a, fill):
            out = np.full((h, w, 4), fill, np.float32)
            out[..., :a.shape[-1]] = a
            return rgba_texture(out[::-1])

        sigma = np.zeros((h, w, 4), np.float32) if sigma is None else sigma
        lobe = np.broadcast_to(np.array([1.0, 1.0, 0.0, 0.0], np.float32), (h, w, 4)) if lobe is None else lobe
        textures = (rgba(tangent, 1.0), rgba(normal, 1.0), rgba(view, 1.0), rgba(sigma, 0.0), rgba(lobe, 0.0),
                    rgba(np.full((h, w, 1), OPAQUE_TAU), 0.0))
        return self._read(self._shade(textures, w, h)[0], w, h)
