"""The batch render command: frames of an animated groom to layered EXRs, and clean failures."""
import os

import bpy
import numpy as np
import OpenEXR
import pytest
import support

import hair_lookdev
from hair_lookdev.addon import cli, groom


@pytest.fixture
def blend_file(clean_scene, tmp_path):
    scene = clean_scene
    pos, offsets, radius = groom.straight_groom(300)
    hair = groom.make_curves_object("Swatch", pos, offsets, radius * 20)
    hair.location = (0.0, 0.0, 0.0)
    hair.keyframe_insert("location", frame=1)
    hair.location = (0.05, 0.0, 0.0)
    hair.keyframe_insert("location", frame=3)
    cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    scene.collection.objects.link(cam)
    cam.location = (0.0, -0.6, 0.0)
    cam.rotation_euler = (np.pi / 2, 0.0, 0.0)
    scene.camera = cam
    scene.world = support.world_with_hdri("courtyard")
    path = str(tmp_path / "groom.blend")
    bpy.ops.wm.save_as_mainfile(filepath=path)
    yield path
    if hasattr(bpy.types.Object, "hair_look"):
        hair_lookdev.unregister()


def run(*args):
    return cli.main(["render", *args])


def test_three_frames_to_layered_exr(blend_file, tmp_path, capsys):
    out = str(tmp_path / "frames")
    assert run(blend_file, "--frames", "1-3", "--resolution", "48x48", "--output", out, "--lights", "8") == 0
    log = capsys.readouterr().out
    assert log.count("frame ") == 3
    beauties = []
    for frame in (1, 2, 3):
        path = os.path.join(out, f"frame_{frame:04d}.exr")
        channels = OpenEXR.File(path).parts[0].channels
        assert {"R.RGBA", "TT.RGBA", "TRT.RGBA", "beauty.RGBA"} <= set(channels), set(channels)
        b = channels["beauty.RGBA"].pixels
        assert np.all(np.isfinite(b)) and b[..., 3].max() > 0.1
        beauties.append(b)
        assert os.path.isfile(path[:-4] + ".png")
    assert np.abs(beauties[0] - beauties[2]).max() > 1e-3, "the animated groom moves between frames"
    mtime = os.path.getmtime(os.path.join(out, "frame_0002.exr"))
    assert run(blend_file, "--frames", "1-3", "--resolution", "48x48", "--output", out, "--lights", "8",
               "--skip-existing") == 0
    assert os.path.getmtime(os.path.join(out, "frame_0002.exr")) == mtime


@pytest.mark.parametrize("args, reason", [
    (("--camera", "NoSuchCamera"), "no camera"),
    (("--frames", "5-2"), "bad frame range"),
    (("--frames", "one"), "bad frame range"),
    (("--resolution", "big"), "bad resolution"),
    (("--env", "/nonexistent/map.exr"), "environment file not found"),
])
def test_failures_exit_non_zero_with_one_line(blend_file, tmp_path, capsys, args, reason):
    assert run(blend_file, "--output", str(tmp_path / "x"), *args) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and reason in err[0]


def test_missing_blend_file(tmp_path, capsys):
    assert run(str(tmp_path / "missing.blend")) == 1
    assert "blend file not found" in capsys.readouterr().err


def test_help_exits_zero(capsys):
    assert cli.main(["render", "--help"]) == 0
    assert "--frames" in capsys.readouterr().out


def test_blender_cli_command_is_registered_and_renders_the_open_scene(blend_file, tmp_path):
    """``blender -b scene.blend -c hair_lookdev render ...``: registering the add-on registers the command
    with bpy.utils.register_cli_command, and its handler (what Blender calls with the arguments after the
    command name, the file already open) renders the open scene; unregistering removes it.  (This machine
    has the bpy module only, which never parses ``-c``: the handler is called as Blender would.)"""
    bpy.ops.wm.open_mainfile(filepath=blend_file)
    hair_lookdev.register()
    assert cli._cli_handle is not None
    out = str(tmp_path / "cli")
    assert cli.blender_command(["render", "--frames", "2-2", "--resolution", "32x32", "--output", out,
                                "--lights", "4"]) == 0
    assert os.path.isfile(os.path.join(out, "frame_0002.exr"))
    assert cli.blender_command(["render", "--frames", "9-1", "--output", out]) == 1
    hair_lookdev.unregister()
    assert cli._cli_handle is None


def test_an_interrupted_batch_leaves_complete_frames_and_resumes(blend_file, tmp_path, monkeypatch):
    """Ctrl-C while frame 2's EXR is half written: frame 1 is complete, frame 2 is absent (no partial or
    temporary file); --skip-existing then renders 2 and 3 and keeps 1."""
    out = tmp_path / "frames"
    real, calls = OpenEXR.File, []

    class InterruptedOnSecondFrame:
        def __init__(self, *args):
            self.file = real(*args)

        def __getattr__(self, name):                 # reads (the table cache) pass through
            return getattr(self.file, name)

        def write(self, path):
            calls.append(path)
            if len(calls) == 2:
                with open(path, "wb") as f:
                    f.write(b"v/1\x01 half a file")
                raise KeyboardInterrupt
            self.file.write(path)
    monkeypatch.setattr(OpenEXR, "File", InterruptedOnSecondFrame)
    with pytest.raises(KeyboardInterrupt):
        run(blend_file, "--frames", "1-3", "--resolution", "32x32", "--output", str(out), "--lights", "6")
    monkeypatch.setattr(OpenEXR, "File", real)
    assert sorted(os.listdir(out)) == ["frame_0001.exr", "frame_0001.png"]
    first = os.path.getmtime(out / "frame_0001.exr")
    assert run(blend_file, "--frames", "1-3", "--resolution", "32x32", "--output", str(out), "--lights", "6",
               "--skip-existing") == 0
    assert sorted(os.listdir(out)) == [f"frame_000{i}.{e}" for i in (1, 2, 3) for e in ("exr", "png")]
    assert os.path.getmtime(out / "frame_0001.exr") == first
    for i in (1, 2, 3):
        assert "beauty.RGBA" in OpenEXR.File(str(out / f"frame_000{i}.exr")).parts[0].channels
