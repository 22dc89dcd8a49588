"""Without the OpenEXR wheel (an install where it failed): the extension registers and renders a groom
under the scene's world to numpy; writing an EXR, or a batch render, fails with one message naming the
wheel and the fix.  Run in a fresh Python whose ``import OpenEXR`` fails, since this one has the wheel."""
import os
import subprocess
import sys

TESTS = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

SCRIPT = r"""
import sys
sys.modules["OpenEXR"] = None                  # `import OpenEXR` raises ImportError from here on
import conftest                                # the repository as the package hair_lookdev
import warnings
import bpy
import numpy as np
import support
import hair_lookdev
from hair_lookdev.addon import batch, cli, groom
from hair_lookdev.addon.render_setup import new_renderer
from hair_lookdev.precompute import images

bpy.ops.wm.read_factory_settings(use_empty=True)
hair_lookdev.register()
assert hasattr(bpy.types.Object, "hair_look"), "registered"
scene = bpy.context.scene
pos, offsets, radius = groom.straight_groom(200)
groom.make_curves_object("Swatch", pos, offsets, radius * 20)
cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
scene.collection.objects.link(cam)
cam.location, cam.rotation_euler = (0.0, -0.6, 0.0), (np.pi / 2, 0.0, 0.0)
scene.camera = cam
scene.world = support.world_with_hdri("courtyard")
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    renderer = new_renderer()                  # tables baked (their EXR cache cannot be written)
assert any("OpenEXR" in str(w.message) for w in caught), [str(w.message) for w in caught]
fit = batch.light_fitter(*batch.environment(scene, None))
layers, _ = batch.render_frame(scene, cam, renderer, fit, (32, 32), 6)
assert layers[""][..., 3].max() > 0.5 and np.all(np.isfinite(layers[""])), "rendered"
try:
    images.write_exr(sys.argv[1] + "/frame.exr", layers)
except images.OpenEXRMissing as e:
    print("WRITE:", e)
bpy.ops.wm.save_as_mainfile(filepath=sys.argv[1] + "/scene.blend")
print("RC:", cli.main(["render", sys.argv[1] + "/scene.blend", "--frames", "1", "--resolution", "16x16",
                       "--output", sys.argv[1] + "/frames"]))
hair_lookdev.unregister()
"""


def test_registers_and_renders_without_the_wheel_and_names_it_when_an_exr_is_written(tmp_path):
    env = dict(os.environ, PYTHONPATH=TESTS,
               HAIR_LOOKDEV_CACHE=str(tmp_path / "cache"))
    r = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path)], env=env, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    write = next(line for line in r.stdout.splitlines() if line.startswith("WRITE:"))
    assert "OpenEXR Python wheel (OpenEXR==3.5.3)" in write and "pip install OpenEXR==3.5.3" in write
    assert "RC: 1" in r.stdout
    errors = [line for line in r.stderr.splitlines() if line.startswith("hair_lookdev: error:")]
    assert len(errors) == 1 and "OpenEXR Python wheel" in errors[0] and "reinstall the extension" in errors[0]
    assert sorted(os.listdir(tmp_path)) == ["cache", "scene.blend"]
