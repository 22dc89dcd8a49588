"""Test-only entry points of the renderer: shading a G-buffer given as arrays (the shader-vs-numpy tests)."""
import numpy as np

from hair_lookdev.addon.render.gbuffer import OPAQUE_TAU
from hair_lookdev.addon.render.gpu_util import rgba_texture
from hair_lookdev.addon.render.renderer import read_outputs


def shade_gbuffer(renderer, tangent, normal, view, sigma=None, shift=None, width=None, optics=None, scatter=None):
    """Run the shading pass (no opacity maps: V = 1, n = 0) on a G-buffer given as arrays, rows top-down:
    tangent, major axis, direction to the viewer (H, W, 3); absorption override (H, W, 4: rgb, weight),
    shift and width scales per lobe (H, W, 3 each), optics overrides (H, W, 2: IOR or 0, eccentricity
    or 0) and scattering scales (H, W, 4: glint, caustic width, d_f, d_b); every pixel a fully
    covered hair pixel.  The views come from an eye at the origin and positions -view."""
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
    return read_outputs(renderer.shade(textures, w, h, (0.0, 0.0, 0.0, 1.0))[0], w, h)
