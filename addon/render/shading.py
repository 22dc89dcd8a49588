"""The shading pass (docs/platform.md §8): one full-screen pass over the G-buffer evaluating the closed
forms of single and dual scattering per hair pixel and light, compiled per SHADE_FLAGS variant, with the
parameters and lights in one std140 uniform buffer per MAX_LIGHTS lights (docs/platform.md §2.4)."""
from __future__ import annotations

import numpy as np

from ...precompute import tables as tables_mod
from ...precompute.params import LOBES
from .contract import (DIRECTIONAL_BIT, ECCENTRIC_BIT, LOBE_BITS, MAPS_BIT, MULTIPLE_BIT, SEGMENT_CAP_BITS,
                       SHADOWS_BIT, UPSAMPLE_BIT, flag_defines)
from .gbuffer import GBUFFER
from .gpu_util import rgba_texture
from .opacity_maps import OPACITY_TEXTURES
from .shaders import closed_form_defines, table_axis_defines

MAX_LIGHTS = 128
OUTPUTS = LOBES + ("MS",)
OPACITY = tuple("om_" + name for name in OPACITY_TEXTURES)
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
SHADING_SOURCES = ("gaussians.glsl", "marschner.glsl", "tables.glsl", "closed_form.glsl", "opacity.glsl",
                   "dual_scattering.glsl", "view_depth.glsl", "gbuffer_read.glsl")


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


def shade_flags(lobes, multiple, shadows, maps, directional, eccentric, cap) -> int:
    """The SHADE_FLAGS of a frame: its lobes, multiple scattering, shadows, opacity maps, directional
    lights, elliptical fibres and segment cap (8, 4 or 2)."""
    if cap not in SEGMENT_CAP_BITS:
        raise ValueError(f"segment cap {cap!r} must be one of 8, 4, 2 (the quality setting)")
    return (sum(LOBE_BITS[t] for t in lobes) | (MULTIPLE_BIT if multiple else 0) | (SHADOWS_BIT if shadows else 0) |
            (MAPS_BIT if maps else 0) | (DIRECTIONAL_BIT if directional else 0) |
            (ECCENTRIC_BIT if eccentric else 0) | SEGMENT_CAP_BITS[cap])


class ShadingPass:
    """The shading variants (compiled once per (main, flags)), the tables, the HairUBOs and the stand-ins
    for absent opacity maps."""

    def __init__(self, shaders, tabs, shadow_struct):
        import gpu
        self._gpu = gpu
        self._shaders = shaders
        self._shadow_struct = shadow_struct
        self.variants = {}              # the default look's two passes, compiled now so GLSL errors show at once
        self.variant("ms_half_frag.glsl", MULTIPLE_BIT | SHADOWS_BIT | MAPS_BIT)
        self.variant("shade_frag.glsl", sum(LOBE_BITS.values()) | SHADOWS_BIT | MAPS_BIT | UPSAMPLE_BIT)
        self.last_flags = None          # SHADE_FLAGS of the last shading pass (which variant ran)
        self._textures = {name: rgba_texture(t["array"]) for name, t in tabs.texture_layout().items()}
        self._no_maps = {name: gpu.types.GPUTexture((1, 1), format='R32F' if name == "om_depth" else 'RGBA32F')
                         for name in OPACITY}
        self._no_shadow_ubo = gpu.types.GPUUniformBuf(np.zeros(4 * (4 + 3 * MAX_LIGHTS), np.float32))
        self.ubos = []                  # one HairUBO per MAX_LIGHTS lights

    def variant(self, main, flags):
        """The shading pass ``main`` compiled for SHADE_FLAGS = flags (lobe bits, MS, shadows, maps,
        upsampled MS): code a frame does not need is not in its shader (llvmpipe, like many GPUs, pays for
        branches not taken).  Compiled once per (main, flags) and cached."""
        key = (main, flags)
        if key not in self.variants:
            outputs = ("o_ms_half",) if main == "ms_half_frag.glsl" else ("o_r", "o_tt", "o_trt", "o_ms")
            info = self._shaders.fullscreen_info(["tex_" + n for n in tables_mod.LAYOUT] + list(GBUFFER)
                                                 + list(OPACITY) + ["u_ms_half"], ("u_eye",))
            info.typedef_source(UBO_STRUCT + self._shadow_struct)
            info.uniform_buf(0, "HairUBO", "hair")
            info.uniform_buf(1, "ShadowUBO", "shadow")
            self.variants[key] = self._shaders.fullscreen(
                f"hair shading {main} flags {flags}", SHADING_SOURCES + (main,), outputs, info,
                table_axis_defines() + closed_form_defines() + flag_defines() + f"#define SHADE_FLAGS {int(flags)}\n"
                f"#define SEGMENT_CAP {segment_cap(flags)}\n")
        return self.variants[key]

    def upload(self, prm, lights) -> None:
        """One HairUBO per MAX_LIGHTS lights (at least one)."""
        chunks = [pack_uniforms(prm, lights[k:k + MAX_LIGHTS], k // MAX_LIGHTS)
                  for k in range(0, max(len(lights), 1), MAX_LIGHTS)]
        for k, data in enumerate(chunks):
            if k < len(self.ubos):
                self.ubos[k].update(data)
            else:
                self.ubos.append(self._gpu.types.GPUUniformBuf(data))
        del self.ubos[len(chunks):]

    def _bind(self, shader, gbuffer, eye, maps, chunk=0):
        """Uniform buffers, the eye, tables, G-buffer and opacity maps (or stand-ins) of a shading pass."""
        shader.bind()
        shader.uniform_block("hair", self.ubos[chunk])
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

    @staticmethod
    def passes(flags, ms_half_rate):
        """The (main, flags) of the passes a frame of SHADE_FLAGS = flags runs: with ``ms_half_rate``
        multiple scattering first on 2x2 blocks (None when it does not), then the full-rate pass."""
        if not (flags & MULTIPLE_BIT and ms_half_rate):
            return None, ("shade_frag.glsl", flags)
        return (("ms_half_frag.glsl", flags & (SHADOWS_BIT | MAPS_BIT | DIRECTIONAL_BIT) | MULTIPLE_BIT),
                ("shade_frag.glsl", (flags & ~MULTIPLE_BIT) | UPSAMPLE_BIT))

    def compile(self, flags, ms_half_rate) -> None:
        """Compile (once) the variants a frame of these flags runs, ahead of its first draw."""
        for step in self.passes(flags, ms_half_rate):
            if step is not None:
                self.variant(*step)

    def run(self, gbuffer, width, height, eye, maps, flags, ms_half_rate, target, fullscreen):
        """Full-screen passes over G-buffer textures seen from ``eye`` -> (framebuffer, R/TT/TRT/MS
        textures).  With ``ms_half_rate`` multiple scattering runs first on 2x2 blocks and is upsampled."""
        gpu = self._gpu
        ms_half = None
        half, (main, flags) = self.passes(flags, ms_half_rate)
        if half is not None:
            hw, hh = (width + 1) // 2, (height + 1) // 2
            fb, (ms_half,), _ = target("ms_half", hw, hh, 1, False)
            with fb.bind():
                gpu.state.viewport_set(0, 0, hw, hh)
                fb.clear(color=(0.0, 0.0, 0.0, 0.0))
                shader = self.variant(*half)
                self._bind(shader, gbuffer, eye, maps)
                fullscreen.draw(shader)
        fb, colours, _ = target("shade", width, height, len(OUTPUTS), False)
        with fb.bind():
            gpu.state.viewport_set(0, 0, width, height)
            fb.clear(color=(0.0, 0.0, 0.0, 0.0))
            shader = self.variant(main, flags)
            self.last_flags = flags
            for chunk in range(len(self.ubos)):          # later chunks add their lights' colour
                gpu.state.blend_set('ADDITIVE_PREMULT' if chunk else 'NONE')
                self._bind(shader, gbuffer, eye, maps, chunk)
                if ms_half is not None:
                    shader.uniform_sampler("u_ms_half", ms_half)
                fullscreen.draw(shader)
            gpu.state.blend_set('NONE')
        return fb, colours
