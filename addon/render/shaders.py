"""Shader builds of the passes (docs/platform.md §2.3): the ribbon, occluder and full-screen create-infos,
compiled with Blender's log (``gpu_util.compile_shader``) and counted; the ``#define``s generated from
Python (table axes, closed-form constants)."""
from __future__ import annotations

from ...precompute import closed_form, tables as tables_mod
from .geometry import VERTEX_CORE, VERTEX_STRANDS
from .gpu_util import compile_shader, shader_source

CLOSED_FORM_CONSTANTS = ("TT_WINDOW", "TT_KEPT_MIN")   # stated in closed_form.py, #defined for the shader


def glsl_float(x: float) -> str:
    s = repr(float(x))
    return s if ("." in s or "e" in s) else s + ".0"


def table_axis_defines() -> str:
    """#defines of every table axis (lo, hi, n) from precompute.tables.LAYOUT, for shaders/tables.glsl."""
    lines = []
    for name, (x, y, _) in tables_mod.LAYOUT.items():
        for tag, axis in (("X", x), ("Y", y)):
            lines.append(f"#define TABLE_AXES_{name}_{tag} vec3({glsl_float(axis.lo)}, "
                         f"{glsl_float(axis.hi)}, {glsl_float(axis.n)})")
    return "\n".join(lines) + "\n"


def closed_form_defines() -> str:
    """#defines of the closed form's constants that only Python states (precompute/closed_form.py)."""
    return "".join(f"#define {name} {glsl_float(getattr(closed_form, name))}\n"
                   for name in CLOSED_FORM_CONSTANTS)


class ShaderBuilder:
    """Compiles the renderer's shaders, counting them in ``counters.shader_compiles``."""

    def __init__(self, counters):
        import gpu
        self._gpu = gpu
        self.counters = counters

    def compile(self, name, info, outputs, vertex, fragments, prefix=""):
        """Finish a create-info (outputs: names of VEC4s or (type, name) pairs; the vertex file; the
        fragment files; both stages after ``prefix``), compile and count it."""
        for slot, out in enumerate(outputs):
            kind, out = out if isinstance(out, tuple) else ('VEC4', out)
            info.fragment_out(slot, kind, out)
        info.vertex_source(prefix + shader_source(vertex))
        info.fragment_source(prefix + shader_source(*fragments))
        self.counters.shader_compiles += 1
        return compile_shader(name, info)

    def ribbons(self, name, fragments, outputs, strands):
        """A shader over the strand ribbons (shaders/gbuffer_vert.glsl) with the given fragment stage, over
        the full vertex (``strands``, with STRAND_PARAMETERS defined) or its geometry only."""
        gpu = self._gpu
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
        return self.compile(name, info, outputs, "gbuffer_vert.glsl", fragments,
                            "#define STRAND_PARAMETERS\n" if strands else "")

    def occluder(self):
        info = self._gpu.types.GPUShaderCreateInfo()
        info.push_constant('MAT4', "u_view_proj")
        info.vertex_in(0, 'VEC3', "a_pos")
        return self.compile("occluder", info, ("o_tau",), "occluder_vert.glsl", ("occluder_frag.glsl",))

    def fullscreen_info(self, samplers=(), vec4_constants=(), writes_depth=False):
        """The create-info of a full-screen-triangle shader with the given samplers and vec4 push constants."""
        info = self._gpu.types.GPUShaderCreateInfo()
        for slot, sampler in enumerate(samplers):
            info.sampler(slot, 'FLOAT_2D', sampler)
        for constant in vec4_constants:
            info.push_constant('VEC4', constant)
        info.vertex_in(0, 'VEC2', "a_corner")
        if writes_depth:
            info.depth_write('ANY')
        return info

    def fullscreen(self, name, fragments, outputs, info, prefix=""):
        return self.compile(name, info, outputs, "fullscreen_vert.glsl", fragments, prefix)
