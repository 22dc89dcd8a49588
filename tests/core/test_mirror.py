"""Every GLSL library shaders/X.glsl mirrors precompute/X.py (docs/contract.md §4): each of its functions has
a twin of the same name there (a leading underscore allowed), or is listed below as GPU-only with the
reason.  The pass stages (*_vert.glsl, *_frag.glsl) only wire inputs to outputs and have no twin."""
import ast
import os
import re

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
GLSL_FUNCTION = re.compile(r"^[A-Za-z_]\w*\s+([A-Za-z_]\w*)\s*\(", re.M)
GPU_ONLY = {
    "gaussians": {
        "safe_asin": "asin through atan: Mesa's asin is 4e-4 rad off; numpy's arcsin is exact",
        "linear_segment": "one segment of linear_quadrature, which numpy sums over all segments at once",
    },
    "tables": {
        "table_coordinate": "texel addressing of the packed table texture (numpy indexes arrays)",
        "table_fetch": "a bilinear texture fetch (numpy: Tables' interpolators)",
        "table_width": "a table's texel width in the packed texture",
        "width_table": "the texture lookup behind Tables.width",
    },
    "dual_scattering": {
        "add_circular_attenuation": "the loop body of lobe_attenuations, one lobe at a time",
        "expm1": "numpy's np.expm1, missing from GLSL",
        "smooth_integrand": "the integrand window_integral builds inline",
        "shade_lobe": "the per-light branch of shade (directional light or SRBF)",
    },
    "opacity": {
        "tile_origin": "texel origin of a light's tile in the packed opacity maps",
        "pixel_visibility": "composes pixel_depths, opacity_lookup and mesh_visibility per light",
    },
    "closed_form": {
        "eccentric_eta": "the ECCENTRIC variant switch around marschner.eta_star",
    },
}
# libraries with no numpy module of their own
UNPAIRED = {
    "gbuffer_read": "reads the G-buffer textures into the shading inputs (numpy takes arrays)",
    "view_depth": "one line shared by the passes; its twin is opacity.view_depth",
}


def glsl_libraries():
    for name in sorted(os.listdir(os.path.join(ROOT, "shaders"))):
        stem = name[:-len(".glsl")]
        if name.endswith(".glsl") and not stem.endswith(("_vert", "_frag")):
            yield stem


def glsl_functions(stem):
    return GLSL_FUNCTION.findall(open(os.path.join(ROOT, "shaders", stem + ".glsl"), encoding="utf-8").read())


def numpy_names(stem):
    tree = ast.parse(open(os.path.join(ROOT, "precompute", stem + ".py"), encoding="utf-8").read())
    return {n.name.lstrip("_") for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}


def test_every_glsl_library_has_a_numpy_module_or_a_reason():
    lone = [s for s in glsl_libraries()
            if s not in UNPAIRED and not os.path.isfile(os.path.join(ROOT, "precompute", s + ".py"))]
    assert not lone, f"shaders without a precompute/ twin of the same stem: {lone}"


def test_every_glsl_function_has_a_numpy_twin_or_is_gpu_only():
    missing = {}
    for stem in glsl_libraries():
        if stem in UNPAIRED:
            continue
        names = numpy_names(stem)
        lone = [f for f in glsl_functions(stem) if f not in names and f not in GPU_ONLY.get(stem, {})]
        if lone:
            missing[stem] = lone
    assert not missing, f"GLSL functions without a numpy twin of the same name (add one or list it): {missing}"


def test_gpu_only_lists_name_existing_functions_without_twins():
    stale = {stem: [f for f in names if f not in glsl_functions(stem) or f in numpy_names(stem)]
             for stem, names in GPU_ONLY.items()}
    assert not any(stale.values()), f"GPU_ONLY entries that are gone or now have a twin: {stale}"


def test_the_parser_finds_functions():
    assert glsl_functions("closed_form")[:2] == ["hair_frame", "longitudinal_product"]
    assert "attenuation" in glsl_functions("marschner") and "attenuation" in numpy_names("marschner")
