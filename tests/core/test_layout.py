"""The package layout rules of the design card: precompute never imports bpy, the renderer (addon/render)
imports Blender's gpu module and precompute but never bpy or the rest of addon, the manifest is valid."""
import ast
import os
import subprocess
import sys

import support

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _python_files(folder):
    for base, _, files in os.walk(os.path.join(ROOT, folder)):
        for f in files:
            if f.endswith(".py"):
                yield os.path.join(base, f)


def _imports(path):
    tree = ast.parse(open(path, encoding="utf-8").read(), path)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            yield node.module.split(".")[0]


def test_precompute_imports_only_numpy_and_openexr():
    allowed = {"numpy", "OpenEXR", "Imath", "__future__"} | set(sys.stdlib_module_names)
    for path in _python_files("precompute"):
        bad = set(_imports(path)) - allowed
        assert not bad, f"{os.path.relpath(path, ROOT)} imports {sorted(bad)}: precompute is numpy-only"


def _relative_imports(path):
    """(level, module) of every relative import of a file."""
    tree = ast.parse(open(path, encoding="utf-8").read(), path)
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level:
            yield node.level, node.module or ""


def test_render_imports_gpu_and_precompute_but_never_bpy():
    """addon/render: the stdlib, numpy, Blender's gpu and gpu_extras, itself (``.x``) and precompute
    (``...precompute``); not bpy, and not the bpy layer (``..x``, the rest of addon)."""
    allowed = {"numpy", "gpu", "gpu_extras", "__future__"} | set(sys.stdlib_module_names)
    for path in _python_files(os.path.join("addon", "render")):
        name = os.path.relpath(path, ROOT)
        bad = set(_imports(path)) - allowed
        assert not bad, f"{name} imports {sorted(bad)}: the renderer never imports bpy"
        for level, module in _relative_imports(path):
            assert level == 1 or (level == 3 and module.split(".")[0] == "precompute"), \
                f"{name} imports {'.' * level}{module}: only addon/render itself and precompute"


def test_importing_precompute_loads_no_bpy():
    modules = sorted(os.path.splitext(os.path.basename(p))[0] for p in _python_files("precompute")
                     if not p.endswith("__init__.py"))
    code = ("import sys, conftest, importlib\n"
            f"for m in {modules!r}: importlib.import_module('hair_lookdev.precompute.' + m)\n"
            "assert 'bpy' not in sys.modules, 'bpy was imported'\n"
            "assert 'scipy' not in sys.modules, 'scipy was imported'\n")
    env = dict(os.environ, PYTHONPATH=os.path.join(ROOT, "tests"))
    r = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def _blender_ext(*args):
    scripts = os.path.join(os.path.dirname(support.bundled_hdri_dir()), "..", "..", "scripts")
    scripts = os.path.normpath(scripts)
    cli = os.path.join(scripts, "addons_core", "bl_pkg", "cli")
    tags = os.path.join(scripts, "modules", "_bpy_internal", "extensions", "tags.py")
    code = ("import sys; sys.path.insert(0, sys.argv[1]); import blender_ext; "
            "sys.exit(blender_ext.main(sys.argv[2:]))")
    return subprocess.run([sys.executable, "-c", code, cli, *args, "--valid-tags", tags],
                          capture_output=True, text=True)


def test_manifest_passes_blenders_validator():
    r = _blender_ext("validate", ROOT)
    assert r.returncode == 0, r.stdout + r.stderr


def test_validator_rejects_a_broken_manifest(tmp_path):
    text = open(os.path.join(ROOT, "blender_manifest.toml"), encoding="utf-8").read()
    (tmp_path / "blender_manifest.toml").write_text(text.replace('"3D View"', '"Hair"'))
    (tmp_path / "__init__.py").write_text("")
    r = _blender_ext("validate", str(tmp_path))
    assert r.returncode != 0 and "Hair" in (r.stdout + r.stderr)
