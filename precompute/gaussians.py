"""Gaussian toolkit: 1D and circular Gaussians, products, integrals, erf/erfc and I0e (docs/algorithm.md §1.2, §3).

Everything broadcasts and keeps the input float dtype (float32 in -> float32 math, the GLSL twin),
float64 otherwise.  Constants are python floats so they never promote float32.
"""
from __future__ import annotations

import functools
import math

import numpy as np

TWO_PI = 2.0 * math.pi
HALF_SQRT_PI = 0.5 * math.sqrt(math.pi)
TWO_OVER_SQRT_PI = 2.0 / math.sqrt(math.pi)

# A&S 7.1.25 (the paper's erf), A&S 7.1.26 (erfc form), A&S 9.8.1-2 (I0e), §3.4-3.5.
ERF_P, ERF_A = 0.47047, (0.3480242, -0.0958798, 0.7478556)
ERFC_P, ERFC_A = 0.3275911, (0.254829592, -0.284496736, 1.421413741, -1.453152027, 1.061405429)
I0_SMALL = (1.0, 3.5156229, 3.0899424, 1.2067492, 0.2659732, 0.0360768, 0.0045813)
I0_LARGE = (0.39894228, 0.01328592, 0.00225319, -0.00157565, 0.00916281,
            -0.02057706, 0.02635537, -0.01647633, 0.00392377)
I0_SPLIT = 3.75
SERIES_MAX = 0.5        # §3.4 rule 2: series below this |x|
TAIL_MIN = 2.0          # §3.4 rule 3: erfc differences when both |x| exceed this
RHO_UNIFORM = 0.99      # §3.7 step 1
KAPPA_MIN = 0.1         # §3.7 step 3
RHO_MIN = 1e-6          # keeps kappa0 = 1/(2 pi rho^2) finite in float32 (E -> 0: lambda ~ 4e-6)
WIDTH_ITERATIONS = 4    # §3.7 step 3, fixed (§10.10)


class GaussianInputError(ValueError):
    """An argument of the Gaussian toolkit is outside its domain."""


def _floats(*xs):
    """Inputs as arrays of one common float dtype (float32 stays float32, ints become float64)."""
    xs = [x if isinstance(x, (int, float)) else np.asarray(x) for x in xs]    # python scalars stay weak
    dt = np.result_type(*xs)
    if not np.issubdtype(dt, np.floating):
        dt = np.float64
    return tuple(np.asarray(x, dtype=dt) for x in xs)


def _elementwise(fn):
    """Arguments in one float dtype; 0-d ones run as shape (1, ...) so that numpy 1.x keeps float32 math float32."""
    @functools.wraps(fn)
    def wrapper(*args):
        arrays = _floats(*args)
        ndim = max(a.ndim for a in arrays)
        out = fn(*(a.reshape((1,) * max(ndim, 1)) if a.ndim == 0 else a for a in arrays))
        if ndim:
            return out
        return tuple(o.reshape(()) for o in out) if isinstance(out, tuple) else out.reshape(())
    return wrapper


def _require(ok, message):
    if not np.all(ok):
        raise GaussianInputError(message)


def _horner(coeffs, s):
    """sum_k coeffs[k] s^k."""
    out = np.full_like(s, coeffs[-1])
    for c in coeffs[-2::-1]:
        out = out * s + c
    return out


@_elementwise
def wrap(x):
    """§1.1: x - 2pi floor((x+pi)/2pi), in [-pi, pi) up to one rounding of 2pi k."""
    return x - TWO_PI * np.floor((x + math.pi) / TWO_PI)


@_elementwise
def gauss(x, mu, lam):
    """§1.2: g(x; mu, lam) = exp(-(x-mu)^2/lam^2)."""
    _require(~(lam <= 0), "gauss: width lam must be > 0; pass a positive width (radians)")
    return np.exp(-np.square((x - mu) / lam))


@_elementwise
def circ_gauss(phi, mu, lam):
    """§1.2 / §10.5: g^c(phi; mu, lam) = exp(-4 sin^2((phi-mu)/2)/lam^2)."""
    _require(~(lam <= 0), "circ_gauss: width lam must be > 0; pass a positive width (radians)")
    return np.exp(-np.square(2.0 * np.sin(0.5 * (phi - mu)) / lam))


@_elementwise
def gauss_product(mu1, lam1, mu2, lam2):
    """§3.2 (corrected negative exponent): g1 g2 = b g3, returns (b, mu3, lam3)."""
    _require(~((lam1 <= 0) | (lam2 <= 0)), "gauss_product: widths must be > 0; pass positive lam1, lam2")
    v1, v2 = np.square(lam1), np.square(lam2)
    b = np.exp(-np.square(mu1 - mu2) / (v1 + v2))
    return b, (mu1 * v2 + mu2 * v1) / (v1 + v2), lam1 * lam2 / np.hypot(lam1, lam2)


@_elementwise
def circ_product_factor(delta, kap1, kap2):
    """§3.6 cancellation-free log factor and sharpness of g^c(mu1, kap1) g^c(mu2, kap2), delta = mu1 - mu2:
    returns (ell = log b <= 0, kap3); the centre is not needed for the integral 2pi e^ell I0e(kap3)."""
    _require(~((kap1 < 0) | (kap2 < 0)), "circ_product: sharpness must be >= 0; pass kap = 2/lam^2")
    half = 0.5 * delta
    kap3 = np.sqrt(np.square(kap1 - kap2) + 4.0 * kap1 * kap2 * np.square(np.cos(half)))
    denom = np.maximum(kap1 + kap2 + kap3, np.finfo(kap3.dtype).tiny)   # 0 only for two uniform lobes
    return -4.0 * kap1 * kap2 * np.square(np.sin(half)) / denom, kap3


@_elementwise
def circ_product(mu1, kap1, mu2, kap2):
    """§3.6 cancellation-free log form, sharpness kap = 2/lam^2: returns (ell = log b <= 0, mu3, kap3)."""
    ell, kap3 = circ_product_factor(mu1 - mu2, kap1, kap2)
    mu3 = np.arctan2(kap1 * np.sin(mu1) + kap2 * np.sin(mu2), kap1 * np.cos(mu1) + kap2 * np.cos(mu2))
    return ell, mu3, kap3


@_elementwise
def i0e(kappa):
    """§3.5: exp(-kappa) I0(kappa), A&S 9.8.1 (kappa < 3.75) and 9.8.2, never forming I0 or e^kappa."""
    _require(~(kappa < 0), "i0e: kappa must be >= 0; pass a sharpness kappa = 2/lam^2")
    small = np.minimum(kappa, I0_SPLIT)
    large = np.maximum(kappa, I0_SPLIT)
    below = np.exp(-small) * _horner(I0_SMALL, np.square(small / I0_SPLIT))
    above = _horner(I0_LARGE, I0_SPLIT / large) / np.sqrt(large)
    return np.where(kappa < I0_SPLIT, below, above)


@_elementwise
def circ_integral_kappa(kappa):
    """§3.5: int_{-pi}^{pi} g^c dphi = 2 pi I0e(kappa)."""
    return TWO_PI * i0e(kappa)


@_elementwise
def circ_integral(lam):
    """§3.5: I(lam) = 2 pi I0e(2/lam^2)."""
    _require(~(lam <= 0), "circ_integral: width lam must be > 0; pass a positive width (radians)")
    return circ_integral_kappa(2.0 / np.square(lam))


def _erf_positive(x):
    """§3.4 rules 1-2 for x >= 0: the series below 0.5, A&S 7.1.25 above."""
    t = 1.0 / (1.0 + ERF_P * x)
    as25 = 1.0 - t * _horner(ERF_A, t) * np.exp(-np.square(x))
    xs = np.minimum(x, SERIES_MAX)                      # series only where it is used: no overflow
    series = TWO_OVER_SQRT_PI * xs * _horner((1.0, -1.0 / 3.0, 1.0 / 10.0, -1.0 / 42.0), np.square(xs))
    return np.where(x < SERIES_MAX, series, as25)


@_elementwise
def erf_as(x):
    """§3.4: paper's erf (A&S 7.1.25, series near 0), odd extension."""
    return np.copysign(_erf_positive(np.abs(x)), x)


def _erfc_positive(x):
    """A&S 7.1.26 erfc form for x >= 0: t poly(t) e^{-x^2}."""
    t = 1.0 / (1.0 + ERFC_P * x)
    return t * _horner(ERFC_A, t) * np.exp(-np.square(x))


@_elementwise
def erfc_as(x):
    """§3.4 rule 3: erfc by A&S 7.1.26, erfc(-x) = 2 - erfc(x)."""
    e = _erfc_positive(np.abs(x))
    return np.where(x < 0, 2.0 - e, e)


@_elementwise
def erf_diff(x0, x1):
    """§3.4 rule 3: erf(x1) - erf(x0), as erfc(|x0|) - erfc(|x1|) when both lie beyond 2 on one side."""
    neg = (x0 < -TAIL_MIN) & (x1 < -TAIL_MIN)           # mirror: erf(x1)-erf(x0) = erfc(-x1)-erfc(-x0)
    tail = neg | ((x0 > TAIL_MIN) & (x1 > TAIL_MIN))
    u0, u1 = np.where(neg, -x1, x0), np.where(neg, -x0, x1)
    return np.where(tail, _erfc_positive(np.abs(u0)) - _erfc_positive(np.abs(u1)), erf_as(x1) - erf_as(x0))


@_elementwise
def gauss_integral(x0, x1, mu, lam):
    """§3.3: int_{x0}^{x1} g(x; mu, lam) dx = (sqrt(pi)/2) lam [erf((x-mu)/lam)]."""
    _require(~(lam <= 0), "gauss_integral: width lam must be > 0; pass a positive width (radians)")
    return HALF_SQRT_PI * lam * erf_diff((x0 - mu) / lam, (x1 - mu) / lam)


def linear_quadrature(x_nodes, f_nodes, mu, lam):
    """§3.3 centred form, §5.4 step 4: int g(x; mu, lam) f~(x) dx, f~ the piecewise-linear interpolant.

    Nodes lie along the last axis (any, non-uniform, positions); mu and lam broadcast against the leading axes.
    Per segment: A [G0] - (q lam^2 / 2) [g] with q the slope and A = f~ extended to x = mu.
    """
    x, f, mu, lam = _floats(x_nodes, f_nodes, mu, lam)
    _require(x.ndim >= 1 and f.ndim >= 1 and x.shape[-1] == f.shape[-1] >= 2,
             "linear_quadrature: x_nodes and f_nodes need the same number (>= 2) of nodes on the last axis")
    mu, lam = mu[..., None], lam[..., None]
    x0, x1, f0 = x[..., :-1], x[..., 1:], f[..., :-1]
    dx = x1 - x0
    q = np.diff(f, axis=-1) / np.where(dx == 0, 1.0, dx)   # zero-length segments contribute 0 below
    a = f0 + q * (mu - x0)
    dg = gauss(x1, mu, lam) - gauss(x0, mu, lam)
    return np.sum(a * gauss_integral(x0, x1, mu, lam) - 0.5 * q * np.square(lam) * dg, axis=-1)


@_elementwise
def width_from_energy(a, E):
    """§3.7: sharpness kappa with a I(kappa) = E; returns (a_out, kappa), kappa = 0 (a_out = E/2pi) if rho >= 0.99.

    a_out = E / I(kappa) keeps the energy exact where the fixed 4 iterations or the kappa >= 0.1 clamp stop
    short of the root (rho in ~[0.9, 0.99): up to 8 % energy otherwise); elsewhere a_out = a to < 1e-3.
    """
    _require(~((a <= 0) | (E < 0)),
             "width_from_energy: need a peak a > 0 and an energy E >= 0; cull empty lobes before the solve")
    rho = np.clip(E / (TWO_PI * a), RHO_MIN, RHO_UNIFORM)
    rho2 = np.square(rho)
    kappa = 1.0 / (TWO_PI * rho2)
    for _ in range(WIDTH_ITERATIONS):
        kappa = np.maximum(kappa * np.square(i0e(kappa)) / rho2, KAPPA_MIN)
    uniform = rho >= RHO_UNIFORM
    kappa = np.where(uniform, 0.0, kappa).astype(kappa.dtype)
    return E / circ_integral_kappa(kappa), kappa


@functools.lru_cache(maxsize=None)
def legendre_rule(n):
    """Gauss-Legendre nodes and weights on [-1, 1] (float64, cached: building 512 nodes costs ~60 ms)."""
    x, w = np.polynomial.legendre.leggauss(n)
    x.flags.writeable = False
    w.flags.writeable = False
    return x, w
