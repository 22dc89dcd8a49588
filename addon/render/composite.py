"""Compositing: the beauty as numpy (``beauty``) and the R, TT, TRT and MS textures blended over the bound
framebuffer on the GPU (the viewport overlay)."""
from __future__ import annotations

from .shading import OUTPUTS

COMPOSITE_SAMPLERS = ("u_r", "u_tt", "u_trt", "u_ms")


def beauty(images, gains=(1.0, 1.0, 1.0, 1.0)):
    """Gain-weighted R + TT + TRT + MS with the common alpha: (H, W, 4) premultiplied."""
    out = images["R"].copy()
    out[..., :3] *= gains[0]
    for t, g in zip(OUTPUTS[1:], gains[1:]):
        out[..., :3] += g * images[t][..., :3]
    return out


class CompositePass:
    """The composite shader, compiled once per renderer; its full-screen triangle serves every pass."""

    def __init__(self, shaders):
        import gpu
        from gpu_extras.batch import batch_for_shader
        self._gpu = gpu
        self.shader = shaders.fullscreen("composite", ("composite_frag.glsl",), ("o_color",),
                                         shaders.fullscreen_info(COMPOSITE_SAMPLERS, ("u_lobes",)))
        self.fullscreen = batch_for_shader(self.shader, 'TRIS',
                                           {"a_corner": [(-1.0, -1.0), (3.0, -1.0), (-1.0, 3.0)]})

    def draw(self, textures, gains):
        """Blend the textures times per-output gains over the bound framebuffer."""
        gpu = self._gpu
        gpu.state.blend_set('ALPHA_PREMULT')
        gpu.state.depth_test_set('NONE')
        self.shader.bind()
        for name, tex in zip(COMPOSITE_SAMPLERS, textures):
            self.shader.uniform_sampler(name, tex)
        self.shader.uniform_float("u_lobes", [float(g) for g in gains])
        self.fullscreen.draw(self.shader)
        gpu.state.blend_set('NONE')
