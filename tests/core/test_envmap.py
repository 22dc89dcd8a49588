"""Environment maps: EXR loading and bad input, Blender's equirect convention, texel solid angles,
area-correct resampling (docs/algorithm.md §4.4, §4.5 step 1, §15 "SRBF lighting"; docs/platform.md §5)."""
import math
import warnings

import numpy as np
import OpenEXR
import pytest
from scipy import integrate

import support
from hair_lookdev.precompute import envmap, srbf
from hair_lookdev.precompute.envmap import EnvMap, EnvMapError, EnvMapWarning

RNG = np.random.default_rng(7)
HEADER = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}


def _unit(n):
    d = RNG.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def _cycles_uv(d):
    """Cycles direction_to_equirectangular_range with range (-2π, π, -π, π) (projection.h)."""
    u = (np.arctan2(d[..., 1], d[..., 0]) - math.pi) / (-2.0 * math.pi)
    v = (np.arccos(d[..., 2]) - math.pi) / (-math.pi)
    return u, v


def _write_exr(path, channels):
    OpenEXR.File(dict(HEADER), channels).write(str(path))      # (the binding writes the data window into it)
    return str(path)


# ---------------------------------------------------------------- convention §4.4

def test_equirect_orientation():
    axes = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]])
    u, v = envmap.direction_to_uv(axes)
    assert u[0] == pytest.approx(0.5) and v[0] == pytest.approx(0.5)      # +X: image centre
    assert u[1] == pytest.approx(0.25) and u[2] == pytest.approx(0.75)    # +Y at u = 0.25
    assert v[3] == pytest.approx(1.0) and v[4] == pytest.approx(0.0)      # +Z: top row (v = 1)
    d = envmap.texel_directions(64, 128)
    assert d[0, :, 2].min() > 0.99 and d[-1, :, 2].max() < -0.99           # row 0 is +Z
    assert np.degrees(np.arccos(d[31:33, 63:65] @ [1.0, 0, 0])).max() < 2.0  # centre is +X
    assert np.degrees(np.arccos(d[31:33, 31:33] @ [0, 1.0, 0])).max() < 2.0  # u = 0.25 is +Y


def test_equirect_matches_cycles_formula():
    d = _unit(2000)
    u, v = envmap.direction_to_uv(d)
    uc, vc = _cycles_uv(d)
    assert np.allclose(u, uc % 1.0, atol=1e-12) and np.allclose(v, vc, atol=1e-12)


def test_equirect_round_trip():
    d = _unit(5000)
    back = envmap.uv_to_direction(*envmap.direction_to_uv(d))
    assert np.abs(back - d).max() < 1e-6
    u, v = RNG.random(5000), RNG.uniform(1e-3, 1 - 1e-3, 5000)
    u2, v2 = envmap.direction_to_uv(envmap.uv_to_direction(u, v))
    assert np.abs(u2 - u).max() < 1e-6 and np.abs(v2 - v).max() < 1e-6


@pytest.mark.parametrize("h", [1, 2, 7, 64, 512])
def test_solid_angles_sum_to_4pi(h):
    assert abs(envmap.texel_solid_angles(h, 2 * h).sum() - 4 * math.pi) < 1e-6


def test_solid_angles_match_quadrature():
    h, w = 16, 32
    omega = envmap.texel_solid_angles(h, w)
    for r in (0, 3, 8, 15):
        exact, _ = integrate.dblquad(lambda t, p: math.sin(t), 0, 2 * math.pi / w,
                                     r * math.pi / h, (r + 1) * math.pi / h)
        assert omega[r, 5] == pytest.approx(exact, rel=1e-10)
    mid = (2 * math.pi / 512) * (math.pi / 256) * np.sin(np.pi * (np.arange(256) + 0.5) / 256)
    assert np.allclose(envmap.texel_solid_angles(256, 512)[:, 0], mid, rtol=1e-4)


# ---------------------------------------------------------------- area-correct resampling §4.5 step 1

def _power(img):
    h, w = img.shape[:2]
    z = np.cos(np.pi * np.arange(h + 1) / h)
    return np.einsum("h,hwc->c", (2 * math.pi / w) * (z[:-1] - z[1:]), img)


def test_downsample_dividing_equals_block_average():
    img = RNG.lognormal(size=(64, 128, 3))
    out = envmap.downsample(img, 8, 16)
    z = np.cos(np.pi * np.arange(65) / 64)
    omega = np.repeat(((z[:-1] - z[1:]) * 2 * math.pi / 128)[:, None], 128, axis=1)
    for R in range(8):
        for C in range(16):
            blk, wb = img[8 * R:8 * R + 8, 8 * C:8 * C + 8], omega[8 * R:8 * R + 8, 8 * C:8 * C + 8]
            assert np.allclose(out[R, C], np.einsum("ij,ijc->c", wb, blk) / wb.sum(), rtol=1e-12)


def test_downsample_non_dividing_matches_overlap_integrals():
    h, w, h2, w2 = 6, 12, 4, 8
    img = RNG.lognormal(size=(h, w, 3))
    out = envmap.downsample(img, h2, w2)
    zf, zc = np.cos(np.pi * np.arange(h + 1) / h), np.cos(np.pi * np.arange(h2 + 1) / h2)
    for R in range(h2):
        for C in range(w2):
            acc = np.zeros(3)
            for r in range(h):
                dz = max(0.0, min(zf[r], zc[R]) - max(zf[r + 1], zc[R + 1]))
                for c in range(w):
                    du = max(0.0, min((c + 1) / w, (C + 1) / w2) - max(c / w, C / w2))
                    acc += dz * du * img[r, c]
            assert np.allclose(out[R, C], acc / ((zc[R] - zc[R + 1]) / w2), rtol=1e-12)


@pytest.mark.parametrize("size", [(64, 128), (50, 100), (700, 1400), (512, 1024)])
def test_downsample_preserves_power(size):
    img = RNG.lognormal(size=(512, 1024, 3)) * (RNG.random((512, 1024, 1)) < 0.01) * 1e4
    assert np.allclose(_power(envmap.downsample(img, *size)), _power(img), rtol=1e-12)


def test_downsample_keeps_dtype_and_constants():
    img = np.full((32, 64, 3), 2.5, np.float32)
    out = envmap.downsample(img, 10, 20)
    assert out.dtype == np.float32 and np.allclose(out, 2.5, rtol=1e-6)


# ---------------------------------------------------------------- EXR loading

def test_load_bundled_hdri_orientation():
    """Brightest directions of the bundled maps (docs/platform.md §5.3 table) prove rows and u."""
    table = {"city": (0.54, -0.40, 0.74), "courtyard": (-0.89, -0.39, 0.25),
             "forest": (0.76, -0.55, 0.34), "interior": (0.02, 0.54, 0.84),
             "night": (0.20, 0.97, 0.11), "studio": (-0.53, 0.85, 0.06),
             "sunrise": (0.80, -0.58, 0.14), "sunset": (0.81, -0.59, 0.06)}
    for name in support.HDRI_NAMES:
        env = EnvMap.from_file(support.hdri_path(name))
        assert env.radiance.shape == (512, 1024, 3) and env.radiance.dtype == np.float32
        lum = env.radiance @ np.array([0.2126, 0.7152, 0.0722], np.float32)
        r, c = np.unravel_index(np.argmax(lum), lum.shape)
        d = envmap.uv_to_direction((c + 0.5) / 1024, 1 - (r + 0.5) / 512)
        assert np.abs(d - table[name]).max() < 0.02, (name, d)
        assert env.warnings == []                       # DWA noise negatives are clamped silently
        assert env.radiance.min() >= 0.0


def test_power_and_luminance():
    env = EnvMap.from_file(support.hdri_path("forest"))
    rad = env.radiance.astype(np.float64)
    assert np.allclose(env.power(), _power(rad), rtol=1e-10)
    assert np.allclose(env.luminance(), rad @ [0.2126, 0.7152, 0.0722], rtol=1e-12)


@pytest.mark.parametrize("dtype", [np.float32, np.float16])
def test_load_grouped_rgb_and_rgba(tmp_path, dtype):
    img = RNG.random((8, 16, 4)).astype(dtype)
    rgb = envmap.load_exr(_write_exr(tmp_path / "rgb.exr", {"RGB": img[..., :3].copy()}))
    rgba = envmap.load_exr(_write_exr(tmp_path / "rgba.exr", {"RGBA": img}))
    for out in (rgb, rgba):
        assert out.dtype == np.float32 and out.shape == (8, 16, 3)
        assert np.array_equal(out, img[..., :3].astype(np.float32))


def test_load_separate_and_mixed_type_channels(tmp_path):
    r, g, b = (RNG.random((8, 16)).astype(np.float32) for _ in range(3))
    path = _write_exr(tmp_path / "mixed.exr", {"R": r, "G": g.astype(np.float16), "B": b, "Z": r})
    out = envmap.load_exr(path)
    assert np.array_equal(out, np.stack([r, g.astype(np.float16).astype(np.float32), b], -1))


def test_load_rejects_missing_and_non_exr(tmp_path):
    with pytest.raises(EnvMapError, match="does not exist"):
        envmap.load_exr(tmp_path / "nope.exr")
    (tmp_path / "text.exr").write_text("not an image")
    with pytest.raises(EnvMapError, match="not an OpenEXR"):
        envmap.load_exr(tmp_path / "text.exr")
    (tmp_path / "image.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(64))    # an 8-bit image
    with pytest.raises(EnvMapError, match="not an OpenEXR"):
        envmap.load_exr(tmp_path / "image.png")


@pytest.mark.parametrize("cut", [0.5, 0.02])
def test_load_rejects_truncated_exr(tmp_path, cut):
    data = open(support.hdri_path("forest"), "rb").read()
    (tmp_path / "cut.exr").write_bytes(data[:int(len(data) * cut)])
    with pytest.raises(EnvMapError, match="truncated or corrupt"):
        envmap.load_exr(tmp_path / "cut.exr")


def test_load_rejects_corrupt_exr(tmp_path):
    data = bytearray(open(support.hdri_path("forest"), "rb").read())
    data[5000:6000] = bytes(1000)
    (tmp_path / "bad.exr").write_bytes(bytes(data))
    with pytest.raises(EnvMapError, match="truncated or corrupt"):
        envmap.load_exr(tmp_path / "bad.exr")


def test_load_rejects_wrong_channels(tmp_path):
    y = RNG.random((8, 16)).astype(np.float32)
    with pytest.raises(EnvMapError, match=r"found \['Y'\]"):
        envmap.load_exr(_write_exr(tmp_path / "y.exr", {"Y": y}))
    with pytest.raises(EnvMapError, match="diffuse"):
        envmap.load_exr(_write_exr(tmp_path / "layer.exr", {"diffuse.R": y, "diffuse.G": y,
                                                             "diffuse.B": y}))
    with pytest.raises(EnvMapError, match="integer"):
        envmap.load_exr(_write_exr(tmp_path / "u.exr", {"RGB": np.ones((8, 16, 3), np.uint32)}))


# ---------------------------------------------------------------- sanitising

def _sky(h=16):
    return RNG.uniform(0.5, 2.0, (h, 2 * h, 3)).astype(np.float32)


def test_sanitize_nan_inf_negative_warns_and_zeroes():
    """NaN, -Inf and negative texels are dropped (0); +Inf is a clipped sun, kept at least at the
    largest finite half float, each with its own warning."""
    img = _sky()
    img[0, 0, 0], img[1, 1, 1], img[2, 2, 2], img[3, 3] = np.nan, np.inf, -np.inf, -5.0
    with pytest.warns(EnvMapWarning) as record:
        out, msgs = envmap.sanitize(img)
    assert len(msgs) == 3 and len(record) == 3
    assert "+Inf" in msgs[0] and "clipped" in msgs[0] and "NaN or -Inf" in msgs[1] and "negative" in msgs[2]
    assert np.isfinite(out).all() and out.min() == 0.0
    assert out[0, 0, 0] == out[2, 2, 2] == 0.0 and (out[3, 3] == 0).all() and out[1, 1, 1] == envmap.HALF_MAX
    keep = np.ones(img.shape[:2], bool)
    keep[:4, :4] = False
    assert np.array_equal(out[keep], img[keep])


def test_a_half_float_sun_stored_as_inf_keeps_its_light(tmp_path):
    """A sun above 65504 in a half-float EXR reads back as +Inf: it stays the brightest light of the
    map (at the largest finite value around it), where setting it to 0 lost the key light."""
    img = np.full((32, 64, 3), 0.5, np.float32)
    img[10:12, 20:22] = 1.0e6
    path = _write_exr(tmp_path / "sun.exr", {c: img[..., k].astype(np.float16) for k, c in enumerate("RGB")})
    with pytest.warns(EnvMapWarning, match="clipped"):
        env = EnvMap.from_file(path)
    assert np.all(env.radiance[10:12, 20:22] == envmap.HALF_MAX)
    lights, _ = srbf.fit_srbf(env, 8)
    sun = env.directions[10:12, 20:22].reshape(-1, 3).mean(axis=0)
    assert lights.axes[np.argmax(lights.light_power().sum(-1))] @ (sun / np.linalg.norm(sun)) > 0.99


def test_sanitize_clamps_compression_noise_silently():
    img = _sky()
    img[5, 5, 1] = -0.002
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out, msgs = envmap.sanitize(img)
    assert msgs == [] and out[5, 5, 1] == 0.0


def test_sanitize_drops_alpha_and_accepts_float64():
    img = RNG.random((16, 32, 4))
    out = EnvMap.from_array(img).radiance
    assert out.dtype == np.float32 and np.allclose(out, img[..., :3], rtol=1e-6)


@pytest.mark.parametrize("img, message", [
    (np.full((16, 32, 3), 128, np.uint8), "8-bit"),
    (np.full((16, 32, 3), 7, np.int32), "integer"),
    (np.ones((1, 1, 3), np.float32), "too small"),
    (np.ones((16, 16, 3), np.float32), "not 2:1"),
    (np.ones((16, 33, 3), np.float32), "not 2:1"),
    (np.zeros((16, 32, 3), np.float32), "black"),
    (np.full((16, 32, 3), np.nan, np.float32), "black"),
    (np.ones((16, 32), np.float32), "RGB"),
    (np.ones((16, 32, 2), np.float32), "RGB"),
])
def test_sanitize_rejects(img, message):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EnvMapWarning)
        with pytest.raises(EnvMapError, match=message):
            EnvMap.from_array(img)


def test_errors_are_value_errors_naming_a_fix():
    with pytest.raises(ValueError) as info:
        EnvMap.from_array(np.ones((16, 16, 3), np.float32))
    assert "resize" in str(info.value) or "convert" in str(info.value)
