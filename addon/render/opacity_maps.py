"""Per-light deep opacity maps on the GPU (docs/shadows.md; geometry and lookup in precompute/opacity.py).

All lights share one atlas of square tiles.  Per light: (1) the depth z0 of the first strand per texel
(depth-tested ribbons facing the light, orthographic along -xi_j); (2) the coverage and depth of the
nearest occluding mesh per texel; (3) an additive pass that accumulates each fragment's optical depth
and coverage into the cumulative values of the four layers behind z0, leaving out fragments behind the
mesh; (4) a separable Gaussian blur of the layers, per layer end with std. dev. D_k tan(lam_j / sqrt 2),
and of the mesh layer.  The maps depend on the geometry, the occluders and on the lights' axes and
bandwidths only: a parameter edit, an exposure or strength change or a camera move never rebuilds them.
"""
from __future__ import annotations

import dataclasses
import math

import numpy as np

from ...precompute import opacity

OPACITY_TEXTURES = ("depth", "tau", "count", "mesh")    # the atlases, sampled as om_<name>
BLURRED = ("tau", "count", "mesh")                      # the atlases the blur filters
BLUR_TAPS = 12                  # taps per side of the blur; wider kernels space their taps out
SHADOW_STRUCT_TEMPLATE = """
struct ShadowUBO {{
  vec4 frame;
  vec4 ends;
  ivec4 grid;
  vec4 params;
  vec4 light_x[{n}];
  vec4 light_y[{n}];
  vec4 light_z[{n}];
}};
"""


@dataclasses.dataclass(frozen=True)
class ShadowSettings:
    """size: texels per light tile; first_layer: depth D_1 of the first layer (None: the groom's
    diameter / 64); bias: depth offset of the lookup against self-shadowing (None: 4 mean hair radii)."""
    size: int = 256
    first_layer: float | None = None
    bias: float | None = None

    def validated(self):
        if not (isinstance(self.size, int) and 8 <= self.size <= 2048):
            raise ValueError(f"shadow map size {self.size!r} must be an integer in 8 .. 2048 texels")
        for name in ("first_layer", "bias"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v > 0):
                raise ValueError(f"shadow {name} {v!r} must be a positive distance or None (automatic)")
        return self


@dataclasses.dataclass(frozen=True)
class Bounds:
    """Bounding sphere of a groom and its mean strand radius (world units)."""
    centre: tuple
    radius: float
    mean_radius: float

    @classmethod
    def of(cls, positions, radius):
        if len(positions) == 0:
            return cls((0.0, 0.0, 0.0), 1.0, 1e-4)
        lo, hi = positions.min(axis=0), positions.max(axis=0)
        centre = 0.5 * (lo + hi)
        r = float(np.sqrt(np.max(np.sum(np.square(positions - centre), axis=1)))) + 2.0 * float(radius.max())
        return cls(tuple(float(c) for c in centre), max(r, 1e-6), float(radius.mean()))


def tile_grid(n_lights):
    """(columns, rows) of the atlas for n lights."""
    cols = max(1, math.ceil(math.sqrt(n_lights)))
    return cols, max(1, math.ceil(n_lights / cols))


def pack_shadow_uniforms(bounds, lights, settings, max_lights):
    """The std140 ShadowUBO as float32, the per-light blur std. devs. (N, 4) in texels, and the same
    frame as a dict (centre, radius, e1, e2, xi, ends, size, columns, bias, texel) for numpy lookups."""
    n = len(lights.lam)
    size = settings.size
    texel = 2.0 * bounds.radius / size
    first = settings.first_layer if settings.first_layer is not None else 2.0 * bounds.radius / 64.0
    ends = opacity.layer_ends(first)
    bias = settings.bias if settings.bias is not None else 4.0 * bounds.mean_radius
    e1, e2 = opacity.light_basis(lights.axes)
    u = np.zeros(4 * (4 + 3 * max_lights), np.float32)
    u[0:4] = (*bounds.centre, bounds.radius)
    u[4:8] = ends
    u[8:12].view(np.int32)[:] = (tile_grid(n)[0], size, n, 0)
    u[12:16] = (bias, texel, 0.0, 0.0)
    for row, vectors in enumerate((e1, e2, lights.axes)):
        block = u[16 + 4 * max_lights * row:16 + 4 * max_lights * (row + 1)].reshape(max_lights, 4)
        block[:n, :3] = vectors
    frame = dict(centre=np.asarray(bounds.centre), radius=bounds.radius, e1=e1, e2=e2, xi=np.asarray(lights.axes),
                 ends=ends, size=size, columns=tile_grid(n)[0], bias=bias, texel=texel)
    return u, opacity.blur_sigma_texels(lights.lam, opacity.blur_depths(first), texel), frame


class OpacityPasses:
    """The three shaders of the map passes, compiled once per renderer, and the ShadowUBO declaration."""

    def __init__(self, compile_fn, max_lights):
        import gpu
        self._gpu = gpu
        self.max_lights = max_lights
        self.struct = SHADOW_STRUCT_TEMPLATE.format(n=max_lights)
        self.depth = self._compile_pass(compile_fn, "opacity depth", "opacity_depth_frag.glsl",
                                        (("FLOAT", "o_depth"),), ())
        self.layers = self._compile_pass(compile_fn, "opacity layers", "opacity_layers_frag.glsl",
                                         (("VEC4", "o_tau"), ("VEC4", "o_count")), ("om_depth", "om_mesh"))
        self.mesh = self._compile_mesh(compile_fn)
        self.blur = self._compile_blur(compile_fn)

    def _per_light_info(self):
        """A shader drawn once per light: the ShadowUBO and the light's index."""
        info = self._gpu.types.GPUShaderCreateInfo()
        info.typedef_source(self.struct)
        info.uniform_buf(0, "ShadowUBO", "shadow")
        info.push_constant('INT', "u_light")
        return info

    def _ribbon_info(self, samplers):
        gpu = self._gpu
        info = self._per_light_info()
        for slot, (kind, name) in enumerate((('VEC3', "a_pos"), ('VEC3', "a_tan"), ('FLOAT', "a_side"),
                                             ('FLOAT', "a_radius"))):
            info.vertex_in(slot, kind, name)
        io = gpu.types.GPUStageInterfaceInfo("hair_opacity_io")
        io.smooth('FLOAT', "v_depth")
        io.smooth('FLOAT', "v_coverage")
        info.vertex_out(io)
        for slot, name in enumerate(samplers):
            info.sampler(slot, 'FLOAT_2D', name)
        return info

    def _compile_pass(self, compile_fn, name, fragment, outputs, samplers):
        return compile_fn(name, self._ribbon_info(samplers), outputs, "opacity_vert.glsl", (fragment,))

    def _compile_mesh(self, compile_fn):
        info = self._per_light_info()
        info.vertex_in(0, 'VEC3', "a_pos")
        io = self._gpu.types.GPUStageInterfaceInfo("hair_opacity_mesh_io")
        io.smooth('FLOAT', "v_depth")
        info.vertex_out(io)
        return compile_fn("opacity mesh", info, (("VEC4", "o_mesh"),), "opacity_mesh_vert.glsl",
                          ("opacity_mesh_frag.glsl",))

    def _compile_blur(self, compile_fn):
        info = self._gpu.types.GPUShaderCreateInfo()
        for slot, name in enumerate(BLURRED):
            info.sampler(slot, 'FLOAT_2D', "u_" + name)
        for name in ("u_src", "u_dst", "u_dir", "u_sigma", "u_mesh_sigma"):
            info.push_constant('VEC4', name)
        info.vertex_in(0, 'VEC2', "a_corner")
        return compile_fn("opacity blur", info, tuple(("VEC4", "o_" + name) for name in BLURRED),
                          "fullscreen_vert.glsl", ("opacity_blur_frag.glsl",))



class OpacityMaps:
    """The atlas of one groom under one light set; ``build`` rasterises it, ``bind`` hands it to a shader."""

    def __init__(self, passes):
        import gpu
        self._gpu = gpu
        self._passes = passes
        self._atlas = None
        self._ubo = None
        self.memory_bytes = 0
        self.key = None
        self.frame = None

    def _allocate(self, width, height, size):
        gpu = self._gpu
        if self._atlas is not None and self._atlas["shape"] == (width, height, size):
            return self._atlas
        tex = {name: gpu.types.GPUTexture((width, height), format=fmt)
               for name, fmt in (("depth", 'R32F'), ("tau", 'RGBA32F'), ("count", 'RGBA32F'), ("mesh", 'RGBA32F'),
                                 ("zbuffer", 'DEPTH_COMPONENT32F'))}
        tmp = [gpu.types.GPUTexture((size, size), format='RGBA32F') for _ in BLURRED]
        self._atlas = dict(
            shape=(width, height, size), tex=tex,
            depth_fb=gpu.types.GPUFrameBuffer(depth_slot=tex["zbuffer"], color_slots=(tex["depth"],)),
            mesh_fb=gpu.types.GPUFrameBuffer(depth_slot=tex["zbuffer"], color_slots=(tex["mesh"],)),
            layers_fb=gpu.types.GPUFrameBuffer(color_slots=(tex["tau"], tex["count"])),
            blur_fb=gpu.types.GPUFrameBuffer(color_slots=tuple(tex[name] for name in BLURRED)),
            tmp=tmp, tmp_fb=gpu.types.GPUFrameBuffer(color_slots=tuple(tmp)))
        self.memory_bytes = width * height * (4 + 16 + 16 + 16 + 4) + len(BLURRED) * size * size * 16
        return self._atlas

    def build(self, batch, bounds, lights, settings, fullscreen, occluders=None):
        """Rasterise the maps of ``batch`` (the groom's ribbon batch) and of the ``occluders`` batch (the
        meshes' triangles, or None) for every light."""
        gpu = self._gpu
        settings = settings.validated()
        data, sigma, self.frame = pack_shadow_uniforms(bounds, lights, settings, self._passes.max_lights)
        if self._ubo is None:
            self._ubo = gpu.types.GPUUniformBuf(data)
        else:
            self._ubo.update(data)
        n, size = len(lights.lam), settings.size
        cols, rows = tile_grid(n)
        atlas = self._allocate(cols * size, rows * size, size)
        width, height = cols * size, rows * size
        with atlas["depth_fb"].bind():
            gpu.state.viewport_set(0, 0, width, height)
            atlas["depth_fb"].clear(color=(opacity.EMPTY_DEPTH,) * 4, depth=1.0)
            gpu.state.depth_test_set('LESS')
            gpu.state.depth_mask_set(True)
            gpu.state.blend_set('NONE')
            self._draw_tiles(self._passes.depth, batch, n, size, cols)
        with atlas["mesh_fb"].bind():       # mesh coverage and depth of the nearest occluder
            gpu.state.viewport_set(0, 0, width, height)
            atlas["mesh_fb"].clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
            if occluders is not None:
                self._draw_tiles(self._passes.mesh, occluders, n, size, cols)
        with atlas["layers_fb"].bind():
            gpu.state.viewport_set(0, 0, width, height)
            atlas["layers_fb"].clear(color=(0.0, 0.0, 0.0, 0.0))
            gpu.state.depth_test_set('NONE')
            gpu.state.depth_mask_set(False)
            gpu.state.blend_set('ADDITIVE_PREMULT')
            self._passes.layers.bind()
            self._passes.layers.uniform_sampler("om_depth", atlas["tex"]["depth"])
            self._passes.layers.uniform_sampler("om_mesh", atlas["tex"]["mesh"])
            self._draw_tiles(self._passes.layers, batch, n, size, cols)
        gpu.state.blend_set('NONE')
        for j in range(n):
            if np.max(sigma[j]) >= 0.25:
                self._blur_tile(atlas, j, size, cols, sigma[j], fullscreen)
        gpu.state.depth_test_set('NONE')
        gpu.state.depth_mask_set(False)

    def _draw_tiles(self, shader, batch, n, size, cols):
        shader.bind()
        shader.uniform_block("shadow", self._ubo)
        for j in range(n):
            self._gpu.state.viewport_set((j % cols) * size, (j // cols) * size, size, size)
            shader.uniform_int("u_light", j)
            batch.draw(shader)

    def _blur_tile(self, atlas, j, size, cols, sigma, fullscreen):
        """Horizontal pass tile -> scratch, vertical pass scratch -> tile."""
        gpu = self._gpu
        origin = ((j % cols) * size, (j // cols) * size)
        step = max(1, math.ceil(3.0 * float(np.max(sigma)) / BLUR_TAPS))
        taps = min(BLUR_TAPS, math.ceil(3.0 * float(np.max(sigma)) / step))
        shader = self._passes.blur
        passes = ((atlas["tmp_fb"], tuple(atlas["tex"][name] for name in BLURRED), origin, (0, 0), (1, 0)),
                  (atlas["blur_fb"], tuple(atlas["tmp"]), (0, 0), origin, (0, 1)))
        for fb, sources, src, dst, direction in passes:
            with fb.bind():
                gpu.state.viewport_set(dst[0], dst[1], size, size)
                shader.bind()
                for name, tex in zip(BLURRED, sources):
                    shader.uniform_sampler("u_" + name, tex)
                shader.uniform_float("u_src", [float(src[0]), float(src[1]), 0.0, 0.0])
                shader.uniform_float("u_dst", [float(dst[0]), float(dst[1]), float(size), 0.0])
                shader.uniform_float("u_dir", [float(direction[0]), float(direction[1]), float(taps), float(step)])
                shader.uniform_float("u_sigma", [float(s) for s in sigma[:4]])
                shader.uniform_float("u_mesh_sigma", [float(sigma[4]), 0.0, 0.0, 0.0])
                fullscreen.draw(shader)

    # ---------------------------------------------------------------- use

    def bind(self, shader):
        """Attach the shadow uniform buffer and the four atlases to a shading shader."""
        shader.uniform_block("shadow", self._ubo)
        for name in OPACITY_TEXTURES:
            shader.uniform_sampler("om_" + name, self._atlas["tex"][name])

    def lookup(self, j, points, maps=None):
        """(tau_j, n_j, mesh visibility) at world points (..., 3) by the numpy twin of the shader's lookup
        (tests)."""
        maps = self.read() if maps is None else maps
        f = self.frame
        x, y, z = opacity.light_space(points, f["centre"], f["radius"], f["e1"][j], f["e2"][j], f["xi"][j])
        origin = ((j % f["columns"]) * f["size"], (j // f["columns"]) * f["size"])
        return opacity.opacity_lookup(maps, origin, f["size"], x, y, z - f["bias"], f["ends"], f["texel"])

    def pixel_lookup(self, j, points, into, depths, maps=None):
        """(V_j of hair and meshes, n_j, V_j of the hair, V_j of the meshes) averaged over a pixel's visible
        strands, at ``depths`` (..., K) behind ``points`` along the unit view rays ``into`` (numpy twin of
        pixel_visibility in shaders/opacity.glsl)."""
        maps = self.read() if maps is None else maps
        pts = np.asarray(points, np.float64)[..., None, :] + np.asarray(into, np.float64)[..., None, :] * \
            np.asarray(depths, np.float64)[..., None]
        tau, n, mesh = self.lookup(j, pts, maps)
        hair = np.exp(-tau)
        return (hair * mesh).mean(axis=-1), n.mean(axis=-1), hair.mean(axis=-1), mesh.mean(axis=-1)

    def read(self):
        """{'depth' (H, W), 'tau', 'count', 'mesh' (H, W, 4)} float32, rows bottom-up (texel rows), for tests."""
        out = {}
        for name in OPACITY_TEXTURES:
            buf = self._atlas["tex"][name].read()
            w, h, _ = self._atlas["shape"]
            channels = 1 if name == "depth" else 4
            buf.dimensions = w * h * channels
            a = np.asarray(buf, dtype=np.float32).reshape(h, w, channels).copy()
            out[name] = a[..., 0] if name == "depth" else a
        return out
