"""The batch render command: frames of an animated groom to layered EXRs and PNGs as pipelines and
Blender read them (checked with OpenImageIO and Blender's own image loader), and clean failures."""
import json
import os
import stat

import bpy
import numpy as np
import OpenEXR
import OpenImageIO as oiio
import pytest
import support
from bpy_extras.object_utils import world_to_camera_view
from mathutils import Vector

import hair_lookdev
from hair_lookdev.addon import batch, cli, groom
from hair_lookdev.precompute import images

AOVS = ("R", "TT", "TRT", "MS")
CHANNELS = sorted(list("RGBA") + [f"{layer}.{c}" for layer in AOVS for c in "RGBA"])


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


def edited(blend_file, path, edit):
    """A copy of the .blend file at ``path`` after ``edit(scene)``."""
    bpy.ops.wm.open_mainfile(filepath=blend_file)
    edit(bpy.context.scene)
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    return str(path)


def read_oiio(path):
    """(spec, pixels (H, W, C) float32, rows top-down) of an image through OpenImageIO."""
    inp = oiio.ImageInput.open(str(path))
    assert inp is not None, oiio.geterror()
    try:
        return inp.spec(), inp.read_image(format="float")
    finally:
        inp.close()


def layer(spec, pixels, name):
    """The (H, W, 4) RGBA of a layer ('' the main one) by OpenImageIO's channel names."""
    names = list(spec.channelnames)
    return pixels[..., [names.index(f"{name}.{c}" if name else c) for c in "RGBA"]]


def camera_pixels(scene, points, size):
    """(x, y) pixel coordinates (rows top-down) of world points in the scene camera, by Blender's own
    projection (bpy_extras.object_utils.world_to_camera_view) at the scene's resolution set to ``size``."""
    scene.render.resolution_x, scene.render.resolution_y = size
    scene.render.resolution_percentage = 100
    ndc = np.array([world_to_camera_view(scene, scene.camera, Vector(p)) for p in points])
    return np.stack([ndc[:, 0] * size[0], (1.0 - ndc[:, 1]) * size[1]], -1), ndc[:, 2]


def test_three_frames_to_layered_exr(blend_file, tmp_path, capsys):
    out = str(tmp_path / "frames")
    assert run(blend_file, "--frames", "1-3", "--resolution", "48x48", "--output", out, "--lights", "8") == 0
    log = capsys.readouterr().out
    assert log.count("frame ") == 3
    beauties = []
    for frame in (1, 2, 3):
        path = os.path.join(out, f"frame_{frame:04d}.exr")
        channels = OpenEXR.File(path).parts[0].channels
        assert {"RGBA", *AOVS} == set(channels), set(channels)
        b = channels["RGBA"].pixels
        assert np.all(np.isfinite(b)) and b[..., 3].max() > 0.1
        beauties.append(b)
        assert os.path.isfile(path[:-4] + ".png")
    assert np.abs(beauties[0] - beauties[2]).max() > 1e-3, "the animated groom moves between frames"
    mtime = os.path.getmtime(os.path.join(out, "frame_0002.exr"))
    assert run(blend_file, "--frames", "1-3", "--resolution", "48x48", "--output", out, "--lights", "8",
               "--skip-existing") == 0
    assert os.path.getmtime(os.path.join(out, "frame_0002.exr")) == mtime


def test_exr_is_a_standard_multilayer_file(blend_file, tmp_path):
    """OpenImageIO reads the beauty as the main layer R, G, B, A (alpha 'A') and R, TT, TRT, MS as
    <layer>.R .. <layer>.A, 20 channels in one image; the beauty is the gain-weighted sum of the layers
    the header's look records; the header's worldToCamera and worldToNDC project points where Blender's
    own camera projection does; Blender's loader sees one multilayer image whose passes are Combined
    (with its Alpha) and the four layers."""
    size = (64, 48)
    out = tmp_path / "frames"
    assert run(blend_file, "--frames", "2", "--resolution", "x".join(map(str, size)), "--output", str(out),
               "--lights", "6") == 0
    path = out / "frame_0002.exr"
    spec, pixels = read_oiio(path)
    assert sorted(spec.channelnames) == CHANNELS and spec.nchannels == 20
    assert spec.channelnames[spec.alpha_channel] == "A"
    assert spec.getattribute("oiio:subimages") == 1
    main = layer(spec, pixels, "")
    assert main[..., 3].max() > 0.5
    looks = json.loads(spec.getattribute("hairLookdev:looks"))
    assert list(looks) == ["Swatch"] and looks["Swatch"]["lights"]["count"] == 6
    gains = looks["Swatch"]["gains"]
    np.testing.assert_allclose(main[..., :3], sum(gains[a] * layer(spec, pixels, a)[..., :3] for a in AOVS),
                               rtol=1e-5, atol=1e-6)
    for a in AOVS:
        np.testing.assert_array_equal(layer(spec, pixels, a)[..., 3], main[..., 3])

    scene = bpy.context.scene                                     # the file the render opened
    points = np.random.default_rng(4).uniform((-0.2, -0.3, -0.15), (0.2, 0.3, 0.15), (12, 3))
    expect, depth = camera_pixels(scene, points, size)
    homogeneous = np.concatenate([points, np.ones((len(points), 1))], -1)
    ndc = homogeneous @ np.array(spec.getattribute("worldToNDC")).reshape(4, 4)
    np.testing.assert_allclose(ndc[:, :2] / ndc[:, 3:] * size, expect, atol=1e-3)
    camera = homogeneous @ np.array(spec.getattribute("worldToCamera")).reshape(4, 4)
    np.testing.assert_allclose(camera[:, 2], depth, atol=1e-5)    # +z: the view direction
    np.testing.assert_array_equal(camera[:, 0] > 0, expect[:, 0] > size[0] / 2)   # +x: right
    np.testing.assert_array_equal(camera[:, 1] > 0, expect[:, 1] < size[1] / 2)   # +y: up

    img = bpy.data.images.load(str(path), check_existing=False)
    tree = bpy.data.node_groups.new("Read", "CompositorNodeTree")
    try:
        assert len(img.pixels) == 0 and img.type == 'MULTILAYER'      # (reading pixels loads it)
        node = tree.nodes.new("CompositorNodeImage")
        node.image = img
        assert sorted(o.name for o in node.outputs) == sorted(("Combined", "Alpha") + AOVS)
    finally:
        bpy.data.node_groups.remove(tree)
        bpy.data.images.remove(img)


def test_png_goes_through_the_scene_colour_management(blend_file, tmp_path):
    """With AgX, a look and an exposure, the PNG equals what Blender writes for the same linear pixels
    (its own save of the frame's EXR, Image.save_render with the scene), not the plain sRGB curve; the
    scene's own output format (multilayer EXR here) is restored after."""
    def agx(scene):
        scene.view_settings.view_transform = 'AgX'
        scene.view_settings.look = 'AgX - Punchy'
        scene.view_settings.exposure = 1.5
        scene.render.image_settings.media_type = 'MULTI_LAYER_IMAGE'
    blend = edited(blend_file, tmp_path / "agx.blend", agx)
    out = tmp_path / "frames"
    assert run(blend, "--frames", "1", "--resolution", "48x48", "--output", str(out), "--lights", "6") == 0
    scene = bpy.context.scene
    assert scene.render.image_settings.file_format == 'OPEN_EXR_MULTILAYER'
    reference = tmp_path / "blender.png"
    scene.render.image_settings.media_type = 'IMAGE'
    scene.render.image_settings.file_format = 'PNG'
    scene.render.image_settings.color_mode = 'RGBA'
    scene.render.image_settings.color_depth = '8'
    img = bpy.data.images.load(str(out / "frame_0001.exr"), check_existing=False)
    img.save_render(str(reference), scene=scene)
    bpy.data.images.remove(img)
    spec, ours = read_oiio(out / "frame_0001.png")
    _, theirs = read_oiio(reference)
    assert spec.format == oiio.UINT8 and spec.nchannels == 4
    np.testing.assert_array_equal(ours, theirs)
    beauty = layer(*read_oiio(out / "frame_0001.exr"), "")
    hair = beauty[..., 3] > 0.5
    plain = np.round(images.srgb_encode(beauty[..., :3]) * 255.0) / 255.0
    assert hair.sum() > 20 and np.abs(ours[..., :3] - plain)[hair].mean() > 0.05


def test_meshes_are_holdouts(blend_file, tmp_path):
    """A plane in front of half the swatch and of empty space: colour and alpha 0 over the whole plane in
    every layer (Blender's holdout), the hair beside it drawn."""
    corners = ((0.0, -0.2, -0.12), (0.1, -0.2, -0.12), (0.1, -0.2, 0.12), (0.0, -0.2, 0.12))

    def plane(scene):
        mesh = bpy.data.meshes.new("Card")
        mesh.from_pydata(corners, [], [(0, 1, 2, 3)])
        scene.collection.objects.link(bpy.data.objects.new("Card", mesh))
    blend = edited(blend_file, tmp_path / "card.blend", plane)
    size = (64, 64)
    out = tmp_path / "frames"
    assert run(blend, "--frames", "1", "--resolution", "64x64", "--output", str(out), "--lights", "6") == 0
    spec, pixels = read_oiio(out / "frame_0001.exr")
    xy, _ = camera_pixels(bpy.context.scene, corners, size)
    (x0, y0), (x1, y1) = np.ceil(xy.min(0)).astype(int) + 1, np.floor(xy.max(0)).astype(int) - 1
    assert x1 - x0 > 8 and y1 - y0 > 20
    for name in ("",) + AOVS:
        covered = layer(spec, pixels, name)[y0:y1, x0:x1]
        assert np.all(covered == 0.0), f"layer {name!r}: {np.abs(covered).max(axis=(0, 1))} under the mesh"
    assert layer(spec, pixels, "")[:, :x0 - 2, 3].max() > 0.5, "the hair left of the mesh is drawn"


@pytest.mark.parametrize("umask", [0o022, 0o002])
def test_outputs_honour_the_umask(blend_file, tmp_path, umask):
    """Frames and PNGs get mode 0666 less the umask (readable on a shared farm), also when written over."""
    out = tmp_path / "frames"
    previous = os.umask(umask)
    try:
        for _ in range(2):                                   # a new frame, then one written over it
            assert run(blend_file, "--frames", "1", "--resolution", "16x16", "--output", str(out),
                       "--lights", "4") == 0
            for name in ("frame_0001.exr", "frame_0001.png"):
                assert oct(stat.S_IMODE(os.stat(out / name).st_mode)) == oct(0o666 & ~umask), name
    finally:
        os.umask(previous)


def test_skip_existing_renders_again_what_is_incomplete(blend_file, tmp_path):
    """--skip-existing keeps a frame whose EXR reads back whole with every layer and whose PNG exists;
    it renders again a truncated EXR, a missing PNG (a PNG write that failed) and an EXR lacking a layer."""
    out = tmp_path / "frames"
    args = (blend_file, "--frames", "1-4", "--resolution", "24x24", "--output", str(out), "--lights", "4")
    assert run(*args) == 0
    data = (out / "frame_0002.exr").read_bytes()
    (out / "frame_0002.exr").write_bytes(data[:len(data) // 2])
    (out / "frame_0003.png").unlink()
    kept = OpenEXR.File(str(out / "frame_0004.exr")).parts[0].channels
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, {k: v.pixels for k, v in kept.items() if k != "MS"}).write(str(out / "frame_0004.exr"))
    before = {p.name: os.stat(p).st_mtime_ns for p in out.iterdir()}
    assert run(*args, "--skip-existing") == 0
    after = {p.name: os.stat(p).st_mtime_ns for p in out.iterdir()}
    assert after["frame_0001.exr"] == before["frame_0001.exr"] and after["frame_0001.png"] == before["frame_0001.png"]
    for frame in (2, 3, 4):
        assert after[f"frame_000{frame}.exr"] != before[f"frame_000{frame}.exr"], frame
        spec, pixels = read_oiio(out / f"frame_000{frame}.exr")
        assert sorted(spec.channelnames) == CHANNELS and pixels.shape == (24, 24, 20)
        assert read_oiio(out / f"frame_000{frame}.png")[1].shape == (24, 24, 4)


def test_output_paths_as_blender_writes_them(blend_file, tmp_path):
    """--output as Blender's render output path: // is the .blend file's folder, the last run of # the
    frame number (negative frames as Blender writes them); a folder without # holds frame_####; the
    names equal Blender's own RenderSettings.frame_path of the same pattern."""
    pattern = "//renders/shot_##_v####"
    assert run(blend_file, "--frames", "-3--2", "--resolution", "16x16", "--output", pattern, "--lights", "4") == 0
    folder = tmp_path / "plain"
    assert run(blend_file, "--frames", "-1", "--resolution", "16x16", "--output", str(folder), "--lights", "4") == 0
    render = bpy.context.scene.render
    render.use_file_extension = False
    expected = []
    for path, frame in ((pattern, -3), (pattern, -2), (str(folder / "frame_####"), -1)):
        render.filepath = path
        expected += [render.frame_path(frame=frame) + ext for ext in (".exr", ".png")]
    assert sorted(str(p) for p in tmp_path.glob("*/*") if p.suffix in (".exr", ".png")) == sorted(expected)
    assert str(tmp_path / "renders" / "shot_##_v-0003.exr") in expected


def test_a_path_relative_to_an_unsaved_file_is_an_error(clean_scene):
    with pytest.raises(batch.BatchError, match="relative to the .blend file, which is not saved"):
        batch.frame_paths("//renders/shot_####", 1)


@pytest.mark.parametrize("text, frames", [("-5--2", [-5, -4, -3, -2]), ("-3", [-3]), ("-2-1", [-2, -1, 0, 1]),
                                          ("7", [7]), (" 1 - 3 ", [1, 2, 3]), ("1048574", [1048574])])
def test_frame_ranges_as_in_blender(clean_scene, text, frames):
    assert batch.frame_range(text, clean_scene) == frames


@pytest.mark.parametrize("args, reason", [
    (("--camera", "NoSuchCamera"), "no camera"),
    (("--frames", "5-2"), "bad frame range"),
    (("--frames", "one"), "bad frame range"),
    (("--frames", "1048570-1048575"), "Blender's frames run from -1048574 to 1048574"),
    (("--frames", "-1048575"), "Blender's frames run from -1048574 to 1048574"),
    (("--lights", "0"), "bad light count --lights 0"),
    (("--lights", "-3"), "bad light count --lights -3"),
    (("--resolution", "big"), "bad resolution"),
    (("--env", "/nonexistent/map.exr"), "environment file not found"),
])
def test_failures_exit_non_zero_with_one_line(blend_file, tmp_path, capsys, args, reason):
    assert run(blend_file, "--output", str(tmp_path / "x"), "--resolution", "16x16", *args) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and reason in err[0]
    assert not (tmp_path / "x").exists()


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
        assert "RGBA" in OpenEXR.File(str(out / f"frame_000{i}.exr")).parts[0].channels
