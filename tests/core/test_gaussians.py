"""docs/algorithm.md §15 "Gaussian toolkit and special functions", tolerances of §12, against independent oracles.

Oracles: scipy.special (erf, erfc, i0e), scipy.integrate.quad (nested for the 2D integrals), closed forms written out here.
Measured numbers are printed (run with -s to see them).
"""
import math

import numpy as np
import pytest
import scipy.integrate as si
import scipy.special as sp
from hypothesis import given, settings, strategies as st

from hair_lookdev.precompute import gaussians as G

PI = math.pi
PROPS = settings(max_examples=200, derandomize=True, deadline=None, database=None)
ANGLE = st.floats(-PI, PI)
LOG_KAPPA = st.floats(-3.0, 7.0).map(lambda e: 10.0 ** e)      # kappa in [1e-3, 1e7]
DTYPES = (np.float32, np.float64)


def quad(f, a, b, **kw):
    return si.quad(f, a, b, epsabs=0.0, epsrel=1e-12, limit=400, **kw)[0]


def exact_erf_diff(x0, x1):
    """Oracle erf(x1) - erf(x0) (scipy), in the tails as erfc differences."""
    x0, x1 = np.asarray(x0, float), np.asarray(x1, float)
    return np.select([(x0 > 0) & (x1 > 0), (x0 < 0) & (x1 < 0)],
                     [sp.erfc(x0) - sp.erfc(x1), sp.erfc(-x1) - sp.erfc(-x0)], sp.erf(x1) - sp.erf(x0))


def lam_of(kappa):
    return np.sqrt(2.0 / np.asarray(kappa, float))


# --- §1.2 definitions ------------------------------------------------------------------------------------

def test_definitions_match_formulas():
    rng = np.random.default_rng(0)
    x, mu, lam = rng.uniform(-4, 4, 1000), rng.uniform(-4, 4, 1000), rng.uniform(0.01, 3, 1000)
    np.testing.assert_allclose(G.gauss(x, mu, lam), np.exp(-(x - mu) ** 2 / lam ** 2), rtol=1e-12, atol=1e-300)
    np.testing.assert_allclose(G.circ_gauss(x, mu, lam), np.exp(2 * (np.cos(x - mu) - 1) / lam ** 2),
                               rtol=1e-9, atol=1e-300)
    d32 = np.float32(np.geomspace(1e-4, 0.1, 200))                 # §10.5: near the centre, float32
    got = G.circ_gauss(d32, np.float32(0), np.float32(0.01))
    np.testing.assert_allclose(got, G.circ_gauss(d32.astype(float), 0.0, 0.01), rtol=2e-5, atol=1e-30)
    np.testing.assert_allclose(G.wrap(x + 2 * PI * rng.integers(-5, 5, 1000)), np.angle(np.exp(1j * x)),
                               atol=1e-12)


# --- §3.1 circular vs ordinary Gaussian ------------------------------------------------------------------

def circ_vs_gauss_error(lam, mu=0.7):
    d = np.linspace(-PI, PI, 8001)
    return np.max(np.abs(G.circ_gauss(mu + d, mu, lam) - G.gauss(mu + d, mu, lam)))


def test_circular_vs_ordinary_gaussian():
    errs = np.array([circ_vs_gauss_error(lam) for lam in np.linspace(0.01, PI / 6 * (1 - 1e-9), 120)])
    print(f"\n§3.1 max|g^c-g|: {errs.max():.5f} (lambda<pi/6), {circ_vs_gauss_error(0.3):.5f} at 0.3, "
          f"{circ_vs_gauss_error(1.0):.4f} at 1.0")
    assert errs.max() <= 0.013
    assert circ_vs_gauss_error(1.0) > 0.013          # the metric does discriminate


# --- §3.5 integral of a circular Gaussian -----------------------------------------------------------------

def test_circ_integral_gaussian_rule():
    lam = np.linspace(0.01, PI / 6 * (1 - 1e-9), 200)
    rel = np.abs(math.sqrt(PI) * lam / (2 * PI * sp.i0e(2 / lam ** 2)) - 1)
    at1 = abs(math.sqrt(PI) / (2 * PI * sp.i0e(2.0)) - 1)
    print(f"\n§3.5 sqrt(pi) lam vs exact: max {rel.max():.4f} (lambda<pi/6), {at1:.4f} at lambda=1")
    assert rel.max() <= 0.019
    assert at1 > 0.019


def test_circ_integral_exact_matches_quadrature():
    worst = 0.0
    for lam in np.geomspace(0.01, 10.0, 25):
        ref = quad(lambda p: math.exp(2 * (math.cos(p) - 1) / lam ** 2), -PI, PI, points=[0.0])
        worst = max(worst, abs(G.circ_integral(lam) / ref - 1), abs(G.circ_integral_kappa(2 / lam ** 2) / ref - 1))
    print(f"\n§3.5 2pi I0e vs quad: max rel {worst:.2e}")
    assert worst <= 1e-6


# --- §3.2 product of 1D Gaussians -------------------------------------------------------------------------

def test_gauss_product_corrected_sign():
    rng = np.random.default_rng(1)
    mu1, mu2, x = rng.uniform(-3, 3, (3, 5000))
    lam1, lam2 = rng.uniform(0.05, 2, (2, 5000))
    b, mu3, lam3 = G.gauss_product(mu1, lam1, mu2, lam2)
    lhs = G.gauss(x, mu1, lam1) * G.gauss(x, mu2, lam2)
    good = np.max(np.abs(lhs - b * G.gauss(x, mu3, lam3)) / np.maximum(lhs, 1e-300))
    np.testing.assert_allclose(b, np.exp(-(mu1 - mu2) ** 2 / (lam1 ** 2 + lam2 ** 2)), rtol=1e-13)
    # the supplemental document's printed b = exp(+(mu1-mu2)^2/(lam1^2+lam2^2)), at one separated pair
    b_printed = math.exp((0.0 - 1.0) ** 2 / (0.5 ** 2 + 0.7 ** 2))
    _, m3, l3 = G.gauss_product(0.0, 0.5, 1.0, 0.7)
    xs = np.linspace(-1, 2, 31)
    printed = np.max(np.abs(G.gauss(xs, 0.0, 0.5) * G.gauss(xs, 1.0, 0.7) / (b_printed * G.gauss(xs, m3, l3)) - 1))
    print(f"\n§3.2 product identity rel error: corrected {good:.1e}, printed sign {printed:.2f}")
    assert good <= 1e-12
    assert printed > 0.5


# --- §3.6 product of circular Gaussians -------------------------------------------------------------------

def test_circ_product_identity_float64():
    rng = np.random.default_rng(2)
    n = 20000
    mu1, mu2, phi = rng.uniform(-PI, PI, (3, n))
    kap1, kap2 = 10.0 ** rng.uniform(-3, 4, (2, n))
    ell, mu3, kap3 = G.circ_product(mu1, kap1, mu2, kap2)
    lhs = G.circ_gauss(phi, mu1, lam_of(kap1)) * G.circ_gauss(phi, mu2, lam_of(kap2))
    rhs = np.exp(ell) * np.exp(kap3 * (np.cos(phi - mu3) - 1))
    vec = np.hypot(kap1 * np.cos(mu1) + kap2 * np.cos(mu2), kap1 * np.sin(mu1) + kap2 * np.sin(mu2))
    print(f"\n§3.6 circular product identity: max abs {np.max(np.abs(lhs - rhs)):.1e}")
    np.testing.assert_allclose(rhs, lhs, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(kap3, vec, rtol=1e-9, atol=1e-9)
    assert np.all(ell <= 0)
    # antipodal equal widths: kappa3 = 0 is legal and the integral stays finite
    ell0, _, kap0 = G.circ_product(0.5, 3.0, 0.5 - PI, 3.0)
    assert abs(kap0) < 1e-7 and abs(ell0 + 6.0) < 1e-12


def test_circ_product_integral():
    for mu1, kap1, mu2, kap2 in [(0.3, 5.0, -2.0, 0.7), (3.0, 200.0, -3.1, 50.0), (0.0, 2.0, PI, 2.0)]:
        ell, mu3, kap3 = G.circ_product(mu1, kap1, mu2, kap2)
        ref = quad(lambda p: math.exp(kap1 * (math.cos(p - mu1) - 1) + kap2 * (math.cos(p - mu2) - 1)),
                   -PI, PI, points=[mu1, mu2, float(mu3)])
        assert abs(2 * PI * math.exp(ell) * G.i0e(kap3) / ref - 1) <= 1e-6


def naive_log_b(mu1, kap1, mu2, kap2):
    """The supplemental document's b = exp(-k1 - k2 + k3), in log space, k3 = |vector sum|."""
    m = kap1 * np.cos(mu1) + kap2 * np.cos(mu2)
    n = kap1 * np.sin(mu1) + kap2 * np.sin(mu2)
    return -kap1 - kap2 + np.sqrt(m * m + n * n)


def test_log_b_float32_stable_naive_fails():
    rng = np.random.default_rng(3)
    lam = np.geomspace(0.01, 3.0, 40)
    delta = np.concatenate([np.linspace(-PI, PI, 721), np.geomspace(1e-6, 0.1, 40), -np.geomspace(1e-6, 0.1, 40)])
    L1, L2, D = np.meshgrid(lam, lam, delta, indexing="ij")
    mu2 = rng.uniform(-PI, PI, D.shape)
    worst = 0.0
    # random centres with |delta| <= pi, and centre 0 with every delta in [-2pi, 2pi] (exactly representable)
    for m1, m2 in [(mu2 + D, mu2), (2 * D, np.zeros_like(D))]:
        args32 = [v.astype(np.float32) for v in (m1, 2 / L1 ** 2, m2, 2 / L2 ** 2)]
        ell32 = G.circ_product(*args32)[0]
        ell64 = G.circ_product(*(v.astype(np.float64) for v in args32))[0]
        assert ell32.dtype == np.float32
        worst = max(worst, np.max(np.abs(ell32 - ell64) / np.maximum(np.abs(ell64), 1e-300)))
    print(f"\n§3.6 float32 log b: max rel error {worst:.1e} (stable)")
    assert worst <= 1e-5

    d = np.geomspace(1e-4, 3, 300)
    for lam1, lam2 in [(0.01, 0.01), (0.01, 0.3)]:
        args32 = [np.asarray(v, np.float32) for v in (0.7 + d, 2 / lam1 ** 2, 0.7 + 0 * d, 2 / lam2 ** 2)]
        ref = G.circ_product(*(v.astype(np.float64) for v in args32))[0]
        naive = np.max(np.abs(naive_log_b(*args32) / ref - 1))
        stable = np.max(np.abs(G.circ_product(*args32)[0] / ref - 1))
        print(f"    lambda=({lam1}, {lam2}): naive -k1-k2+k3 max rel error {naive:.2g}, stable {stable:.1e}")
        assert naive > 0.1 and stable <= 1e-5


# --- §3.3 integrals against polynomials -------------------------------------------------------------------

@pytest.fixture
def exact_erf(monkeypatch):
    """Swap the paper's erf for scipy's, so the closed-form algebra is checked on its own."""
    monkeypatch.setattr(G, "erf_diff", exact_erf_diff)


INTERVALS = [(-0.4, 0.9, 0.2, 0.3), (1.35, 1.45, 1.4, 0.01), (-1.5, 1.5, -0.3, 1.2), (0.5, 2.0, -1.0, 0.7),
             (-3.0, 3.0, 0.0, 0.05), (1.41, 1.6, 1.4, 0.01)]


def test_polynomial_closed_forms(exact_erf):
    worst = 0.0
    for x0, x1, mu, lam in INTERVALS:
        g = lambda x: math.exp(-((x - mu) / lam) ** 2)
        pts = [p for p in (mu, 0.0) if x0 < p < x1] or None          # peak of g, kink of |x|
        g0 = G.gauss_integral(x0, x1, mu, lam)
        g1 = G.linear_quadrature([x0, x1], [x0, x1], mu, lam)                      # f = x
        gc = G.linear_quadrature([x0, x1], [x0 - mu, x1 - mu], mu, lam)            # f = x - mu: pure lam^2 term
        # §3.3 x^2 antiderivative, written out here
        zz = lambda x: (mu ** 2 + lam ** 2 / 2) * 0.5 * math.sqrt(PI) * lam * sp.erf((x - mu) / lam) \
            - lam ** 2 / 2 * (x + mu) * g(x)
        for got, f in [(g0, lambda x: 1.0), (g1, lambda x: x), (gc, lambda x: x - mu), (zz(x1) - zz(x0), lambda x: x * x)]:
            scale = quad(lambda x: abs(f(x)) * g(x), x0, x1, points=pts)        # f = x - mu can integrate to 0
            ref = si.quad(lambda x: f(x) * g(x), x0, x1, points=pts, epsabs=1e-13 * scale, epsrel=1e-12)[0]
            err = abs(got - ref) / scale
            worst = max(worst, err)
            assert err <= 1e-10, (x0, x1, mu, lam, got, ref)
    print(f"\n§3.3 closed forms vs quad: max rel {worst:.1e}")


def test_linear_quadrature_exact_for_linear_and_nonuniform_nodes(exact_erf):
    rng = np.random.default_rng(4)
    worst_lin = worst_pl = 0.0
    for _ in range(30):
        mu, lam = rng.uniform(-1.5, 1.5), 10 ** rng.uniform(-2, 0.3)
        nodes = np.sort(rng.uniform(-PI / 2, PI / 2, rng.integers(2, 10)))
        a, q = rng.uniform(-2, 2, 2)
        g = lambda x: math.exp(-((x - mu) / lam) ** 2)
        pts = list(nodes) + ([mu] if nodes[0] < mu < nodes[-1] else [])
        ref = quad(lambda x: (a + q * x) * g(x), nodes[0], nodes[-1], points=pts)
        got = G.linear_quadrature(nodes, a + q * nodes, mu, lam)
        worst_lin = max(worst_lin, abs(got - ref) / max(abs(ref), 1e-200))
        f = rng.uniform(-1, 2, nodes.size)                                          # piecewise linear
        ref = quad(lambda x: np.interp(x, nodes, f) * g(x), nodes[0], nodes[-1], points=pts)
        got = G.linear_quadrature(nodes, f, mu, lam)
        worst_pl = max(worst_pl, abs(got - ref) / max(abs(ref), 1e-200))
    print(f"\n§5.4 linear quadrature (exact erf): linear f max rel {worst_lin:.1e}, "
          f"piecewise-linear f {worst_pl:.1e}")
    assert worst_lin <= 1e-12
    assert worst_pl <= 1e-11


def test_paper_erf_integrals_within_erf_bound():
    rng = np.random.default_rng(5)
    x0, x1, mu = rng.uniform(-3, 3, (3, 2000))
    lam = 10 ** rng.uniform(-2, 0.5, 2000)
    exact = 0.5 * math.sqrt(PI) * lam * exact_erf_diff((x0 - mu) / lam, (x1 - mu) / lam)
    err = np.abs(G.gauss_integral(x0, x1, mu, lam) - exact) / lam
    assert err.max() <= 0.5 * math.sqrt(PI) * 2 * 2.5e-5


def test_linear_quadrature_broadcasting():
    x = np.linspace(-1, 1, 5)
    f = np.stack([np.cos(x), np.sin(x) + 1, x ** 2])
    mu, lam = np.array([0.1, -0.2, 0.3]), np.array([0.2, 0.5, 1.0])
    got = G.linear_quadrature(x, f, mu, lam)
    assert got.shape == (3,)
    for i in range(3):
        assert got[i] == pytest.approx(float(G.linear_quadrature(x, f[i], mu[i], lam[i])), rel=1e-14)
    assert G.linear_quadrature(np.broadcast_to(x, (2, 4, 5)), np.ones((2, 4, 5)), 0.0, np.ones((2, 4))).shape == (2, 4)


# --- §3.4 erf and erfc ------------------------------------------------------------------------------------

def test_erf_as_errors():
    x32 = np.linspace(-6, 6, 400001).astype(np.float32)
    e32 = G.erf_as(x32)
    assert e32.dtype == np.float32
    abs_err = np.max(np.abs(e32 - sp.erf(x32.astype(float))))
    rel_small = {}
    for dt in DTYPES:
        xs = np.geomspace(1e-10, 0.5, 20001).astype(dt)
        rel_small[dt] = np.max(np.abs(G.erf_as(xs) / sp.erf(xs.astype(float)) - 1))
    xc = np.linspace(-3, 3, 120001).astype(np.float32)
    erfc_rel = np.max(np.abs(G.erfc_as(xc) / sp.erfc(xc.astype(float)) - 1))
    one_minus = abs((1 - G.erf_as(np.float32(3))) / sp.erfc(3) - 1)
    x64 = np.linspace(0, 6, 60001)
    erfc_abs = np.max(np.abs(G.erfc_as(x64) - sp.erfc(x64)))                # A&S states 1.5e-7 (docs/validation.md §5.4)
    print(f"\n§3.4 erf 7.1.25 float32 max abs {abs_err:.2e}; series rel (0,0.5] f32 {rel_small[np.float32]:.2e} "
          f"f64 {rel_small[np.float64]:.2e}; erfc 7.1.26 rel x<=3 f32 {erfc_rel:.2e}, abs f64 {erfc_abs:.2e}; "
          f"1-erf(3) rel {one_minus:.3f}")
    assert abs_err <= 2.5e-5
    assert max(rel_small.values()) <= 3e-5
    assert erfc_rel <= 7e-4
    assert erfc_abs <= 1.5e-7
    assert one_minus > 7e-4                                     # why the erfc form exists
    for dt in DTYPES:
        x = np.linspace(0, 8, 10001).astype(dt)
        assert np.array_equal(G.erf_as(-x), -G.erf_as(x))
        x = x[1:]                                               # erfc_as(0) = 1 - 1e-9, not exactly 1
        assert np.array_equal(G.erfc_as(-x), 2 - G.erfc_as(x))
    assert G.erf_as(0.0) == 0.0 and G.erf_as(1e-30) > 0


def test_erf_diff_tails():
    pairs = np.array([(2.1, 2.9), (2.5, 3.0), (2.01, 2.6), (-2.9, -2.1), (-3.0, -2.5)], np.float32)
    got = G.erf_diff(pairs[:, 0], pairs[:, 1])
    ref = exact_erf_diff(pairs[:, 0], pairs[:, 1])
    assert got.dtype == np.float32
    assert np.max(np.abs(got / ref - 1)) <= 1e-3
    x0, x1 = np.float32(4.0), np.float32(5.0)
    naive = G.erf_as(x1) - G.erf_as(x0)
    tail = G.erf_diff(x0, x1)
    ref = sp.erfc(4.0) - sp.erfc(5.0)
    print(f"\n§3.4 erf(5)-erf(4) float32: naive 1-erf rel error {abs(naive / ref - 1):.2f}, "
          f"erfc form {abs(tail / ref - 1):.1e}")
    assert abs(naive / ref - 1) > 0.5 and abs(tail / ref - 1) <= 3e-3


# --- §3.5 I0e ---------------------------------------------------------------------------------------------

def test_i0e():
    k = np.concatenate([np.linspace(0, 10, 100001), np.geomspace(10, 2e5, 100001)])
    rel = np.max(np.abs(G.i0e(k) / sp.i0e(k) - 1))
    below = G.i0e(np.nextafter(3.75, 0.0))
    jump = abs(below / G.i0e(3.75) - 1)
    print(f"\n§3.5 I0e max rel {rel:.2e} on [0, 2e5]; jump at 3.75 {jump:.1e}")
    assert rel <= 1e-6
    assert jump <= 1e-6
    assert G.i0e(0.0) == 1.0
    k32 = k.astype(np.float32)
    assert G.i0e(k32).dtype == np.float32
    assert np.max(np.abs(G.i0e(k32) / sp.i0e(k32.astype(float)) - 1)) <= 1e-5


# --- §3.7 width from energy -------------------------------------------------------------------------------

def test_width_from_energy():
    lam = np.geomspace(0.01, 2.0, 400)
    a = 10 ** np.random.default_rng(6).uniform(-3, 3, lam.size)
    E = a * 2 * PI * sp.i0e(2 / lam ** 2)
    for dt in DTYPES:
        a_out, kappa = G.width_from_energy(a.astype(dt), E.astype(dt))
        assert kappa.dtype == dt and a_out.dtype == dt
        rel = np.abs(lam_of(kappa) / lam - 1)
        energy = a_out.astype(float) * 2 * PI * sp.i0e(kappa.astype(float))
        np.testing.assert_allclose(energy, E, rtol=1e-5 if dt is np.float32 else 1e-6)   # I0e polynomial: 5e-7
        np.testing.assert_allclose(a_out, a, rtol=1e-3)
        if dt is np.float64:
            rho = E / (2 * PI * a)
            start = np.abs(lam_of(1 / (2 * PI * rho ** 2)) / lam - 1)
            print(f"\n§3.7 width solve max rel lambda error: {rel[lam <= 1.6].max():.1e} (lambda<=1.6), "
                  f"{rel[-1]:.1e} at 2; Gaussian start alone {np.interp(1.0, lam, start):.3f} at 1")
        assert rel.max() <= 1e-3
    a_out, kappa = G.width_from_energy(np.array([1.0, 2.0]), np.array([2 * PI * 0.995, 2 * PI * 2.5]))
    np.testing.assert_array_equal(kappa, [0.0, 0.0])
    np.testing.assert_allclose(a_out, [0.995, 2.5], rtol=1e-15)
    a_out, kappa = G.width_from_energy(np.ones(3), 2 * PI * np.array([0.95, 0.96, 0.985]))   # clamp kappa >= 0.1
    np.testing.assert_array_equal(kappa, 0.1)
    np.testing.assert_allclose(a_out * 2 * PI * sp.i0e(0.1), 2 * PI * np.array([0.95, 0.96, 0.985]),
                               rtol=1e-6)                                     # energy kept exact by a_out
    a_out, kappa = G.width_from_energy(1.0, 0.0)                                 # empty lobe: narrow, finite
    assert np.isfinite(kappa) and kappa > 1e9


# --- §5.4 linear quadrature accuracy ----------------------------------------------------------------------

SMOOTH = {
    "cos^2": lambda x: np.cos(x) ** 2,
    "1+sin(2x)/2": lambda x: 1 + 0.5 * np.sin(2 * x),
    "gauss(x-0.2)": lambda x: np.exp(-(x - 0.2) ** 2),
    "cos^2/cos^2(theta_d)": lambda x: np.cos(x) ** 2 / np.cos((0.3 - x) / 2) ** 2,
    "von Mises": lambda x: np.exp(np.cos(x - 0.4) - 1),
    "1+x+x^2": lambda x: 1 + x + x ** 2,
}


def quadrature_error(f, mu, lam, n):
    """§5.4 window and uniform nodes, relative error against quad over the same window."""
    xa, xb = max(-PI / 2, mu - 3 * lam), min(PI / 2, mu + 3 * lam)
    x = np.linspace(xa, xb, n + 1)
    ref = quad(lambda t: math.exp(-((t - mu) / lam) ** 2) * float(f(t)), xa, xb, points=[min(max(mu, xa), xb)])
    return float(G.linear_quadrature(x, f(x), mu, lam)) / ref - 1


def test_linear_quadrature_accuracy():
    e4, e8 = [], []
    for f in SMOOTH.values():
        for mu in (-1.2, -0.6, 0.0, 0.5, 1.0):
            for lam in (0.05, 0.1, 0.2, 0.25, 0.3, 0.5, 0.8):
                clipped = mu - 3 * lam < -PI / 2 or mu + 3 * lam > PI / 2
                if lam < 0.3 and not clipped:                      # where §5.4 uses 4 segments
                    e4.append(abs(quadrature_error(f, mu, lam, 4)))
                e8.append(abs(quadrature_error(f, mu, lam, 8)))
    print(f"\n§5.4 linear quadrature rel error: 4 segments {min(e4):.1e}..{max(e4):.3f}, "
          f"8 segments {min(e8):.1e}..{max(e8):.3f}")
    for name, f in SMOOTH.items():
        edge = [quadrature_error(f, s * PI / 2, lam, n) for s in (1, -1) for lam in (0.1, 0.3, 0.8) for n in (4, 8)]
        print(f"    Gaussian at +-pi/2, {name:22s} (lam 0.1/0.3/0.8 x n 4/8): "
              + " ".join(f"{e:+.3f}" for e in edge))
    assert max(e4) <= 0.07
    assert max(e8) <= 0.03


# --- §3.8 Eq. 33 identity ---------------------------------------------------------------------------------

LOBES = {
    "g^c(pi, 0.5)": lambda p: G.circ_gauss(p, PI, 0.5),
    "g^c(0, 0.3)": lambda p: G.circ_gauss(p, 0.0, 0.3),
    "g^c(+-2, 0.4)": lambda p: G.circ_gauss(p, 2.0, 0.4) + G.circ_gauss(p, -2.0, 0.4),
    "|cos/2|^1": lambda p: abs(math.cos(p / 2)),
    "|cos/2|^3": lambda p: abs(math.cos(p / 2)) ** 3,
    "|cos/2|^6": lambda p: abs(math.cos(p / 2)) ** 6,
}


def double_integral(N, lo, hi):
    """int_{lo}^{hi} dphi_o int_{-pi/2}^{pi/2} N(phi_o - phi_d) dphi_d, inner split at the kinks of N at +-pi."""
    def inner(po):
        kinks = [k for k in (po - PI, po + PI) if -PI / 2 < k < PI / 2]
        return si.quad(lambda pd: float(N(po - pd)), -PI / 2, PI / 2, points=kinks or None,
                       epsabs=1e-12, epsrel=1e-12)[0]
    return si.quad(inner, lo, hi, epsabs=1e-11, epsrel=1e-11)[0]


@pytest.mark.parametrize("name", LOBES)
def test_eq33_identity_and_backward(name):
    N = LOBES[name]
    forward = 2 * quad(lambda p: p * float(N(p)), 0, PI)
    backward = 2 * quad(lambda p: (PI - p) * float(N(p)), 0, PI)
    assert abs(double_integral(N, PI / 2, 3 * PI / 2) - forward) <= 1e-6
    assert abs(double_integral(N, -PI / 2, PI / 2) - backward) <= 1e-6


def test_eq33_inner_length_corrected_bound():
    """The proof's inner length min(3pi/2, phi+pi/2) - max(pi/2, phi-pi/2) vs brute force; the printed pi/2 fails."""
    phi = np.linspace(0, 2 * PI, 97)
    po = np.linspace(PI / 2, 3 * PI / 2, 200001)
    brute = np.array([np.mean(np.abs(po - p) <= PI / 2) * PI for p in phi])
    corrected = np.minimum(3 * PI / 2, phi + PI / 2) - np.maximum(PI / 2, phi - PI / 2)
    printed = np.minimum(PI / 2, phi + PI / 2) - np.maximum(PI / 2, phi - PI / 2)
    np.testing.assert_allclose(corrected, brute, atol=1e-4)
    np.testing.assert_allclose(corrected, np.where(phi <= PI, phi, 2 * PI - phi), atol=1e-12)
    assert np.max(np.abs(printed - brute)) > 1.0


# --- property-based tests (hypothesis, derandomized) -------------------------------------------------------

@PROPS
@given(ANGLE, st.floats(0.01, 3.0), ANGLE, st.floats(0.01, 3.0), st.floats(-4.0, 4.0))
def test_prop_gauss_product_identity(mu1, lam1, mu2, lam2, x):
    b, mu3, lam3 = G.gauss_product(mu1, lam1, mu2, lam2)
    lhs = G.gauss(x, mu1, lam1) * G.gauss(x, mu2, lam2)
    assert 0.0 <= b <= 1.0
    assert abs(lhs - b * G.gauss(x, mu3, lam3)) <= 1e-12 * max(lhs, 1e-290)


@PROPS
@given(ANGLE, LOG_KAPPA, ANGLE, LOG_KAPPA, ANGLE)
def test_prop_circ_product_identity(mu1, kap1, mu2, kap2, phi):
    ell, mu3, kap3 = G.circ_product(mu1, kap1, mu2, kap2)
    lhs = G.circ_gauss(phi, mu1, lam_of(kap1)) * G.circ_gauss(phi, mu2, lam_of(kap2))
    rhs = math.exp(ell + kap3 * (math.cos(phi - mu3) - 1))
    assert abs(lhs - rhs) <= 1e-12


@PROPS
@given(st.floats(-1e4, 1e4), st.sampled_from(DTYPES))
def test_prop_wrap_range(x, dt):
    x = dt(x)
    r = G.wrap(x)
    assert r.dtype == dt
    tol = 2 * float(np.spacing(dt(max(abs(x), PI))))
    assert -PI - tol <= float(r) <= PI + tol
    k = (float(x) - float(r)) / (2 * PI)
    assert abs(k - round(k)) <= tol


@PROPS
@given(st.floats(-8.0, 8.0), st.floats(-8.0, 8.0), st.sampled_from(DTYPES))
def test_prop_erf_diff(x0, x1, dt):
    x0, x1 = dt(x0), dt(x1)
    d = G.erf_diff(x0, x1)
    assert d.dtype == dt
    assert G.erf_diff(x1, x0) == -d                     # antisymmetry, exact
    assert G.erf_diff(-x1, -x0) == d                    # mirror symmetry, exact
    assert -2.0 <= d <= 2.0
    if x1 >= x0:
        assert d >= -5e-5
    assert abs(float(d) - float(exact_erf_diff(x0, x1))) <= 5e-5


@PROPS
@given(ANGLE, LOG_KAPPA, ANGLE, LOG_KAPPA, st.sampled_from(DTYPES))
def test_prop_circ_product_extreme_kappa(mu1, kap1, mu2, kap2, dt):
    ell, mu3, kap3 = G.circ_product(dt(mu1), dt(kap1), dt(mu2), dt(kap2))
    assert ell.dtype == dt and np.isfinite([ell, mu3, kap3]).all()
    assert ell <= 0.0
    assert 0.0 <= kap3 <= (kap1 + kap2) * (1 + 4 * np.finfo(dt).eps)
    assert -PI <= mu3 <= PI


@PROPS
@given(st.floats(0.01, 2.0), st.floats(-3.0, 3.0).map(lambda e: 10.0 ** e))
def test_prop_width_round_trip(lam, a):
    E = a * 2 * PI * sp.i0e(2 / lam ** 2)
    a_out, kappa = G.width_from_energy(a, E)
    assert abs(a_out * 2 * PI * sp.i0e(kappa) / E - 1) <= 1e-6
    assert abs(a_out / a - 1) <= 1e-3
    assert abs(lam_of(kappa) / lam - 1) <= 1e-3


# --- robustness, dtype, bad input -------------------------------------------------------------------------

@pytest.mark.parametrize("dt", DTYPES)
def test_no_nan_inf_extreme_inputs(dt):
    lam = np.geomspace(1e-3, 1e3, 61).astype(dt)[:, None]
    x = np.concatenate([np.linspace(-1e4, 1e4, 101), np.linspace(-4, 4, 101)]).astype(dt)
    kap = (2 / lam.astype(float) ** 2).astype(dt)
    with np.errstate(over="raise", invalid="raise", divide="raise"):
        outs = [G.wrap(x), G.gauss(x, dt(0.3), lam), G.circ_gauss(x, dt(0.3), lam),
                *G.gauss_product(x, lam, dt(0.1), lam[::-1]), *G.circ_product(x, kap, dt(0.1), kap[::-1]),
                G.i0e(kap), G.circ_integral(lam), G.circ_integral_kappa(kap), G.erf_as(x), G.erfc_as(x),
                G.erf_diff(x, x[::-1]), G.gauss_integral(x, x[::-1], dt(0.2), lam),
                G.linear_quadrature(np.sort(x[100:]), np.cos(x[100:]), np.zeros_like(lam[:, 0]), lam[:, 0]),
                *G.width_from_energy(lam, x * x)]
    for o in outs:
        assert o.dtype == dt and np.isfinite(o).all()


def test_bad_input_raises():
    bad = [lambda: G.gauss(0.0, 0.0, 0.0), lambda: G.circ_gauss(0.0, 0.0, -1.0),
           lambda: G.gauss_product(0.0, 1.0, 0.0, 0.0), lambda: G.circ_product(0.0, -1.0, 0.0, 1.0),
           lambda: G.i0e(-1.0), lambda: G.circ_integral(0.0), lambda: G.gauss_integral(0, 1, 0, 0),
           lambda: G.linear_quadrature([0.0], [1.0], 0.0, 1.0),
           lambda: G.linear_quadrature([0.0, 1.0], [1.0, 2.0, 3.0], 0.0, 1.0),
           lambda: G.width_from_energy(0.0, 1.0), lambda: G.width_from_energy(1.0, -1.0)]
    for call in bad:
        with pytest.raises(G.GaussianInputError):
            call()
    assert issubclass(G.GaussianInputError, ValueError)
