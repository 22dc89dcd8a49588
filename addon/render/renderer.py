"""The one GPU hair renderer: viewport, batch renders and tests all go through ``HairRenderer``.

Deferred layout (docs/platform.md §8): occluders (and, in the viewport, the scene's depth) go into the
depth buffer; a coverage pass sums every strand's optical depth; a G-buffer pass keeps the nearest
strand's camera-facing ribbon (tangent, major axis, position, per-strand overrides);
then one full-screen pass evaluates the closed forms of ``shaders/closed_form.glsl`` and
``shaders/dual_scattering.glsl`` once per hair pixel and writes the R, TT, TRT and multiple-scattering
(MS) outputs to four float targets.  Self-shadowing and the hair counts of multiple scattering come
from per-light deep opacity maps (``opacity_maps``), rebuilt only when the groom or the lights' axes
and bandwidths change.  Parameters and lights live in one std140 uniform buffer, so a parameter edit
is a buffer update and a redraw; geometry is uploaded once per groom change.
"""
from __future__ import annotations

import dataclasses
import hashlib

import numpy as np

from ...precompute import dual_scattering, tables as tables_mod
from ...precompute.params import LOBES
from .composite import CompositePass
from .geometry import NO_GROOM, HairGeometry
from .gbuffer import GBUFFER, GeometryPasses, read_gbuffer
from .gpu_util import read_rgba, require_context
from .grooms import GroomBuffers
from .opacity_maps import OpacityMaps, OpacityPasses, ShadowSettings
from .shaders import ShaderBuilder
from .shading import MAX_LIGHTS, OPACITY, OUTPUTS, ShadingPass, shade_flags


@dataclasses.dataclass
class Counters:
    """What the renderer did: tests assert that a parameter edit only updates the uniform buffer."""
    shader_compiles: int = 0
    table_uploads: int = 0
    batch_builds: int = 0
    uniform_updates: int = 0
    shadow_builds: int = 0
    frames: int = 0


def read_outputs(fb, width, height):
    """The R, TT, TRT and MS targets of a shading framebuffer: {output: (H, W, 4)}, rows top-down."""
    with fb.bind():
        return {t: read_rgba(fb, width, height, slot)[::-1] for slot, t in enumerate(OUTPUTS)}


class HairRenderer:
    """Offscreen deferred hair renderer (background or viewport GPU context) over the tables ``tabs``."""

    def __init__(self, tabs, shadow_settings=ShadowSettings(), ms_half_rate=True, cull_fraction=0.0,
                 segment_cap=8):
        require_context()
        import gpu
        needed = len(tables_mod.LAYOUT) + len(GBUFFER) + len(OPACITY) + 1
        if gpu.capabilities.max_textures_frag_get() < needed:
            raise RuntimeError(f"this GPU binds {gpu.capabilities.max_textures_frag_get()} textures per fragment "
                               f"shader; the hair shading pass needs {needed}: use a GPU/driver with more")
        self._gpu = gpu
        self.counters = Counters()
        self.shadow_settings = shadow_settings.validated()
        self._tables = tabs
        shaders = ShaderBuilder(self.counters)
        self._geometry_passes = GeometryPasses(shaders)
        self._composite = CompositePass(shaders)
        self._fullscreen = self._composite.fullscreen
        self._occluders = None
        self._occluder_digest = None    # content hash of the occluder triangles (the maps follow it)
        self._resting_shader = gpu.shader.from_builtin('UNIFORM_COLOR')
        self._opacity_passes = OpacityPasses(shaders.compile, MAX_LIGHTS)
        self._shading = ShadingPass(shaders, tabs, self._opacity_passes.struct)
        self.counters.table_uploads += 1
        self.ms_half_rate = ms_half_rate
        self.cull_fraction = cull_fraction
        self.segment_cap = segment_cap  # quality: most quadrature segments of R, TT, TRT (8, 4 or 2)
        self.thin_far_hair = False      # draw far hair from every k-th strand (grooms.LOD_STRIDES)
        self.light_report = None
        self._prepared = (None, None)   # (lights, cull fraction, kept, merged, dropped): a parameter edit
                                        # re-uses the culled and merged set of the same lights
        self._lighting = None           # (params, lights, lobes, multiple, shadows, directional) of the buffers
        self._grooms = {}               # key -> GroomBuffers
        self._uploads = 0               # groom uploads so far (each groom's version)
        self.last_stride = 1            # the strand stride of the last frame
        self._last_eye = (0.0, 0.0, 1.0, 0.0)   # the eye of the last frame (read_gbuffer's views)
        self.ms_skipped = {}            # key -> ms_weight of the objects whose MS pass the last frame skipped
        self._ms_weights = {}           # worst-case HairParams -> ms_weight
        self._maps = {}
        self._targets = {}

    @property
    def last_flags(self):
        """SHADE_FLAGS of the last shading pass (which variant ran)."""
        return self._shading.last_flags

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
        self._shading.upload(prm, kept)
        self.counters.uniform_updates += 1

    def set_geometry(self, geom: HairGeometry, key=None) -> None:
        """Upload a groom under ``key`` (one per hair object): two ribbon vertices per point, two
        triangles per segment; the per-strand parameters only when it has any."""
        self._uploads += 1
        self._grooms[key] = GroomBuffers.upload(geom, self._uploads)
        self.counters.batch_builds += 1

    def drop_geometry(self, key) -> None:
        """Forget a groom (object deleted or look disabled) and its opacity maps."""
        for table in (self._grooms, self._maps, self.ms_skipped):
            table.pop(key, None)

    def _summary(self, key):
        groom = self._grooms.get(key)
        return groom.summary if groom is not None else NO_GROOM

    def opacity_maps(self, key=None):
        """The groom's opacity maps for the current lights, rebuilt when stale; None without a groom."""
        groom = self._grooms.get(key)
        if groom is None or groom.batch is None or self._lighting is None:
            return None
        lights = self._lighting[1]
        state = (groom.version, np.asarray(lights.axes, np.float32).tobytes(),
                 np.asarray(lights.lam, np.float32).tobytes(), self.shadow_settings, self._occluder_digest)
        maps = self._maps.get(key)
        if maps is None:
            maps = self._maps[key] = OpacityMaps(self._opacity_passes)
        if maps.key != state:
            self._neutral_state()
            maps.build(groom.batch, groom.bounds, lights, self.shadow_settings, self._fullscreen, self._occluders)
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
        self._occluders = None if len(tri) == 0 else batch_for_shader(self._geometry_passes.occluder, 'TRIS',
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

    def multiple_needed(self, key=None) -> bool:
        """Whether the groom ``key`` needs its multiple-scattering pass: dual_scattering.ms_weight of its
        least absorbing strand and largest density scales is at least MS_OBJECT_SKIP (below it the MS layer
        stays under 1 % of the single scattering: bench/results/ms_skip.md); skipped keys are listed in
        ``ms_skipped`` with their weight."""
        prm = self._lighting[0]
        groom = self._summary(key)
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

    def shade(self, gbuffer, width, height, eye, maps=None, multiple=None, eccentric=True):
        """The shading passes over G-buffer textures seen from ``eye`` (as in ``render``) -> (framebuffer,
        R/TT/TRT/MS textures)."""
        if not self._shading.ubos:
            raise RuntimeError("set_lighting() must be called before rendering")
        gpu = self._gpu
        self._neutral_state()
        gpu.state.depth_test_set('NONE')
        gpu.state.blend_set('NONE')
        _, _, lobes, lit_multiple, shadows, directional = self._lighting
        multiple = lit_multiple if multiple is None else multiple
        flags = shade_flags(lobes, multiple, shadows, maps is not None, directional, eccentric, self.segment_cap)
        out = self._shading.run(gbuffer, width, height, eye, maps, flags, self.ms_half_rate, self._target,
                                self._fullscreen)
        self._park()
        self.counters.frames += 1
        return out

    def strand_stride(self, key, eye, pixel_factor):
        """With ``thin_far_hair``: the strand stride of the groom ``key`` (GroomBuffers.stride); else 1."""
        groom = self._grooms.get(key)
        return groom.stride(eye, pixel_factor) if self.thin_far_hair and groom is not None else 1

    def render(self, view_proj, eye, width, height, pixel_factor, key=None):
        """Render the groom ``key``: view_proj (4, 4) world -> clip, eye (4,) = (camera position, 1) or
        (direction towards the camera, 0) for orthographic views, pixel_factor = 1 / (P[1][1] H).
        Returns {'R', 'TT', 'TRT', 'MS': (H, W, 4) premultiplied linear RGBA, rows top-down}, alpha the
        hair's coverage: colour and alpha 0 where no hair is, the occluders being holdouts."""
        fb, _ = self.render_textures(view_proj, eye, width, height, pixel_factor, key)
        return read_outputs(fb, width, height)

    def render_textures(self, view_proj, eye, width, height, pixel_factor, key=None, scene_depth=None):
        """The passes of ``render`` without the read-back: (framebuffer, (R, TT, TRT, MS) textures).
        ``scene_depth`` (an R32F texture of the viewport's depth) hides the hair behind the scene."""
        gpu = self._gpu
        self._neutral_state()
        groom = self._grooms.get(key)
        batch = groom.batch if groom is not None else None
        view_proj = np.asarray(view_proj, np.float32).T.ravel().tolist()      # column-major for the GPU
        fb, gbuffer, depth = self._target("gbuffer", width, height, len(GBUFFER) - 1, True)
        cov_fb, (coverage,), _ = self._target("coverage", width, height, 1, False, depth)
        passes = self._geometry_passes
        passes.depth(fb, cov_fb, width, height, view_proj, self._occluders, scene_depth, self._fullscreen)
        self.last_stride = self.strand_stride(key, eye, pixel_factor) if batch is not None else 1
        if self.last_stride > 1:
            batch = groom.lod[self.last_stride]
        if batch is not None:
            passes.strands(fb, cov_fb, width, height, batch, groom.strands, view_proj, eye, pixel_factor,
                           self.last_stride)
        gpu.state.depth_test_set('NONE')
        gpu.state.depth_mask_set(False)
        if self._lighting is None:
            raise RuntimeError("set_lighting() must be called before rendering")
        multiple, shadows, eccentric = self._frame_switches(key)
        maps = self.opacity_maps(key) if (multiple or shadows) else None
        self._last_eye = tuple(float(x) for x in eye)
        return self.shade(tuple(gbuffer) + (coverage,), width, height, eye, maps, multiple, eccentric)

    def _frame_switches(self, key):
        """(multiple scattering, shadows, elliptical fibres) of a frame of the groom ``key``."""
        prm, _, _, multiple, shadows, _ = self._lighting
        return multiple and self.multiple_needed(key), shadows, prm.ecc != 1.0 or self._summary(key).eccentric

    def compile_variants(self, key=None) -> None:
        """Compile the shading variants the next frame of ``key`` will run (seconds on some GPUs), so that
        the viewport's timer does it and not a draw."""
        if self._lighting is None:
            raise RuntimeError("set_lighting() must be called before compiling its variants")
        _, _, lobes, _, _, directional = self._lighting
        multiple, shadows, eccentric = self._frame_switches(key)
        self._shading.compile(shade_flags(lobes, multiple, shadows, multiple or shadows, directional, eccentric,
                                          self.segment_cap), self.ms_half_rate)

    def composite(self, textures, gains=(1.0, 1.0, 1.0, 1.0)) -> None:
        """Blend R, TT, TRT, MS textures (times per-output gains) over the bound framebuffer (the viewport)."""
        self._neutral_state()
        self._composite.draw(textures, gains)
        self._park()

    def read_gbuffer(self, width, height):
        """The last frame's G-buffer at (width, height) (gbuffer.read_gbuffer)."""
        fb, _, _ = self._target("gbuffer", width, height, len(GBUFFER) - 1, True)
        cov_fb, _, _ = self._target("coverage", width, height, 1, False)
        return read_gbuffer(fb, cov_fb, width, height, self._last_eye)
