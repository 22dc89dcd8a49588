"""The built extension zip: Blender's validator accepts it, and it installs, enables, renders and
disables in an isolated Blender user folder (a fresh bpy process)."""
import glob
import os
import subprocess
import sys
import textwrap

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

INSTALL = textwrap.dedent("""
    import os, sys, tempfile
    os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="hl_install_")
    import bpy
    name = "bl_ext.user_default.hair_lookdev"
    bpy.ops.extensions.package_install_files(filepath=sys.argv[1], repo="user_default", enable_on_install=True)
    assert name in bpy.context.preferences.addons, "not enabled after install"
    import importlib, numpy as np
    groom = importlib.import_module(name + ".addon.groom")
    extract = importlib.import_module(name + ".addon.extract")
    composite = importlib.import_module(name + ".addon.render.composite")
    setup = importlib.import_module(name + ".addon.render_setup")
    srbf = importlib.import_module(name + ".precompute.srbf")
    params = importlib.import_module(name + ".precompute.params")
    r = setup.new_renderer()
    pos, off, rad = groom.straight_groom(50)
    r.set_geometry(extract.hair_geometry(pos, off, rad * 20))
    r.set_lighting(params.HairParams(), srbf.SRBFLights(np.array([[0.0, -1.0, 0.0]]), np.array([0.5]), np.ones((1, 3))))
    vp, eye, pf = extract.view_from_matrices(extract.look_at((0, -0.6, 0), (0, 0, 0)),
                                             extract.perspective(0.6, 1.0, 0.1, 10.0), 32)
    img = composite.beauty(r.render(vp, eye, 32, 32, pf))
    assert np.isfinite(img).all() and img[..., 3].max() > 0, "installed extension did not render"
    cache = bpy.utils.extension_path_user(name, path="cache")
    assert os.listdir(cache), "tables were not cached in the extension's user folder"
    bpy.ops.preferences.addon_disable(module=name)
    assert name not in bpy.context.preferences.addons
    print("INSTALL-OK")
""")


@pytest.fixture(scope="module")
def built_zips():
    r = subprocess.run(["make", "-s", "dist"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    zips = sorted(glob.glob(os.path.join(ROOT, "dist", "hair_lookdev-*-*.zip")))
    assert {os.path.basename(z).split("-")[-1] for z in zips} >= {"linux_x64.zip", "windows_x64.zip",
                                                                 "macos_arm64.zip"}
    return zips


def test_zips_hold_the_extension_but_not_tests_or_benchmarks(built_zips):
    import zipfile
    for z in built_zips:
        names = zipfile.ZipFile(z).namelist()
        assert "blender_manifest.toml" in names and "shaders/closed_form.glsl" in names
        assert not [n for n in names if n.startswith(("tests/", "bench/", ".venv", "__main__"))]
        assert sum(n.startswith("wheels/openexr") for n in names) == 1


def test_built_zip_validates_and_installs(built_zips):
    linux = next(z for z in built_zips if z.endswith("linux_x64.zip"))
    import support
    scripts = os.path.normpath(os.path.join(support.bundled_hdri_dir(), "..", "..", "..", "scripts"))
    cli = os.path.join(scripts, "addons_core", "bl_pkg", "cli")
    code = "import sys; sys.path.insert(0, sys.argv[1]); import blender_ext; sys.exit(blender_ext.main(sys.argv[2:]))"
    r = subprocess.run([sys.executable, "-c", code, cli, "validate", linux], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    env = {k: v for k, v in os.environ.items() if k not in ("BLENDER_USER_RESOURCES", "HAIR_LOOKDEV_CACHE")}
    r = subprocess.run([sys.executable, "-c", INSTALL, linux], capture_output=True, text=True, env=env, timeout=300)
    assert "INSTALL-OK" in r.stdout, r.stdout[-3000:] + r.stderr[-3000:]
