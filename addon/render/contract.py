"""What Python and the GLSL shaders must agree on, stated once here and written into the shaders as
``#define``s when they are built (docs/contract.md §1): the SHADE_FLAGS bits of a shading variant."""
from __future__ import annotations

# SHADE_FLAGS bits (docs/contract.md §1, §2): one shading variant per value, code a frame does not need left out
LOBE_BITS = {"R": 1, "TT": 2, "TRT": 4}
MULTIPLE_BIT, SHADOWS_BIT, MAPS_BIT, UPSAMPLE_BIT, DIRECTIONAL_BIT = 8, 16, 32, 64, 128
ECCENTRIC_BIT = 1024                            # eta*(phi_h) of elliptical fibres; without it eta* = eta
SEGMENT_CAP_BITS = {8: 0, 4: 256, 2: 512}       # the quality setting: most single-scattering segments
FLAGS = {"FLAG_R": LOBE_BITS["R"], "FLAG_TT": LOBE_BITS["TT"], "FLAG_TRT": LOBE_BITS["TRT"],
         "FLAG_MULTIPLE": MULTIPLE_BIT, "FLAG_SHADOWS": SHADOWS_BIT, "FLAG_MAPS": MAPS_BIT,
         "FLAG_UPSAMPLE": UPSAMPLE_BIT, "FLAG_DIRECTIONAL": DIRECTIONAL_BIT, "FLAG_ECCENTRIC": ECCENTRIC_BIT}


def flag_defines() -> str:
    """#defines of the SHADE_FLAGS bits, for shaders/dual_scattering.glsl, closed_form.glsl and
    shade_frag.glsl."""
    return "".join(f"#define {name} {bit}\n" for name, bit in FLAGS.items())
