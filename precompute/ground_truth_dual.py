"""Float64 brute-force references of the dual-scattering terms (docs/algorithm.md §7), by quadrature of their
definitions over the exact Marschner model: no circular-Gaussian lobes, no tables, no closed forms.

- Attenuations (§7.1): (1/pi) int |phi| N_t dphi and its complement, as h-integrals of ``marschner``.
- Global term (§7.4): N^G_t = (1/pi) int_{-pi/2}^{pi/2} N_t(phi - phi') dphi' against the exact SRBF, the
  box done by Gauss-Legendre in phi', the lobe by the h-integral, theta_i by composite Gauss-Legendre.
- Local terms (§7.5): the theta_i integral of the backscatter lobe against the exact SRBF, the SRBF's
  azimuth by the periodic trapezoid.
The Eq. 29 algebra itself (A_b, Delta_b, sigma_b from the attenuations) is a definition, shared with
``dual_scattering``; its series form is checked separately by the tests.
"""
from __future__ import annotations

import math

import numpy as np

from . import dual_scattering as ds
from . import marschner
from .ground_truth import composite_gauss_legendre, periodic_trapezoid, srbf_phi, srbf_theta
from .gaussians import legendre_rule
from .params import LOBES

N_H = 384                 # h-integral nodes (converged to 1e-7 relative against 1024, see the tests)
N_BOX = 48                # Gauss-Legendre nodes of the forward box in phi'
N_PHI = 2048              # periodic trapezoid nodes of the SRBF azimuth
THETA_PANELS = 16         # theta_i panels on [-pi/2, pi/2] (plus splits at the SRBF), 8 nodes each


def attenuation_reference(lobe, prm, theta):
    """§7.1 (a_f,t, a_b,t), each (3,), at theta_d = theta by the h-integral of the exact N_t."""
    p = marschner.MODES[lobe]
    theta = np.asarray(theta, dtype=np.float64)
    a_f = marschner.azimuthal_integral(p, theta, lambda phi: np.abs(phi) / math.pi, prm, n_h=N_H)
    a_b = marschner.azimuthal_integral(p, theta, lambda phi: 1.0 - np.abs(phi) / math.pi, prm, n_h=N_H)
    return a_f, a_b


def averages_reference(prm, theta):
    """§7.2 from the reference attenuations."""
    return ds.dual_averages({t: attenuation_reference(t, prm, theta) for t in LOBES}, prm)


def theta_nodes(theta_j, lam):
    """Composite Gauss-Legendre on [-pi/2, pi/2], split at the SRBF's centre and +-1, 2, 4 widths."""
    splits = theta_j + lam * np.array([-4.0, -2.0, -1.0, 0.0, 1.0, 2.0, 4.0])
    b = np.unique(np.clip(np.concatenate([np.linspace(-0.5 * math.pi, 0.5 * math.pi, THETA_PANELS + 1), splits]),
                          -0.5 * math.pi, 0.5 * math.pi))
    return composite_gauss_legendre(b, 8)


def _outer(x, theta_o, theta_j, lam):
    """cos^2 theta_i / cos^2 theta_d times the SRBF's latitude factor, at the nodes x."""
    theta_d = 0.5 * (theta_o - x)
    return theta_d, marschner.cosine_ratio(x, theta_d) * srbf_theta(x, theta_j, lam)


def global_reference(prm, theta_o, phi_o, theta_j, phi_j, lam, sigma_f2):
    """§7.4 G_j (3,) for one unit SRBF and forward spread sigma_f^2 (3,)."""
    x, w = theta_nodes(theta_j, lam)
    theta_d, outer = _outer(x, theta_o, theta_j, lam)
    cc = np.cos(x) * math.cos(theta_j) / (lam * lam)
    t, wt = legendre_rule(N_BOX)
    box, wbox = 0.5 * math.pi * t, 0.5 * math.pi * wt / math.pi      # (1/pi) int_{-pi/2}^{pi/2} dphi'

    def f(psi):                        # (1/pi) int G_phi(phi_o - psi - phi') dphi', psi (K, n)
        return np.einsum("knm,m->kn", srbf_phi(phi_o - psi[..., None] - box, phi_j, cc[:, None, None]), wbox)
    total = np.zeros(3)
    for lobe in LOBES:
        alpha, beta = prm.lobe(lobe)
        inner = marschner.azimuthal_integral(marschner.MODES[lobe], theta_d, f, prm, n_h=N_H)
        m = marschner.longitudinal(0.5 * (x[:, None] + theta_o), alpha, np.sqrt(beta * beta + np.asarray(sigma_f2)))
        total += np.einsum("k,kc,kc->c", w * outer, m, inner)
    return prm.s_M * total


def backscatter_reference(avg, theta_o, theta_j, lam, spread2):
    """§7.5 B_j (3,): int 2 A_b g_n(theta_h - Delta_b; sqrt(sigma_b^2 + spread^2))/(pi cos^2 theta_d) G cos^2 theta_i."""
    x, w = theta_nodes(theta_j, lam)
    _, outer = _outer(x, theta_o, theta_j, lam)
    phi, wphi = periodic_trapezoid(0.0, N_PHI)
    azimuth = srbf_phi(phi[None, :], 0.0, (np.cos(x) * math.cos(theta_j) / (lam * lam))[:, None]) @ wphi
    width = np.sqrt(np.square(avg.sigma_b) + np.asarray(spread2))
    m = marschner.longitudinal(0.5 * (x[:, None] + theta_o), avg.Delta_b, width)
    return 2.0 * avg.A_b / math.pi * np.einsum("k,kc->c", w * outer * azimuth, m)
