"""The passes before shading (docs/platform.md §8): the viewport scene's depth, the occluders' depth and
holdout mark, the coverage pass (every strand's optical depth summed) and the G-buffer pass (the nearest
strand's camera-facing ribbon), and the G-buffer's read-back."""
from __future__ import annotations

import numpy as np

from .gpu_util import read_rgba

# G-buffer (six RGBA32F attachments, the most Blender's Python framebuffer takes, and coverage): tangent (w:
# 1 + d_b scale, > 0 marks hair), major axis (w: glint scale), per-lobe shift scales (w: caustic width
# scale), absorption override (rgb, < 0: none; w: IOR or 0), per-lobe width scales (w: eccentricity or 0),
# position (w: d_f scale).  The direction to the viewer is not stored: the shading passes take it from
# the position and u_eye, as the G-buffer pass does.
GBUFFER = ("gb_tangent", "gb_normal", "gb_shift", "gb_sigma", "gb_width", "gb_position", "gb_coverage")
OPAQUE_TAU = 80.0                   # optical depth of a fully covered pixel: 1 - exp(-80) = 1 in float32


def draw_ribbons(shader, batch, view_proj, eye, pixel_factor, stride=1):
    """view_proj as the column-major list uniform_float takes; ``stride`` scales the optical depth of a
    batch of every stride-th strand."""
    shader.bind()
    shader.uniform_float("u_view_proj", view_proj)
    shader.uniform_float("u_eye", [float(x) for x in eye])
    shader.uniform_float("u_pixel", [float(pixel_factor), float(stride), 0.0, 0.0])
    batch.draw(shader)


class GeometryPasses:
    """The shaders of the passes before shading, compiled once per renderer."""

    def __init__(self, shaders):
        import gpu
        self._gpu = gpu
        self.gbuffer = {strands: shaders.ribbons(
            "hair G-buffer" + (" with strand parameters" if strands else ""), ("gbuffer_frag.glsl",),
            ("o_tangent", "o_normal", "o_shift", "o_sigma", "o_width", "o_position"), strands)
            for strands in (False, True)}
        self.coverage = shaders.ribbons("hair coverage", ("view_depth.glsl", "coverage_frag.glsl"), ("o_tau",),
                                        False)
        self.occluder = shaders.occluder()
        self.depth_prime = shaders.fullscreen("depth prime", ("depth_prime_frag.glsl",), ("o_tau",),
                                              shaders.fullscreen_info(("u_scene_depth",), writes_depth=True))

    def depth(self, fb, cov_fb, width, height, view_proj, occluders, scene_depth, fullscreen):
        """Clear the G-buffer and coverage targets and write the scene's depth (no holdout mark) and the
        occluders' depth and holdout mark into the depth buffer they share."""
        gpu = self._gpu
        with fb.bind():
            gpu.state.viewport_set(0, 0, width, height)
            fb.clear(color=(0.0, 0.0, 0.0, 0.0), depth=1.0)
        with cov_fb.bind():
            gpu.state.viewport_set(0, 0, width, height)
            cov_fb.clear(color=(0.0, 0.0, 0.0, 0.0))
            gpu.state.depth_mask_set(True)
            gpu.state.blend_set('NONE')
            if scene_depth is not None:
                gpu.state.depth_test_set('ALWAYS')
                self.depth_prime.bind()
                self.depth_prime.uniform_sampler("u_scene_depth", scene_depth)
                fullscreen.draw(self.depth_prime)
            if occluders is not None:
                gpu.state.depth_test_set('LESS_EQUAL')
                self.occluder.bind()
                self.occluder.uniform_float("u_view_proj", view_proj)
                occluders.draw(self.occluder)

    def strands(self, fb, cov_fb, width, height, batch, strands, view_proj, eye, pixel_factor, stride):
        """The summed optical depth of every strand before the occluders, then the nearest strand per pixel."""
        gpu = self._gpu
        with cov_fb.bind():
            gpu.state.viewport_set(0, 0, width, height)
            gpu.state.depth_test_set('LESS_EQUAL')
            gpu.state.depth_mask_set(False)
            gpu.state.blend_set('ADDITIVE_PREMULT')
            draw_ribbons(self.coverage, batch, view_proj, eye, pixel_factor, stride)
        with fb.bind():
            gpu.state.viewport_set(0, 0, width, height)
            gpu.state.depth_test_set('LESS_EQUAL')
            gpu.state.depth_mask_set(True)
            gpu.state.blend_set('NONE')
            draw_ribbons(self.gbuffer[strands], batch, view_proj, eye, pixel_factor, stride)


def read_gbuffer(fb, cov_fb, width, height, eye):
    """A G-buffer at (width, height) seen from ``eye``: {name without 'gb_': (H, W, 4)}, rows top-down,
    with the 'view' (the unit direction to the viewer the shading passes derive) added."""
    with fb.bind():
        out = {name[3:]: read_rgba(fb, width, height, slot)[::-1] for slot, name in enumerate(GBUFFER[:-1])}
    with cov_fb.bind():
        out["coverage"] = read_rgba(cov_fb, width, height, 0)[::-1]
    eye, pos = np.asarray(eye, np.float32), out["position"][..., :3]
    wo = eye[:3] - pos if eye[3] > 0.5 else np.broadcast_to(eye[:3], pos.shape)
    out["view"] = np.concatenate([wo / np.maximum(np.linalg.norm(wo, axis=-1, keepdims=True), 1e-30),
                                  np.zeros(wo.shape[:-1] + (1,), np.float32)], -1)
    return out
