"""SRBF lights: the spherical Gaussian kernel, the light set, and the environment-map fit
(docs/algorithm.md §4.1, §4.4, §4.5; docs/validation.md §6).

The fit is deterministic numpy (no scipy), in linear radiance under solid-angle weights:
1. compact bright sources (suns, lamps) found on the 128x64 fit grid are peeled off and each gets
   its own lobe(s), fitted at full resolution with box-filtered texels (sharp suns);
2. the rest of the map (the sources clipped at the level τ) is fitted on the fit grid as a hair
   sees it (blurred by an SRBF of bandwidth SEEN_WIDTH, docs/fitting.md) by matching-pursuit
   peel-off, then variable projection: Adam on the axes and log-widths with the amplitudes
   re-solved by Lawson–Hanson NNLS at every step, then a final NNLS; its lobes are then sharpened
   by the blur's bandwidth.
Every part keeps its own power (a penalty on ∫fit - ∫map), so an under-resolved source cannot
pull the light of the sky into itself.  The returned light count may be smaller than requested:
the weakest lobes are dropped while their combined power stays below ``drop_fraction`` (§4.5
step 5).  Lights come strongest first.
"""
from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import os
import time
import warnings

import numpy as np

from . import cache as _cache
from .envmap import (REC709_LUMA, EnvMap, direction_to_uv, resample_columns, resample_rows,
                     texel_directions, texel_solid_angles)

FIT_VERSION = 2
LAMBDA_MAX = 1.5
SEEN_WIDTH = 0.09            # the bandwidth through which the fit sees the map (docs/fitting.md §2)
MAX_LIGHTS = 128
N_WIDTH_CANDIDATES = 10
POWER_PENALTY = 1e4          # weight of the power penalty relative to the Gram trace
PEAK_FACTOR = 30.0           # bright-source texels: luminance > 30 x the map's mean luminance
PEAK_MIN_POWER = 0.015       # a bright source carries >= 1.5 % of the power above that level
SOURCE_LOBES_EVERY = 16      # an extended source gets one lobe per 16 requested (at least one)
TEXELS_PER_SOURCE_LOBE = 2   # ... and at most 1 + (its fit-grid texels) / 2
SUBSAMPLES = 2               # source texels are box-filtered with 2 x 2 sub-samples
SOURCE_MARGIN = 1.0          # source windows reach >= 1 fit-grid texel (or 3 spreads) beyond it
RESEED_EVERY = 25            # Adam steps between re-seeds of lobes that NNLS switched off
AXIS_STEP = 0.5              # initial Adam step of the axes, in fit-grid texels
LOG_WIDTH_STEP = 0.1         # initial Adam step of ln λ


class FitError(ValueError):
    """The fit settings are unusable; the message names the setting and its valid range."""


# ---------------------------------------------------------------- kernel §4.1

def srbf(omega, xi, lam):
    """G(ω; ξ, λ) = exp(-|ω - ξ|²/λ²), the cancellation-free form of §4.1; broadcasts."""
    d = np.asarray(omega) - np.asarray(xi)
    lam = np.asarray(lam)
    return np.exp(-np.sum(d * d, axis=-1) / (lam * lam))


def srbf_integral(lam):
    """∫_{S²} G dω = πλ²(1 - e^{-4/λ²}) (§4.1), via expm1."""
    lam = np.asarray(lam)
    lam2 = lam * lam
    return np.pi * lam2 * -np.expm1(-4.0 / lam2)


# ---------------------------------------------------------------- the light set

MERGE_CLOSENESS = 0.1          # near-duplicate lights: axes within 0.1 lam, bandwidths within 10 %


@dataclasses.dataclass(frozen=True, eq=False)
class SRBFLights:
    """N SRBF lights: unit axes (N, 3), bandwidths lam (N,), RGB amplitudes amp (N, 3) >= 0 (§4.1)."""
    axes: np.ndarray
    lam: np.ndarray
    amp: np.ndarray

    def __len__(self):
        return len(self.lam)

    def __getitem__(self, index) -> "SRBFLights":
        """The lights selected by a slice, mask or index array."""
        return dataclasses.replace(self, axes=self.axes[index], lam=self.lam[index], amp=self.amp[index])

    def rotated(self, R) -> "SRBFLights":
        """Lights under a Mapping rotation d_img = R d_world: ξ_world = Rᵀ ξ_img (§4.4)."""
        return dataclasses.replace(self, axes=self.axes @ np.asarray(R, dtype=self.axes.dtype))

    def scaled(self, s) -> "SRBFLights":
        """Background Strength s (scalar or RGB) multiplies every amplitude (§4.4)."""
        return dataclasses.replace(self, amp=self.amp * np.asarray(s, dtype=self.amp.dtype))

    def light_power(self) -> np.ndarray:
        """c_j ∫G_j per light and RGB channel, (N, 3)."""
        return self.amp * srbf_integral(self.lam)[:, None]

    @staticmethod
    def amplitudes(power, lam) -> np.ndarray:
        """The amplitudes c_j of lights of bandwidths lam carrying ``power`` (N, 3)."""
        return power / srbf_integral(lam)[:, None]

    def power(self) -> np.ndarray:
        """Σ_j c_j ∫G_j per RGB channel, (3,)."""
        return self.light_power().sum(axis=0)

    def culled(self, fraction) -> tuple["SRBFLights", float]:
        """The lights without the weakest, dropped while their summed power (luminance of c_j ∫G_j) stays
        within ``fraction`` of the total; returns (kept lights in their order, dropped power fraction).
        Any hair's radiance is linear in the lights, so the error this adds is about the dropped fraction
        of the hair's brightness (measured in the tests)."""
        if not (0.0 <= fraction < 1.0):
            raise ValueError(f"cull fraction {fraction!r} must be in [0, 1): the share of the power to drop")
        power = self.light_power() @ np.asarray(REC709_LUMA, dtype=self.amp.dtype)
        total = float(power.sum())
        if len(self) == 0 or total <= 0.0:
            return self, 0.0
        order = np.argsort(power, kind="stable")
        dropped = np.cumsum(power[order]) <= fraction * total
        keep = np.ones(len(self), bool)
        keep[order[dropped]] = False
        return self[keep], float(power[~keep].sum() / total)

    def merged(self, closeness=MERGE_CLOSENESS) -> tuple["SRBFLights", int]:
        """Near-duplicates merged, strongest first: a light joins a stronger one whose axis lies within
        ``closeness`` x the smaller bandwidth and whose bandwidth is within a factor 1 + closeness (for
        directional lights, lam = 0: the same direction).  The merged light keeps the pair's power, with the
        power-weighted axis and bandwidth.  Returns (lights, how many were merged away)."""
        power, axes, lam = self.light_power().copy(), self.axes.copy(), self.lam.copy()   # (directional: amp)
        weight = power @ np.asarray(REC709_LUMA, dtype=self.amp.dtype)
        alive = np.ones(len(self), bool)
        for i in np.argsort(-weight, kind="stable"):
            if not alive[i]:
                continue
            small, big = np.minimum(lam, lam[i]), np.maximum(lam, lam[i])
            near = (alive & (np.arange(len(self)) != i) & (big <= (1.0 + closeness) * small) &
                    (np.linalg.norm(axes - axes[i], axis=1) <= closeness * small + 1e-7))
            if near.any():
                w = np.concatenate([[weight[i]], weight[near]])
                w = w / w.sum() if w.sum() > 0 else np.full(len(w), 1.0 / len(w))
                mean = w @ np.concatenate([axes[i:i + 1], axes[near]])
                axes[i] = mean / np.linalg.norm(mean)
                lam[i] = w @ np.concatenate([lam[i:i + 1], lam[near]])
                power[i] += power[near].sum(axis=0)
                weight[i] += weight[near].sum()
                alive[near] = False
        if alive.all():
            return self, 0
        out = dataclasses.replace(self, axes=axes, lam=lam, amp=self.amplitudes(power, lam))
        return out[alive], int((~alive).sum())

    def directional_samples(self, grid=(64, 128), narrow=0.15, order=5):
        """The lights as directional lights (dirs (K, 3), RGB power (K, 3)) for the exact model
        (ground_truth.directional_reference; docs/fitting.md §4): lights of bandwidth >= ``narrow`` as
        their radiance on the texel centres of ``grid`` times the texel solid angles, narrower ones by an
        order x order Gauss-Hermite rule in their tangent plane carrying their exact power."""
        wide = self.lam >= narrow
        dirs = texel_directions(*grid).reshape(-1, 3)
        out = [(dirs, self[wide].radiance(dirs) * texel_solid_angles(*grid).reshape(-1, 1))]
        t, wt = np.polynomial.hermite.hermgauss(order)
        share = (wt[:, None] * wt[None, :]).reshape(-1, 1) / wt.sum() ** 2
        for j in np.flatnonzero(~wide):
            xi = self.axes[j]
            e1 = _unit(np.cross(xi, [0.0, 0.0, 1.0] if abs(xi[2]) < 0.9 else [1.0, 0.0, 0.0]))
            p = xi + self.lam[j] * (t[:, None, None] * e1 + t[None, :, None] * np.cross(xi, e1))
            out.append((p.reshape(-1, 3) / np.linalg.norm(p, axis=-1).reshape(-1, 1),
                        share * self.light_power()[j]))
        return np.concatenate([d for d, _ in out]), np.concatenate([w for _, w in out])

    def radiance(self, dirs) -> np.ndarray:
        """Σ_j c_j G(ω; ξ_j, λ_j) for directions (..., 3) -> (..., 3), evaluated in chunks."""
        dirs = np.asarray(dirs)
        flat = dirs.reshape(-1, 3)
        step = max(1, (1 << 21) // max(1, len(self)))
        out = [srbf(flat[i:i + step, None, :], self.axes, self.lam) @ self.amp
               for i in range(0, len(flat), step)]
        return np.concatenate(out or [np.zeros((0, 3), self.amp.dtype)]).reshape(dirs.shape)


NO_LIGHTS = SRBFLights(np.zeros((0, 3)), np.zeros(0), np.zeros((0, 3)))


@dataclasses.dataclass(frozen=True)
class FitReport:
    """Fit quality on the fit grid (§4.5 step 6): solid-angle weighted relative L2 of the radiance,
    log(1+L) RMSE, power ratio Σc∫G / ∫L dω (RGB summed), wall-clock seconds of the call, and
    ``seen_l2``, the relative L2 of map and fit as a hair sees them (both blurred by SEEN_WIDTH): the
    estimate of the hair image's error that the target of fit_srbf_to_error reads (docs/fitting.md §3)."""
    n_requested: int
    n_lights: int
    rel_l2: float
    log_rmse: float
    power_ratio: float
    seconds: float
    cache_hit: bool
    grid: tuple
    seen_l2: float


# ---------------------------------------------------------------- NNLS (Lawson–Hanson) §4.5 steps 3, 5

def nnls_gram(A, b, x0=None):
    """min |Gx - y|² s.t. x >= 0 from the normal equations A = GᵀG, b = Gᵀy (Lawson–Hanson).

    ``x0`` (feasible, >= 0) warm-starts the passive set; the answer does not depend on it beyond
    round-off when the problem has a unique solution.
    """
    n = len(b)
    x = np.zeros(n) if x0 is None else np.maximum(x0, 0.0)
    passive = x > 0
    tol = 1e-12 * max(float(np.abs(b).max()), 1e-300)
    for _ in range(3 * n + 1):
        if passive.any():
            x, passive = _passive_solve(A, b, x, passive)
        w = b - A @ x
        free = ~passive & (w > tol)
        if not free.any():
            break
        passive[np.argmax(np.where(free, w, -np.inf))] = True
    return x


def _passive_solve(A, b, x, passive):
    """Lawson–Hanson inner loop: solve on the passive set, stepping back while a component is <= 0."""
    while True:
        idx = np.flatnonzero(passive)
        s = np.zeros_like(x)
        s[idx] = spd_solve(A[np.ix_(idx, idx)], b[idx])
        bad = passive & (s <= 0)
        if not bad.any():
            return s, passive
        ratio = np.where(bad, x / np.where(bad, x - s, 1.0), np.inf)
        j = int(np.argmin(ratio))
        x = x + ratio[j] * (s - x)
        x[j] = 0.0
        passive = passive & (x > 0)
        x = np.where(passive, x, 0.0)
        if not passive.any():
            return x, passive


def spd_solve(A, b):
    """Solve A x = b for symmetric positive (semi-)definite A: Cholesky with a 1e-12 relative ridge,
    then substitution in numpy (LAPACK's LU is very slow for small systems on a busy threaded BLAS)."""
    n = len(b)
    Lc = np.linalg.cholesky(A + np.eye(n) * (1e-12 * float(np.trace(A)) / n + 1e-300))
    y = np.empty_like(b)
    for i in range(n):
        y[i] = (b[i] - Lc[i, :i] @ y[:i]) / Lc[i, i]
    for i in range(n - 1, -1, -1):
        y[i] = (y[i] - Lc[i + 1:, i] @ y[i + 1:]) / Lc[i, i]
    return y


def nnls_rgb(A, b, x0=None):
    """nnls_gram per RGB channel: b (N, 3) -> x (N, 3)."""
    return np.stack([nnls_gram(A, b[:, ch], None if x0 is None else x0[:, ch])
                     for ch in range(b.shape[1])], axis=1)


# ---------------------------------------------------------------- fit target and design matrix

@dataclasses.dataclass(frozen=True)
class _Target:
    """Texels to fit: radiance L (P, 3) and solid angles w (P,), float64, and the directions D
    (P * ss, 3) of ss equal-area sub-samples per texel (ss = 1: the texel centres).  A lobe's
    value in a texel is the mean over its sub-samples: the box filter of the texel."""
    D: np.ndarray
    w: np.ndarray
    L: np.ndarray
    ss: int
    power: np.ndarray                 # ∫L dω per channel, (3,)

    @classmethod
    def of(cls, env: EnvMap):
        return cls.with_radiance(env.directions.reshape(-1, 3), env.solid_angles.reshape(-1),
                                 env.radiance.reshape(-1, 3).astype(np.float64))

    @classmethod
    def with_radiance(cls, D, w, L):
        return cls(D, w, L, len(D) // len(w), w @ L)

    def centre(self, p):
        """Direction of texel p (mean of its sub-samples)."""
        return _unit(self.D[p * self.ss:(p + 1) * self.ss].sum(axis=0))

    def energy(self, R):
        """Σ_p Δω_p Σ_ch R²  (§4.5 step 2)."""
        return float(np.einsum("p,pc,pc->", self.w, R, R))


# Fit-internal floor of G: e^-200 keeps every product of a few G's out of the (very slow)
# subnormal range; it changes the model by 1e-87 relative.
LOG_FLOOR = 200.0


def _design(t: _Target, axes, lam):
    """(Ḡ (N, P) texel means, G (N, P*ss) and ln G (N, P*ss) at the sub-samples), with
    ln G = -|d - ξ|²/λ² = (2/λ²)(d·ξ - 1) for unit vectors in float64 (§4.1), floored."""
    log_g = axes @ t.D.T
    log_g -= 1.0
    log_g *= (2.0 / (lam * lam))[:, None]
    np.clip(log_g, -LOG_FLOOR, 0.0, out=log_g)
    G = np.exp(log_g)
    box = G if t.ss == 1 else G.reshape(len(lam), -1, t.ss).mean(axis=2)
    return box, G, log_g


def _solve_amplitudes(t: _Target, G, c0=None):
    """Power-preserving NNLS amplitudes for a design matrix G (N, P) (§4.5 step 5) -> (c, ν).

    The solid-angle weighted L2 objective gets the penalty μ(Σ_j c_j s_j - ∫L dω)² per channel,
    s_j = Σ_p Δω_p G_jp, with μ large enough that ∫ fit = ∫ map to ~1e-4.  ν = μ(Σ c s - ∫L) is the
    resulting multiplier (for the gradients).
    """
    Gw = G * t.w
    A, s = Gw @ G.T, Gw.sum(axis=1)
    if not float(s @ s) > 0.0:                  # no lobes, or none reaching a texel: nothing to solve
        return np.zeros((len(G), 3)), np.zeros(3)
    mu = POWER_PENALTY * float(np.trace(A)) / float(s @ s)
    c = nnls_rgb(A + mu * np.outer(s, s), Gw @ t.L + mu * np.outer(s, t.power), c0)
    return c, mu * (s @ c - t.power)


# ---------------------------------------------------------------- greedy peel-off §4.5 step 3

def _grow(t: _Target, atoms: "_Atoms", axes, lam, c, n: int):
    """Matching-pursuit peel-off up to n lobes: add the atom (texel-centre axis, width in λmin..1.5)
    with the largest objective decrease on its own (gradient R - ν of the power-penalised loss),
    re-solve all amplitudes by NNLS, discard lobes NNLS zeroes; at most 2n + 8 additions."""
    G = _design(t, axes, lam)[0]
    c, nu = _solve_amplitudes(t, G, c) if len(lam) else (c, np.zeros(3))
    for _ in range(2 * n + 8):
        if len(lam) >= n:
            break
        p, width = atoms.best((t.L - G.T @ c - nu) * t.w[:, None])
        axes, lam = np.vstack([axes, t.D[p]]), np.append(lam, width)
        G = np.vstack([G, _design(t, t.D[p:p + 1], lam[-1:])[0]])
        c, nu = _solve_amplitudes(t, G, np.vstack([c, np.zeros(3)]))
        live = c.sum(axis=1) > 0
        axes, lam, G, c = axes[live], lam[live], G[live], c[live]
    return axes, lam, c


class _Atoms:
    """Every texel-centre lobe of the fit grid at each candidate width, correlated with a residual
    by FFT along the rows: G between texel centres depends on (row, row', Δcolumn) only (§4.4)."""

    def __init__(self, grid, lam_lo):
        h, w = grid
        self.grid = grid
        self.widths = np.geomspace(lam_lo, LAMBDA_MAX, N_WIDTH_CANDIDATES)
        theta = np.pi * (np.arange(h) + 0.5) / h
        cos_dphi = np.cos(2.0 * np.pi * np.arange(w) / w)
        dot = (np.sin(theta)[:, None, None] * np.sin(theta)[None, :, None] * cos_dphi
               + (np.cos(theta)[:, None] * np.cos(theta)[None, :])[:, :, None])
        dist2 = np.maximum(2.0 - 2.0 * dot, 0.0)                  # (row_j, row, Δc) -> K (λ, ...)
        K = np.exp(-np.minimum(dist2[None] / (self.widths ** 2)[:, None, None, None], LOG_FLOOR))
        self.norm = np.einsum("ljrc,r->lj", K * K, texel_solid_angles(h, w)[:, 0])  # <g, g>_w
        self.K_hat = _float32_flushed(np.fft.rfft(K, axis=-1).real.transpose(0, 3, 1, 2))

    def best(self, X):
        """(texel index, width) of the atom maximising Σ_ch max(<R, g>_w, 0)² / <g, g>_w; X = w R."""
        h, w = self.grid
        X_hat = np.fft.rfft(X.reshape(h, w, 3), axis=1).transpose(1, 0, 2)       # (f, row, ch)
        X_ri = _float32_flushed(np.concatenate([X_hat.real, X_hat.imag], axis=-1))
        C = self.K_hat @ X_ri                                                    # (λ, f, row_j, 6)
        corr = np.fft.irfft(C[..., :3] + 1j * C[..., 3:], n=w, axis=1)           # (λ, c_j, row_j, ch)
        gain = (np.maximum(corr, 0.0) ** 2).sum(axis=-1) / self.norm[:, None, :]
        i, col, row = np.unravel_index(int(np.argmax(gain)), gain.shape)
        return row * w + col, float(self.widths[i])


@functools.lru_cache(maxsize=1)
def _atoms(grid, lam_lo) -> _Atoms:
    return _Atoms(grid, lam_lo)


def _float32_flushed(x):
    """Contiguous float32 copy scaled to max |x| = 1 with |x| < 1e-30 set to 0 (no subnormals; the
    argmax of the gains does not depend on the scale)."""
    x = x / max(float(np.abs(x).max()), 1e-300)
    return np.ascontiguousarray(np.where(np.abs(x) < 1e-30, 0.0, x), dtype=np.float32)


# ---------------------------------------------------------------- joint refinement §4.5 step 4

def _refine(t: _Target, axes, lam, c, iterations: int, lam_lo: float, lam_hi: float, reseed=None):
    """Adam on (ξ, log λ) with amplitudes re-solved by NNLS each step (variable projection).

    Gradients: ∂G/∂ξ = (2/λ²) G (d - (d·ξ)ξ), ∂G/∂lnλ = (2|d - ξ|²/λ²) G.  Axes are renormalised
    after every step, log λ clamped to [ln lam_lo, ln lam_hi]; cosine-decayed steps (axes start at
    AXIS_STEP x lam_lo); lobes NNLS zeroes are re-seeded by ``reseed(axes, lam, c, n)`` every
    RESEED_EVERY steps in the first half; the best iterate wins.  -> (axes, lam).
    """
    n = len(lam)
    s = np.log(lam)
    lo, hi = math.log(lam_lo), math.log(lam_hi)
    scale = 1.0 / max(t.energy(t.L), 1e-300)
    moments = np.zeros((4, n, 3))                # Adam m, v of the axes; of log λ (in column 0)
    best = (np.inf, axes, s)
    for it in range(iterations + 1):
        box, G, log_g = _design(t, axes, np.exp(s))
        c, nu = _solve_amplitudes(t, box, c)
        R = t.L - box.T @ c
        E = t.energy(R) * scale
        if E < best[0]:
            best = (E, axes, s)
        if it == iterations:
            break
        live = c.sum(axis=1) > 0
        if reseed is not None and it % RESEED_EVERY == 0 and 0 < it <= iterations // 2 \
                and not live.all():
            kept, kept_moments = axes[live], moments[:, live]
            axes, lam, c = reseed(kept, np.exp(s[live]), c[live], n)
            same = (axes[:, None, :] == kept[None, :, :]).all(axis=-1)       # lobes carried over
            moments = np.where(same.any(axis=1)[None, :, None],
                               kept_moments[:, same.argmax(axis=1)], 0.0)
            s = np.log(lam)
            continue
        Q = c @ ((R - nu) * (t.w * (scale / t.ss))[:, None]).T
        M = (Q if t.ss == 1 else np.repeat(Q, t.ss, axis=1)) * G
        inv = np.exp(-2.0 * s)
        gx = -4.0 * inv[:, None] * (M @ t.D)
        gx -= np.sum(gx * axes, axis=1, keepdims=True) * axes
        gs = 4.0 * np.einsum("np,np->n", M, log_g)
        decay = 0.5 * (1.0 + math.cos(math.pi * it / iterations))
        step_x = _adam(moments[0], moments[1], gx, it)
        step_s = _adam(moments[2], moments[3], np.repeat(gs[:, None], 3, axis=1), it)[:, 0]
        axes = axes - (AXIS_STEP * lam_lo * decay) * step_x
        axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
        s = np.clip(s - (LOG_WIDTH_STEP * decay) * step_s, lo, hi)
    return best[1], np.exp(best[2])


def _adam(m, v, g, it, b1=0.9, b2=0.999):
    """One Adam moment update in place -> bias-corrected unit step m̂/(√v̂ + ε)."""
    m *= b1
    m += (1.0 - b1) * g
    v *= b2
    v += (1.0 - b2) * g * g
    mh, vh = m / (1.0 - b1 ** (it + 1)), v / (1.0 - b2 ** (it + 1))
    return mh / (np.sqrt(vh) + 1e-12 * math.sqrt(float(vh.max()) + 1e-300))


# ---------------------------------------------------------------- bright sources (docs/validation.md §6)

def _bright_sources(t: _Target, grid, n_max: int):
    """Texel groups of the compact bright sources (suns, lamps), strongest first, at most n_max.

    A source is a 4-connected group (wrapping in u) of texels brighter than τ = PEAK_FACTOR x the
    mean luminance whose luminance above τ carries >= PEAK_MIN_POWER of the map's power.
    -> (list of texel-index arrays, τ).
    """
    lum = t.L @ REC709_LUMA
    total = float(t.w @ lum)
    tau = PEAK_FACTOR * total / float(t.w.sum())
    groups = []
    for g in _components(lum > tau, grid):
        excess = float(t.w[g] @ (lum[g] - tau))
        if excess >= PEAK_MIN_POWER * total:
            groups.append((-excess, int(g.min()), g))
    return [g for *_, g in sorted(groups, key=lambda e: e[:2])[:n_max]], tau


def _components(mask, grid):
    """4-connected components of a flat (H*W,) mask on the lat-long grid, wrapping in u (union-find)."""
    h, w = grid
    parent = {int(i): int(i) for i in np.flatnonzero(mask)}

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for i in parent:
        r, col = divmod(i, w)
        for j in (r * w + (col + 1) % w, i + w if r + 1 < h else -1):
            if j in parent:
                parent[root(i)] = root(j)
    groups = {}
    for i in parent:
        groups.setdefault(root(i), []).append(i)
    return [np.array(g) for g in groups.values()]


@dataclasses.dataclass(frozen=True)
class _Source:
    """One bright source at full resolution: a window of texels (rows, columns cols) around it,
    the light above τ there as the fit target, the start axis and width of its first lobe, and
    the largest width that keeps a lobe inside the window."""
    rows: slice
    cols: np.ndarray
    target: _Target
    axis: np.ndarray
    lam: float
    lam_max: float


def _full_res_sources(env: EnvMap, t: _Target, groups, tau, grid):
    """Each fit-grid source group -> its _Source on the full-resolution map (§4.5 step 4, sharp sun).

    The window reaches SOURCE_MARGIN fit-grid texels (or 3 x the source's angular spread, or 12 x
    the smallest width) beyond the source; the lobe width is bounded by a third of that margin so
    its tails stay in the window.
    """
    H, W = env.shape
    h, w = grid
    sources = []
    for g in groups:
        e = t.w[g] * (t.L[g] @ REC709_LUMA - tau)
        axis = _unit(e @ t.D[g])
        extent = float(np.arccos(np.clip(t.D[g] @ axis, -1.0, 1.0)).max()) + math.pi / h
        chord2 = np.maximum(2.0 - 2.0 * (t.D[g] @ axis), 0.0)     # a one-texel source: D . axis > 1 by round-off
        spread = math.sqrt(float(e @ chord2) / float(e.sum()))
        lam_min = math.pi / (SUBSAMPLES * H)
        margin = max(SOURCE_MARGIN * math.pi / h, 3.0 * spread, 12.0 * lam_min)
        rows, cols = _window(axis, extent + margin, H, W)
        L = env.radiance[rows][:, cols].reshape(-1, 3).astype(np.float64)
        fit_texel = (np.arange(H)[rows] * h // H)[:, None] * w + (cols * w // W)[None, :]
        lum = L @ REC709_LUMA
        above = np.isin(fit_texel.reshape(-1), g) & (lum > tau)
        excess = np.where(above[:, None], L * (1.0 - tau / np.maximum(lum, tau))[:, None], 0.0)
        omega = np.repeat(texel_solid_angles(H, W)[rows, :1], len(cols), axis=1).reshape(-1)
        target = _Target.with_radiance(_subsamples(H, W, rows, cols), omega, excess)
        ex = omega * (excess @ REC709_LUMA)
        centres = target.D.reshape(len(ex), -1, 3).mean(axis=1)
        axis = _unit(ex @ centres)
        lam_max = margin / 3.0
        width = math.sqrt(float(ex @ (2.0 - 2.0 * (centres @ axis))) / float(ex.sum()))
        sources.append(_Source(rows, cols, target, axis, min(max(width, lam_min), lam_max),
                               lam_max))
    return sources


def _unit(v):
    return v / np.linalg.norm(v)


def _window(axis, radius, H, W):
    """Full-resolution rows (slice) and columns (array, wrapping in u) within `radius` of axis."""
    theta = math.acos(max(-1.0, min(1.0, float(axis[2]))))
    r0 = max(0, int(math.floor((theta - radius) / math.pi * H)))
    r1 = min(H, int(math.ceil((theta + radius) / math.pi * H)))
    sin_min = min(math.sin(r0 * math.pi / H), math.sin(r1 * math.pi / H))
    if r0 == 0 or r1 == H or radius >= math.pi * sin_min:
        return slice(r0, r1), np.arange(W)
    u = float(direction_to_uv(axis)[0])
    half = int(math.ceil(radius / (2.0 * math.pi * sin_min) * W)) + 1
    c = int(math.floor(u * W))
    return slice(r0, r1), np.unique((c + np.arange(-half, half + 1)) % W)


def _subsamples(H, W, rows: slice, cols, k: int = SUBSAMPLES):
    """k x k equal-area sub-sample directions of each texel of the window rows x cols, texel-major
    ((n_texels * k²), 3): uniform in u and in cos ϑ within the texel (§4.4)."""
    z = np.cos(np.pi * np.arange(H + 1) / H)[rows.start:rows.stop + 1]
    f = (np.arange(k) + 0.5) / k
    zs = z[:-1, None] + (z[1:] - z[:-1])[:, None] * f                  # (rows, k)
    us = (np.asarray(cols)[:, None] + f) / W                           # (cols, k)
    phi = np.pi - 2.0 * np.pi * us
    sin_t = np.sqrt(np.maximum(0.0, 1.0 - zs * zs))
    st = sin_t[:, None, :, None]                                       # (rows, cols, kz, ku)
    d = np.stack(np.broadcast_arrays(st * np.cos(phi)[None, :, None, :],
                                     st * np.sin(phi)[None, :, None, :], zs[:, None, :, None]), -1)
    return d.reshape(-1, 3)


def _window_to_grid(sources, values, full_shape, grid):
    """Area-correct fit-grid image (h*w, 3) of per-window full-resolution radiance values."""
    H, W = full_shape
    h, w = grid
    cols_avg = np.zeros((H, w, 3))
    for src, val in zip(sources, values):
        band = np.zeros((src.rows.stop - src.rows.start, W, 3))
        band[:, src.cols] = val.reshape(band.shape[0], len(src.cols), 3)
        cols_avg[src.rows] += resample_columns(band, w)
    return resample_rows(cols_avg, h).reshape(-1, 3)


def _box(lights: SRBFLights, t: _Target):
    """Texel means (P, 3) of the lights' radiance over the target's sub-samples."""
    return lights.radiance(t.D).reshape(len(t.w), t.ss, 3).mean(axis=1)


def _fit_source(src: _Source, k: int, full_shape, grid, iterations: int) -> SRBFLights:
    """Up to k lobes for one source, fitted at full resolution (λ >= half a texel, box-filtered)
    with its power preserved (§4.5 step 4, "refit that one lobe at full resolution").

    Nested stages: the first lobe starts at the source's centroid with its spread as width; each
    further stage peels off a lobe at the residual maximum (the candidate width that removes the
    most residual on its own) and refines all.  The stage with the lowest error on the fit grid
    wins, so a larger k never fits the source worse.
    """
    t, lam_lo = src.target, math.pi / (SUBSAMPLES * full_shape[0])
    widths = np.geomspace(lam_lo, src.lam_max, N_WIDTH_CANDIDATES)
    target = _window_to_grid([src], [t.L], full_shape, grid)
    omega = texel_solid_angles(*grid).reshape(-1)
    axes, lam = src.axis[None, :], np.array([src.lam])
    best = (np.inf, None)
    for stage in range(k):
        if stage:
            c, nu = _solve_amplitudes(t, _design(t, axes, lam)[0])
            X = (t.L - _design(t, axes, lam)[0].T @ c - nu) * t.w[:, None]
            xi = t.centre(int(np.argmax(X @ REC709_LUMA)))
            g = _design(t, np.repeat(xi[None, :], len(widths), axis=0), widths)[0]
            gain = (np.maximum(g @ X, 0.0) ** 2).sum(axis=1) / ((g * g) @ t.w)
            axes, lam = np.vstack([axes, xi]), np.append(lam, widths[int(np.argmax(gain))])
        c = _solve_amplitudes(t, _design(t, axes, lam)[0])[0]
        axes, lam = _refine(t, axes, lam, c, iterations, lam_lo, src.lam_max)
        lights = _final_lights(t, axes, lam, 0.0)
        residual = target - _window_to_grid([src], [_box(lights, t)], full_shape, grid)
        error = float(np.einsum("p,pc,pc->", omega, residual, residual))
        if error < best[0]:
            best = (error, lights)
        axes, lam = lights.axes, lights.lam
    return _with_power(best[1], t.power)


def _with_power(lights: SRBFLights, power) -> SRBFLights:
    """The lights scaled per channel to carry ``power`` exactly: the fit keeps the power its texels'
    sub-samples see, which for a lobe narrower than a sub-sample (a point-like sun) differs from its
    integral by up to 0.3 %."""
    kept = lights.light_power().sum(axis=0)
    return lights.scaled(np.where(kept > 0.0, power / np.where(kept > 0.0, kept, 1.0), 1.0))


def _fit_part(t: _Target, atoms: _Atoms, n: int, iterations: int, drop_power: float):
    """Peel-off, refinement and final NNLS of n lobes on the fit grid (§4.5 steps 3–5); none where the
    part's power is at most drop_power (the map's power is in its bright sources)."""
    if n == 0 or not float(t.power.sum()) > drop_power:
        return NO_LIGHTS
    empty = np.zeros((0, 3))
    grow = functools.partial(_grow, t, atoms)
    axes, lam, c = grow(empty, np.zeros(0), empty, n)
    axes, lam = _refine(t, axes, lam, c, iterations, float(atoms.widths[0]), LAMBDA_MAX, grow)
    return _final_lights(t, axes, lam, drop_power)


def _final_lights(t: _Target, axes, lam, drop_power: float) -> SRBFLights:
    """Final NNLS; drop the weakest lobes while their combined power (RGB sum) stays below
    drop_power (zero-power lobes always go), and re-solve (§4.5 step 5)."""
    c = _solve_amplitudes(t, _design(t, axes, lam)[0])[0]
    power = c.sum(axis=1) * srbf_integral(lam)
    order = np.argsort(power, kind="stable")
    keep = np.sort(order[(np.cumsum(power[order]) > drop_power) & (power[order] > 0)])
    axes, lam = axes[keep], lam[keep]
    if len(lam) == 0:                           # every lobe negligible (a map whose power is in its sources)
        return NO_LIGHTS
    return SRBFLights(axes, lam, _solve_amplitudes(t, _design(t, axes, lam)[0])[0])


def _strongest_first(parts) -> SRBFLights:
    """Concatenate light sets, ordered by power (RGB sum), strongest first."""
    axes, lam, amp = (np.concatenate([getattr(p, k) for p in parts]) for k in ("axes", "lam", "amp"))
    order = np.argsort(-(amp.sum(axis=1) * srbf_integral(lam)), kind="stable")
    return SRBFLights(axes[order], lam[order], amp[order])


def _report(t: _Target, F, lights: SRBFLights, n_requested, grid, seconds) -> FitReport:
    """Solid-angle weighted rel. L2, log(1+L) RMSE and power ratio of the fitted radiance F on the
    fit grid (§4.5 step 6), and the rel. L2 as the hair sees map and fit (docs/fitting.md §3)."""
    rel = math.sqrt(t.energy(t.L - F) / t.energy(t.L))
    dlog = np.log1p(t.L) - np.log1p(np.maximum(F, 0.0))
    log_rmse = math.sqrt(t.energy(dlog) / (3.0 * t.w.sum()))
    ratio = float(lights.power().sum() / t.power.sum())
    seen_map = seen(t.L, grid, SEEN_WIDTH)
    seen_rel = math.sqrt(t.energy(seen_map - seen(F, grid, SEEN_WIDTH)) / t.energy(seen_map))
    return FitReport(n_requested, len(lights), rel, log_rmse, ratio, seconds, False, grid, seen_rel)


# ---------------------------------------------------------------- the map as the hair sees it (docs/fitting.md)

@functools.lru_cache(maxsize=4)
def _blur_kernel(grid, lam):
    """rfft along the columns of the SRBF kernel G(d_p; d_q, lam) between fit-grid texel centres (it depends
    on (row, row', Δcolumn) only, §4.4), the texel solid angles, and the power a texel of each row spreads
    (Σ_p Δω_p G_pq), so that the blur below keeps ∫L dω exactly."""
    h, w = grid
    theta = np.pi * (np.arange(h) + 0.5) / h
    cos_dphi = np.cos(2.0 * np.pi * np.arange(w) / w)
    dot = (np.sin(theta)[:, None, None] * np.sin(theta)[None, :, None] * cos_dphi
           + (np.cos(theta)[:, None] * np.cos(theta)[None, :])[:, :, None])
    K = np.exp(-np.maximum(2.0 - 2.0 * dot, 0.0) / (lam * lam))
    omega = texel_solid_angles(h, w)[:, 0]
    return np.fft.rfft(K, axis=-1), omega, np.einsum("rsc,r->s", K, omega)


def seen(L, grid, lam):
    """Fit-grid radiance L (h*w, 3) as a hair lobe of bandwidth lam sees it: each texel's power spread by
    the normalised SRBF G(·; d_q, lam) (docs/fitting.md §2), so ∫ seen dω = ∫ L dω; lam = 0: L itself."""
    if lam <= 0.0:
        return L
    h, w = grid
    K_hat, omega, spread = _blur_kernel(grid, float(lam))
    X_hat = np.fft.rfft(L.reshape(h, w, -1) * (omega / spread)[:, None, None], axis=1)
    out = np.fft.irfft(np.einsum("rsf,sfc->rfc", K_hat, X_hat), n=w, axis=1).reshape(L.shape)
    return np.maximum(out, 0.0)                 # round-off only: the kernel is positive


def _sharpened(lights: SRBFLights, lam, lam_lo, power) -> SRBFLights:
    """The lights whose blur by an SRBF of bandwidth lam is ``lights``: λ² - lam² (the bandwidths of two
    convolved SRBFs add in square, docs/fitting.md §2), at least lam_lo, each light's power kept, the
    set scaled to carry ``power`` exactly."""
    if lam <= 0.0 or len(lights) == 0:
        return lights
    sharp = np.sqrt(np.maximum(lights.lam ** 2 - lam * lam, lam_lo * lam_lo))
    return _with_power(SRBFLights(lights.axes, sharp, SRBFLights.amplitudes(lights.light_power(), sharp)), power)


# ---------------------------------------------------------------- public fit entry points

def _as_envmap(envmap) -> EnvMap:
    if isinstance(envmap, EnvMap):
        return envmap
    if isinstance(envmap, (str, os.PathLike)):
        return EnvMap.from_file(envmap)
    return EnvMap.from_array(envmap)


def _check_settings(n_lights, fit_height, iterations, drop_fraction, seen_width):
    if not (isinstance(n_lights, (int, np.integer)) and 1 <= n_lights <= MAX_LIGHTS):
        raise FitError(f"n_lights={n_lights!r}: ask for an integer number of SRBF lights in "
                       f"[1, {MAX_LIGHTS}]")
    if not (isinstance(fit_height, (int, np.integer)) and 8 <= fit_height <= 512):
        raise FitError(f"fit_height={fit_height!r}: use an integer fit-grid height in [8, 512]")
    if not (isinstance(iterations, (int, np.integer)) and iterations >= 0):
        raise FitError(f"iterations={iterations!r}: use a non-negative integer")
    if not 0.0 <= drop_fraction < 0.1:
        raise FitError(f"drop_fraction={drop_fraction!r}: use a power fraction in [0, 0.1)")
    if not 0.0 <= seen_width <= 0.5:
        raise FitError(f"seen_width={seen_width!r}: use an SRBF bandwidth in [0, 0.5] (0: the map itself)")


def fit_srbf(envmap, n_lights: int, *, fit_height: int = 64, iterations: int = 100,
             drop_fraction: float = 0.005, seen_width: float = SEEN_WIDTH):
    """Fit N SRBF lights to an environment (EnvMap, (H, W, 3|4) array, or EXR path) (§4.5).

    -> (SRBFLights strongest first, FitReport).  The map is resampled area-correctly to
    (fit_height, 2 fit_height); λmin is one fit-grid texel (π/fit_height ≈ 0.05 at 128x64).
    Compact bright sources (suns, lamps; at most n // 2 of them) are peeled off first: the light
    of each above the level τ gets 1 to n // 16 lobes (at most 1 + its texels / 2), fitted at
    full resolution; the rest of the map (sources clipped at τ) gets the other lobes on the fit
    grid.  Every part is fitted in linear radiance with its own power preserved, so an
    under-resolved source cannot pull the light of the sky or of other sources into itself.
    The rest of the map is fitted as a hair sees it (docs/fitting.md): blurred by an SRBF of
    bandwidth ``seen_width``, with lobes at least that wide, which are then sharpened by it
    (λ² - seen_width², at least λmin); seen_width = 0 fits the map itself.
    len(lights) <= n_lights: negligible lobes are dropped.  The report is computed on the fit
    grid, with the source lobes area-averaged from full resolution.
    """
    t0 = time.perf_counter()
    _check_settings(n_lights, fit_height, iterations, drop_fraction, seen_width)
    env = _as_envmap(envmap)
    grid, n = (fit_height, 2 * fit_height), int(n_lights)
    t = _Target.of(env if env.shape == grid else env.downsample(*grid))
    groups, tau = _bright_sources(t, grid, n // 2)
    sources = _full_res_sources(env, t, groups, tau, grid)
    extra = max(1, min(n // SOURCE_LOBES_EVERY, n // 2 // max(1, len(groups))))
    peaks = [_fit_source(src, min(1 + len(g) // TEXELS_PER_SOURCE_LOBE, extra), env.shape,
                         grid, iterations // 2)
             for src, g in zip(sources, groups)]
    base = _Target.with_radiance(t.D, t.w, np.maximum(
        t.L - _window_to_grid(sources, [s.target.L for s in sources], env.shape, grid), 0.0))
    lam_lo = math.pi / fit_height
    blurred = _Target.with_radiance(t.D, t.w, seen(base.L, grid, seen_width))
    rest = _fit_part(blurred, _atoms(grid, math.hypot(lam_lo, seen_width)), n - sum(len(p) for p in peaks),
                     iterations, drop_fraction * float(t.power.sum()))
    rest = _sharpened(rest, seen_width, lam_lo, base.power)
    lights = _strongest_first(peaks + [rest])
    if len(rest) == 0:          # the rest of the map was negligible: its power goes to the sources'
        lights = _with_power(lights, t.power)
    F = rest.radiance(t.D) + _window_to_grid(
        sources, [_box(p, s.target) for p, s in zip(peaks, sources)], env.shape, grid)
    return lights, _report(t, F, lights, n, grid, time.perf_counter() - t0)


# ---------------------------------------------------------------- cache

def cache_path(envmap, n_lights: int, cache=None, **settings) -> str:
    """Cache file of a fit, named by the content hash of the sanitised radiance, n_lights, the full
    fit settings and FIT_VERSION, in cache.cache_dir(cache)."""
    return _cache_file(cache, _cache_key(_as_envmap(envmap), n_lights, settings))


def _cache_file(cache, key) -> str:
    return os.path.join(_cache.cache_dir(cache), f"srbf_{key[:40]}.npz")


def _cache_key(env: EnvMap, n_lights, settings) -> str:
    """Hash of everything a fit depends on; settings are completed with fit_srbf's defaults."""
    defaults = {k: p.default for k, p in inspect.signature(fit_srbf).parameters.items()
                if p.kind is p.KEYWORD_ONLY}
    unknown = set(settings) - set(defaults)
    if unknown:
        raise FitError(f"unknown fit settings {sorted(unknown)}: use {sorted(defaults)}")
    full = sorted({**defaults, **settings}.items())
    return _cache.content_hash(FIT_VERSION, env.radiance, int(n_lights), full)


def fit_srbf_cached(envmap, n_lights: int, cache=None, **settings):
    """fit_srbf through the fit cache (§9 schedule: refit only when the environment changes).

    A missing, stale or corrupt cache file is refitted and overwritten atomically; an unusable
    cache folder only costs a warning.  -> (SRBFLights, FitReport with cache_hit).
    """
    t0 = time.perf_counter()
    env = _as_envmap(envmap)
    key = _cache_key(env, n_lights, settings)
    try:
        path = _cache_file(cache, key)
    except _cache.CacheError as e:
        warnings.warn(f"{e} The SRBF fit is not cached.", RuntimeWarning, stacklevel=2)
        return fit_srbf(env, n_lights, **settings)
    hit = _read_cache(path, key)
    if hit is not None:
        lights, report = hit
        return lights, dataclasses.replace(report, seconds=time.perf_counter() - t0, cache_hit=True)
    lights, report = fit_srbf(env, n_lights, **settings)
    try:
        _write_cache(path, key, lights, report)
    except OSError as e:
        warnings.warn(f"SRBF fit cache not written ({e}); the fit is used uncached",
                      RuntimeWarning, stacklevel=2)
    return lights, dataclasses.replace(report, seconds=time.perf_counter() - t0)


FIT_LADDER = (8, 16, 32, 64)       # light counts tried, in order, by fit_srbf_to_error


def fit_srbf_to_error(envmap, target: float, max_lights: int, cache=None, **settings):
    """The smallest fit of FIT_LADDER (then ``max_lights``) whose error as the hair sees it
    (FitReport.seen_l2, the estimate of the image's error, docs/fitting.md §3) is at most ``target``;
    the ``max_lights`` fit when none reaches it, or when target is 0 (a fixed light count).  Each fit goes
    through the cache; the report's seconds cover every fit tried.  -> (SRBFLights, FitReport)."""
    if not (isinstance(target, (int, float)) and 0.0 <= target):
        raise ValueError(f"target fit error {target!r} must be a number >= 0 (e.g. 0.2 for 20 %, 0: no target)")
    t0 = time.perf_counter()
    counts = [n for n in FIT_LADDER if n < max_lights and target > 0.0] + [max_lights]
    for n in counts:
        lights, report = fit_srbf_cached(envmap, n, cache, **settings)
        if report.seen_l2 <= target:
            break
    return lights, dataclasses.replace(report, seconds=time.perf_counter() - t0)


_REPORT_FLOATS = ("rel_l2", "log_rmse", "power_ratio", "seconds", "seen_l2")


def _write_cache(path, key, lights: SRBFLights, report: FitReport):
    with _cache.atomic_path(path, ".npz") as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, key=np.array(key), version=np.array(FIT_VERSION), axes=lights.axes,
                     lam=lights.lam, amp=lights.amp, n_requested=np.array(report.n_requested),
                     grid=np.array(report.grid),
                     **{k: np.array(getattr(report, k)) for k in _REPORT_FLOATS})


def _read_cache(path, key):
    """(SRBFLights, FitReport) from a valid cache file, else None (missing/stale/corrupt)."""
    if not os.path.isfile(path):
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            if str(z["key"]) != key or int(z["version"]) != FIT_VERSION:
                return None
            axes, lam, amp = (np.array(z[k], np.float64) for k in ("axes", "lam", "amp"))
            n = len(lam)
            if axes.shape != (n, 3) or amp.shape != (n, 3) or not (
                    np.isfinite(axes).all() and np.isfinite(lam).all() and np.isfinite(amp).all()):
                return None
            report = FitReport(int(z["n_requested"]), n, cache_hit=False, grid=tuple(int(g) for g in z["grid"]),
                               **{k: float(z[k]) for k in _REPORT_FLOATS})
    except Exception:                          # truncated zip, bad pickle-free arrays, missing keys
        return None
    return SRBFLights(axes, lam, amp), report
