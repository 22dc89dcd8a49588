"""Parameter-free lookup tables, packed as the RGBA32F textures the shader samples (docs/algorithm.md §5.2-5.3, §7, §8).

Every table depends on nothing but its coordinates (eta is only a coordinate), so one bake serves every
hair, light and parameter edit.  Build in float64, store float32; a lookup emulates the GPU fetch exactly:
texel centres at uv = (t(N-1)+0.5)/N, bilinear, clamp-to-edge (docs/platform.md §2.4).

Width axes use u = lambda/(1+lambda) on [U_MIN, 1]: U_MIN = u(LAM_MIN = 0.005), and the last texel row
u = 1 holds the lambda -> infinity limit, so any width from LAM_MIN to infinity is a valid query (smaller
widths clamp to LAM_MIN).  Angles are folded by |wrap(x)| (every table is even and 2 pi-periodic in its
angle) and |theta_d|, then clamped to the axis range.
"""
from __future__ import annotations

import collections
import json
import math
import os
import time
import warnings

import numpy as np

from . import cache as cache_mod
from .gaussians import legendre_rule, width_from_energy, wrap
from .images import openexr
from .marschner import bravais, fresnel_ext, fresnel_int, phi_of_h

TABLE_VERSION = 2
LAM_MIN = 0.005                         # smallest tabulated width; u(LAM_MIN) is the first texel row
U_MIN = LAM_MIN / (1.0 + LAM_MIN)
K_MAX = 6                               # powers |cos(phi/2)|^k, k = 0..6 (§5.2 R polynomial)
N_CIRC = 96                             # Gauss-Legendre nodes per smooth segment, circular tables
N_H = 128                               # GL nodes per half of gamma in [0, pi/2] (= 512 on the full range)
N_FIT = 401                             # uniform x grid of the r_k least-squares fit (§5.2)
WINDOW_LOG = 40.0                       # circular Gaussians are integrated where g^c > e^-40
TAIL = 1e30                             # widths above this count as infinite (u = 1)

Axis = collections.namedtuple("Axis", "name lo hi n")
DELTA_C = Axis("delta", 0.0, math.pi, 128)
U_C = Axis("u_lambda", U_MIN, 1.0, 64)
# |theta_d| up to pi/2, not §8's 0.47 pi: at the double pole (light along the tangent, view opposite)
# |theta_d| -> pi/2, where E_R rises from 0.83 (at 0.47 pi) to 1; the clamp left such light 17 % dark.
THETA_D = Axis("abs_theta_d", 0.0, 0.5 * math.pi, 128)
ETA = Axis("eta", 1.1, 2.5, 64)
ANGLE_F = Axis("mu_or_delta", 0.0, math.pi, 64)
U_F = Axis("u_lambda", U_MIN, 1.0, 64)
PHI_B = Axis("phi", 0.0, math.pi, 256)
ROW_B = Axis("row_k_div_4", 0.0, 1.0, 2)
RHO_W = Axis("rho", 0.0, 0.99, 1024)     # width solve: rho = E / (2 pi a) of a circular lobe (§3.7)
ROW_W = Axis("row", 0.0, 1.0, 2)        # two identical rows (a 1D table as a 2D texture)

# name -> (x axis = texture width, y axis = texture height, RGBA channel meaning; '-' = spare, 0)
LAYOUT = {
    "c_hat_0": (DELTA_C, U_C, ("C0", "C1", "C2", "C3")),
    "c_hat_1": (DELTA_C, U_C, ("C4", "C5", "C6", "-")),
    "h_tt": (THETA_D, ETA, ("HTT0", "HTT2", "HTT4", "-")),
    "h_trt": (THETA_D, ETA, ("HTRT0", "HTRT2", "HTRT4", "WTRT")),
    "r_0": (THETA_D, ETA, ("r0", "r1", "r2", "r3")),
    "r_1": (THETA_D, ETA, ("r4", "r5", "r6", "-")),
    "phi_psi": (ANGLE_F, U_F, ("PHI_F", "PSI", "-", "-")),
    "b_k": (PHI_B, ROW_B, ("B0|B4", "B1|B5", "B2|B6", "B3|-")),
    "width": (RHO_W, ROW_W, ("KAPPA_2PI_RHO2", "-", "-", "-")),
}


class TableError(ValueError):
    """A table file or array is unusable (wrong version, shape, hash); rebake with load_or_bake()."""


class TableCacheWarning(UserWarning):
    """The table cache could not be written; the baked tables are used from memory."""


# ---------------------------------------------------------------- axes and quadrature helpers

def _nodes(axis):
    """Coordinates of the texel centres of an axis (§8: value at x_i = lo + i (hi-lo)/(N-1))."""
    return np.linspace(axis.lo, axis.hi, axis.n)


def _lam_of_u(u):
    """Width from the width coordinate u = lambda/(1+lambda) (§8); u = 1 -> infinity."""
    return np.where(u < 1.0, u / np.maximum(1.0 - u, 1e-300), np.inf)


def _split_gauss_legendre(lo, hi, breaks, n):
    """Gauss-Legendre nodes/weights on [lo, hi], split at the breaks clipped into it (§8 build quadrature)."""
    pts = np.sort(np.stack([lo] + [np.clip(b, lo, hi) for b in breaks] + [hi], axis=-1), axis=-1)
    t, w = legendre_rule(n)
    a, b = pts[..., :-1, None], pts[..., 1:, None]
    x = 0.5 * (a + b) + 0.5 * (b - a) * t
    wx = 0.5 * (b - a) * w
    return x.reshape(x.shape[:-2] + (-1,)), wx.reshape(wx.shape[:-2] + (-1,))


def _circular_mean(centre, lam, breaks, integrand):
    """(1/I) ∫ g^c(x; centre, lam) f(x) dx over one period, f smooth between the breaks (§8; g^c §1.2).

    Integrates only where g^c > e^-40 (half-window 2 asin(lam sqrt(WINDOW_LOG/4))) and normalises by the
    same quadrature of g^c, so the k = 0 moment is exactly 1.  f maps nodes (..., m) to (..., m, K).
    """
    half = 2.0 * np.arcsin(np.minimum(1.0, lam * math.sqrt(WINDOW_LOG / 4.0)))
    images = [centre + wrap(b - centre) for b in breaks]
    x, w = _split_gauss_legendre(centre - half, centre + half, images, N_CIRC)
    gw = w * np.exp(-np.square(2.0 * np.sin(0.5 * (x - centre[..., None])) / lam[..., None]))
    return np.einsum("...m,...mk->...k", gw, integrand(x)) / gw.sum(-1)[..., None]


def _cos_powers(x):
    """|cos(x/2)|^k for k = 0..K_MAX along a new last axis (§5.2)."""
    return np.abs(np.cos(0.5 * x))[..., None] ** np.arange(K_MAX + 1)


# ---------------------------------------------------------------- table definitions (float64, any points)

def c_hat_values(lam, delta):
    """Ĉ_k(lambda', Delta) = (1/I) ∫ g^c(psi; 0, lambda') |cos((Delta-psi)/2)|^k dpsi -> (..., 7) (§5.3)."""
    lam, delta = np.broadcast_arrays(np.asarray(lam, float), np.asarray(delta, float))
    return _circular_mean(np.zeros_like(delta), lam, [delta - math.pi],
                          lambda x: _cos_powers(delta[..., None] - x))


def phi_f_values(mu, lam):
    """Φ_f(mu, lambda) = (1/(pi I)) ∫ |phi| g^c(phi; mu, lambda) dphi (§7.1)."""
    mu, lam = np.broadcast_arrays(np.asarray(mu, float), np.asarray(lam, float))
    return _circular_mean(mu, lam, [np.zeros_like(mu), np.full_like(mu, math.pi)],
                          lambda x: np.abs(wrap(x))[..., None] / math.pi)[..., 0]


def psi_values(lam, delta):
    """Ψ(lambda, Delta) = (1/I) ∫_{Delta-pi/2}^{Delta+pi/2} g^c(x; 0, lambda) dx (§7.4)."""
    lam, delta = np.broadcast_arrays(np.asarray(lam, float), np.asarray(delta, float))

    def arc(x):
        return (np.abs(wrap(x - delta[..., None])) < 0.5 * math.pi)[..., None] * 1.0
    return _circular_mean(np.zeros_like(delta), lam, [delta - 0.5 * math.pi, delta + 0.5 * math.pi], arc)[..., 0]


def b_k_values(phi):
    """B_k(phi) = (1/pi) ∫_{-pi/2}^{pi/2} |cos((phi-phi')/2)|^k dphi' -> (..., 7) (§7.4)."""
    phi = np.asarray(phi, float)
    x, w = _split_gauss_legendre(np.full_like(phi, -0.5 * math.pi), np.full_like(phi, 0.5 * math.pi),
                                 [phi - math.pi], N_CIRC)
    return np.einsum("...m,...mk->...k", w, _cos_powers(phi[..., None] - x)) / math.pi


def width_values(rho):
    """§3.7 width solve as a table [PROP]: kappa(rho) 2 pi rho^2 (-> 1 as rho -> 0, the Gaussian rule),
    from the 4-iteration solve of gaussians.width_from_energy with a = 1, E = 2 pi rho."""
    rho = np.maximum(np.asarray(rho, dtype=np.float64), 1e-6)
    _, kappa = width_from_energy(np.ones_like(rho), 2.0 * math.pi * rho)
    return kappa * 2.0 * math.pi * rho * rho


def _h_quadrature(eta_p, eta_pp):
    """Nodes h = sin(gamma), weights dh on gamma in [0, pi/2] (§8), split at the kink of the p-TIR angle
    asin(eta'') where eta'' < 1, else at pi/4."""
    split = np.where(eta_pp < 1.0, np.arcsin(np.minimum(eta_pp, 1.0)), 0.25 * math.pi)
    g, w = _split_gauss_legendre(np.zeros_like(eta_p), np.full_like(eta_p, 0.5 * math.pi), [split], N_H)
    return np.sin(g), w * np.cos(g), g


def h_w_values(eta, theta_d):
    """(H^TT_k, H^TRT_k for k = 0,2,4 -> (..., 3) each, W^TRT) at (eta, |theta_d|) (§5.2, §8).

    H^t_k = ½∫_{-1}^{1} (1-F_ext)² F_int^(p-1) h^k dh = ∫_0^1 (...) dh (even integrand);
    W^TRT = sqrt(2<phi²>) with phi = wrap(4 gamma_t - 2 gamma_i) weighted by A_2 at sigma_a = 0.
    """
    eta_p, eta_pp = (e[..., None] for e in bravais(eta, np.abs(theta_d)))
    h, dh, gamma = _h_quadrature(eta_p[..., 0], eta_pp[..., 0])
    a_tt = dh * np.square(1.0 - fresnel_ext(eta_p, eta_pp, gamma))
    a_trt = a_tt * fresnel_int(eta_p, eta_pp, np.arcsin(h / eta_p))
    powers = np.stack([np.ones_like(h), np.square(h), np.square(np.square(h))], axis=-1)
    h_tt = np.einsum("...m,...mk->...k", a_tt, powers)
    h_trt = np.einsum("...m,...mk->...k", a_trt, powers)
    phi = wrap(phi_of_h(2, h, eta_p))
    return h_tt, h_trt, np.sqrt(2.0 * np.sum(a_trt * np.square(phi), -1) / h_trt[..., 0])


def r_k_values(eta, theta_d):
    """r_k(eta, |theta_d|): degree-6 least squares of N_R = ¼ x F(eta', eta'', acos x), x uniform (§5.2)."""
    eta_p, eta_pp = (e[..., None] for e in bravais(eta, np.abs(theta_d)))
    x = np.linspace(0.0, 1.0, N_FIT)
    n_r = 0.25 * x * fresnel_ext(eta_p, eta_pp, np.arccos(x))
    return np.einsum("km,...m->...k", np.linalg.pinv(x[:, None] ** np.arange(K_MAX + 1)), n_r)


def _grid(y_axis, x_axis):
    """(y, x) coordinates of every texel centre, shape (H, W) each; width axes are given as lambda."""
    y, x = np.meshgrid(_nodes(y_axis), _nodes(x_axis), indexing="ij")
    return (_lam_of_u(y) if y_axis.name == "u_lambda" else y), x


# ---------------------------------------------------------------- packing

def _rgba(*channels):
    """Stack up to four (H, W) grids as RGBA float32; missing channels are spare zeros (§8 storage)."""
    grids = [np.asarray(c, dtype=np.float64) for c in channels]
    grids += [np.zeros_like(grids[0])] * (4 - len(grids))
    return np.ascontiguousarray(np.stack(grids, axis=-1).astype(np.float32))


def bake_tables():
    """Bake every §8 table in float64 and pack them as RGBA32F textures.  Takes no parameters."""
    lam_c, delta_c = _grid(U_C, DELTA_C)
    c_hat = np.moveaxis(c_hat_values(lam_c, delta_c), -1, 0)
    eta, theta_d = _grid(ETA, THETA_D)
    h_tt, h_trt, w_trt = h_w_values(eta, theta_d)
    r_k = np.moveaxis(r_k_values(eta, theta_d), -1, 0)
    lam_f, angle_f = _grid(U_F, ANGLE_F)
    b_k = b_k_values(_nodes(PHI_B)).T
    textures = {
        "c_hat_0": _rgba(*c_hat[:4]),
        "c_hat_1": _rgba(*c_hat[4:]),
        "h_tt": _rgba(*np.moveaxis(h_tt, -1, 0)),
        "h_trt": _rgba(*np.moveaxis(h_trt, -1, 0), w_trt),
        "r_0": _rgba(*r_k[:4]),
        "r_1": _rgba(*r_k[4:]),
        "phi_psi": _rgba(phi_f_values(angle_f, lam_f), psi_values(lam_f, angle_f)),
        "b_k": _rgba(*np.stack([b_k[:4], np.concatenate([b_k[4:], np.zeros_like(b_k[:1])])], axis=1)),
        "width": _rgba(np.repeat(width_values(_nodes(RHO_W))[None], ROW_W.n, axis=0)),
    }
    return Tables(textures)


def _axes_json():
    """The layout (axes, resolutions, channels) as canonical JSON, stored in the file header."""
    return json.dumps({name: {"x": x._asdict(), "y": y._asdict(), "channels": ch}
                       for name, (x, y, ch) in LAYOUT.items()}, sort_keys=True)


# ---------------------------------------------------------------- GPU-equivalent sampling

def _coordinate(x, axis):
    """Texel-space coordinate of a query: clamp to the axis, uv = (t(N-1)+0.5)/N, s = uv N - 0.5 (§8)."""
    t = np.clip((x - np.float32(axis.lo)) / np.float32(axis.hi - axis.lo), np.float32(0.0), np.float32(1.0))
    n = np.float32(axis.n)
    uv = (t * (n - np.float32(1.0)) + np.float32(0.5)) / n
    s = uv * n - np.float32(0.5)
    i0 = np.floor(s)
    return i0.astype(np.int64).clip(0, axis.n - 1), (s - i0)[..., None], axis.n


def _bilinear(tex, x, y, x_axis, y_axis):
    """Linear + clamp-to-edge fetch of an (H, W, 4) texture, float32 (docs/platform.md §2.4)."""
    ix, fx, nx = _coordinate(x, x_axis)
    iy, fy, ny = _coordinate(y, y_axis)
    jx, jy = np.minimum(ix + 1, nx - 1), np.minimum(iy + 1, ny - 1)
    one = np.float32(1.0)
    bottom = tex[iy, ix] * (one - fx) + tex[iy, jx] * fx
    top = tex[jy, ix] * (one - fx) + tex[jy, jx] * fx
    return bottom * (one - fy) + top * fy


def _f32(*xs):
    """Queries as broadcast float32 arrays, as the shader sees them."""
    return np.broadcast_arrays(*(np.asarray(x, dtype=np.float32) for x in xs))


def _angle(x):
    """Fold an angle into [0, pi] by |wrap(x)|: every tabulated angle function is even and periodic."""
    return np.abs(wrap(x)).astype(np.float32)


def _width(lam):
    """Width coordinate u = lambda/(1+lambda), infinite widths -> 1 (§8, §10.11)."""
    lam = np.minimum(lam, np.float32(TAIL))
    return lam / (np.float32(1.0) + lam)


class Tables:
    """The packed RGBA32F textures (name -> (H, W, 4) float32) and their GPU-equivalent lookups."""

    def __init__(self, textures):
        for name, (x, y, _) in LAYOUT.items():
            tex = textures.get(name)
            if tex is None or tex.shape != (y.n, x.n, 4) or tex.dtype != np.float32:
                got = None if tex is None else (tex.shape, str(tex.dtype))
                raise TableError(f"texture {name!r} must be float32 {(y.n, x.n, 4)}, got {got}; "
                                 "rebake with bake_tables()")
        self.textures = {name: np.ascontiguousarray(textures[name]) for name in LAYOUT}
        self.hash = cache_mod.content_hash(TABLE_VERSION, _axes_json(), *self.textures.values())

    def texture_layout(self):
        """name -> {'array', 'x', 'y', 'channels'}: the exact arrays to upload as RGBA32F, row j = texel y:
        GPUTexture((W, H), format='RGBA32F', data=Buffer('FLOAT', a.size, a.ravel())).

        Axis dicts give (name, lo, hi, n); texel i holds x = lo + i (hi-lo)/(n-1); sample at
        uv = (t(n-1)+0.5)/n with t = clamp((x-lo)/(hi-lo), 0, 1).  b_k rows: y = 0.25 (B0..3), 0.75 (B4..6).
        """
        return {name: {"array": self.textures[name], "x": x._asdict(), "y": y._asdict(), "channels": ch}
                for name, (x, y, ch) in LAYOUT.items()}

    def _fetch(self, name, x, y):
        x_axis, y_axis, _ = LAYOUT[name]
        return _bilinear(self.textures[name], x, y, x_axis, y_axis)

    def c_hat(self, lam_p, delta):
        """Ĉ_k(lambda', Delta), k = 0..6 -> (..., 7) (§5.3)."""
        lam_p, delta = _f32(lam_p, delta)
        u, d = _width(lam_p), _angle(delta)
        return np.concatenate([self._fetch("c_hat_0", d, u), self._fetch("c_hat_1", d, u)[..., :3]], -1)

    def _eta_theta(self, name, eta, theta_d):
        eta, theta_d = _f32(eta, theta_d)
        return self._fetch(name, np.abs(theta_d), eta)

    def h_tt(self, eta, theta_d):
        """H^TT_k(eta, |theta_d|), k = 0, 2, 4 -> (..., 3) (§5.2)."""
        return self._eta_theta("h_tt", eta, theta_d)[..., :3]

    def h_trt(self, eta, theta_d):
        """H^TRT_k(eta, |theta_d|), k = 0, 2, 4 -> (..., 3) (§5.2)."""
        return self._eta_theta("h_trt", eta, theta_d)[..., :3]

    def w_trt(self, eta, theta_d):
        """W^TRT(eta, |theta_d|): TRT main-lobe width lambda_m (§5.2)."""
        return self._eta_theta("h_trt", eta, theta_d)[..., 3]

    def r_k(self, eta, theta_d):
        """r_k(eta, |theta_d|), k = 0..6 -> (..., 7): N_R ≈ Σ r_k |cos(phi/2)|^k (§5.2)."""
        return np.concatenate([self._eta_theta("r_0", eta, theta_d),
                               self._eta_theta("r_1", eta, theta_d)[..., :3]], -1)

    def phi_f(self, mu, lam):
        """Forward fraction Φ_f(|wrap mu|, lambda) (§7.1)."""
        mu, lam = _f32(mu, lam)
        return self._fetch("phi_psi", _angle(mu), _width(lam))[..., 0]

    def psi(self, lam, delta):
        """Arc fraction Ψ(lambda, |wrap Delta|) (§7.4)."""
        lam, delta = _f32(lam, delta)
        return self._fetch("phi_psi", _angle(delta), _width(lam))[..., 1]

    def width(self, rho):
        """kappa(rho) 2 pi rho^2 of the §3.7 width solve, rho = E / (2 pi a) in [0, 0.99]."""
        (rho,) = _f32(rho)
        return self._fetch("width", rho, np.zeros_like(rho))[..., 0]

    def b_k(self, phi):
        """B_k(|wrap phi|), k = 0..6 -> (..., 7) (§7.4): row 0 holds k = 0..3, row 1 k = 4..6."""
        (phi,) = _f32(phi)
        p = _angle(phi)
        rows = [self._fetch("b_k", p, np.full_like(p, r)) for r in (0.0, 1.0)]
        return np.concatenate([rows[0], rows[1][..., :3]], -1)


# ---------------------------------------------------------------- files and cache

def _header(tables):
    """EXR part header with the version, layout and content hash as string attributes."""
    return {"compression": openexr().NO_COMPRESSION, "hl_table_version": str(TABLE_VERSION),
            "hl_axes": _axes_json(), "hl_content_hash": tables.hash,
            "displayWindow": (np.array([0, 0], np.int32), np.array([255, 63], np.int32))}


def save_exr(tables, path):
    """Write all textures into one multi-part EXR (one RGBA float part per texture), atomically."""
    OpenEXR = openexr()
    parts = [OpenEXR.Part(_header(tables), {"RGBA": tables.textures[name]}, name=name) for name in LAYOUT]
    with cache_mod.atomic_path(path, suffix=".exr") as tmp:
        OpenEXR.File(parts).write(tmp)


def load_exr(path):
    """Read a table file written by save_exr; TableError if it is stale, incomplete or corrupt."""
    try:
        parts = {p.name(): p for p in openexr().File(path).parts}
    except RuntimeError as e:
        raise TableError(f"cannot read the table file {path!r}: {e}; delete it to rebake") from e
    first = parts.get(next(iter(LAYOUT)))
    if first is None:
        raise TableError(f"{path!r} holds no table parts; delete it to rebake")
    version = first.header.get("hl_table_version")
    if version != str(TABLE_VERSION) or first.header.get("hl_axes") != _axes_json():
        raise TableError(f"{path!r} is table version {version}, expected {TABLE_VERSION} with the current "
                         "axes; delete it to rebake")
    textures = {}
    for name in LAYOUT:
        channels = parts[name].channels if name in parts else {}
        if "RGBA" not in channels:
            raise TableError(f"{path!r} lacks the pixels of texture {name!r} (truncated?); delete it to rebake")
        textures[name] = channels["RGBA"].pixels
    tables = Tables(textures)
    if tables.hash != first.header.get("hl_content_hash"):
        raise TableError(f"{path!r} fails its content hash (corrupt); delete it to rebake")
    return tables


def load_or_bake(cache=None):
    """Tables from cache_dir(cache)/tables_v{TABLE_VERSION}.exr, rebaked and rewritten when unusable.

    Returns (tables, info) with info keys 'cache_hit', 'seconds', 'path', 'rebuilt_reason'.  If the cache
    cannot be written (read-only, full) the baked tables are returned with a TableCacheWarning.
    """
    start = time.perf_counter()
    try:
        path = os.path.join(cache_mod.cache_dir(cache), f"tables_v{TABLE_VERSION}.exr")
    except cache_mod.CacheError as e:
        path, reason = None, f"no cache directory: {e}"
    else:
        reason = "missing"
        if os.path.exists(path):
            try:
                tables = load_exr(path)
                return tables, _info(True, start, path, None)
            except TableError as e:
                reason = str(e)
    tables = bake_tables()
    try:
        if path is None:
            raise cache_mod.CacheError(reason)
        save_exr(tables, path)
    except (OSError, RuntimeError) as e:            # RuntimeError: OpenEXR's own write failures
        warnings.warn(f"table cache not written ({e}); using the baked tables from memory",
                      TableCacheWarning, stacklevel=2)
    return tables, _info(False, start, path, reason)


def _info(hit, start, path, reason):
    return {"cache_hit": hit, "seconds": time.perf_counter() - start, "path": path, "rebuilt_reason": reason}
