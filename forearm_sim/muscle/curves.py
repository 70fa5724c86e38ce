"""The characteristic curves of the Hill muscle: one function per physical law.

* CC force-length FL(L/Lo) (fig. 2.1),
* CC force-velocity: Hill's concentric hyperbola and the eccentric branch after
  Caldwell (1995), forward (velocity -> force) and inverse (force -> velocity)
  (figs. 2.3, 3.5),
* SECf stiffness k_f(act) (fig. 2.9),
* SECt tendon stress-strain, line fit or integrated Rack & Ross curve (figs. 2.4, 2.5).

The functions are compiled with numba (``@njit``); each compiled function keeps its
plain-Python original as ``.py_func``, the readable reference path. They take scalars in
SI units so that the compiled musculotendon step can call them without allocation.

Sign convention: ``v`` is the CC lengthening velocity dL_cc/dt (m/s); shortening is
``v < 0``. Hill's V in the thesis is the shortening velocity, V = -v.

References:
    Hill, A. V. (1938). The heat of shortening and the dynamic constants of muscle.
    Proc. R. Soc. B 126, 136-195.
    Caldwell, G. E. (1995). Tendon elasticity and relative length: effects on the Hill
    two-component muscle model. J. Appl. Biomech. 11, 1-24.
    Rack, P. M. H. & Ross, H. F. (1984). The tendon of flexor pollicis longus: its effects
    on the muscular control of force and position at the human thumb. J. Physiol. 351.
    Riek, S. (1996), PhD thesis, SFU, chapter 2 §3.2-3.5.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numba import njit

from forearm_sim import _numba_cache  # noqa: F401  (the cache locators, first)

# --- CC force-length ----------------------------------------------------------------------


@njit(cache=True)
def force_length(x, width_short, width_long):
    """Active force-length factor FL and its slope at a normalised CC length.

    Asymmetric Gaussian exp(-((x - 1)/w)^2), reconstruction 4 of
    :mod:`forearm_sim.muscle.reconstruction`: maximum 1 at x = 1, never negative.

    Args:
        x: CC length over optimal length, L_cc / Lo.
        width_short: Width of the ascending limb (x < 1), in Lo.
        width_long: Width of the descending limb (x > 1), in Lo.

    Returns:
        (FL, dFL/dx).
    """
    w = width_short if x < 1.0 else width_long
    z = (x - 1.0) / w
    f = math.exp(-z * z)
    return f, -2.0 * z / w * f


# --- CC force-velocity --------------------------------------------------------------------


@njit(cache=True)
def force_velocity(v, po_eff, a, b, saturation):
    """CC force at a CC velocity for a force potential Po_eff = act * FL * Po.

    Concentric (v < 0, shortening speed V = -v): Hill, (P + a)(V + b) = (Po_eff + a) b,
    which goes negative beyond V = b Po_eff / a (the kernel's brackets never need it to).
    Eccentric (v >= 0): the inverse of V = b (Ps - Po)(Po - P) / ((Po + a)(Ps - P)) with
    Ps = saturation * Po_eff, continuous in value and slope with Hill's branch at v = 0.

    Args:
        v: CC lengthening velocity, m/s.
        po_eff: Force potential act * FL * Po, N (>= 0).
        a: Hill's a, N.
        b: Hill's b, m/s.
        saturation: Ps / Po.

    Returns:
        (P, dP/dv, dP/dPo_eff), N, N s/m, 1.
    """
    if v < 0.0:
        q = b / (b - v)
        p = (po_eff + a) * q - a
        return p, (po_eff + a) * q * q / b, q
    # Eccentric: P = Ps - q (Ps - Po) with q = d / (c + d) in [0, 1], c = v (Po + a),
    # d = b (Ps/Po - 1) Po. Written through q so that no term over- or underflows as
    # Po_eff -> 0 (q = 1 at v = 0, q = 0 for any v > 0 at Po_eff = 0).
    r1 = saturation - 1.0
    den = v * (po_eff + a) + b * r1 * po_eff
    if den <= 0.0:  # po_eff = 0 and v = 0: the limit from the concentric side
        return 0.0, a / b, 1.0
    q = b * r1 * po_eff / den
    p = po_eff * (saturation - q * r1)
    dp_dv = (po_eff + a) * q * q / b
    dp_dpo = saturation - q * r1 - r1 * q * v * a / den
    return p, dp_dv, dp_dpo


@njit(cache=True)
def velocity_from_force(p, po_eff, a, b, saturation):
    """CC lengthening velocity at which the CC carries force ``p`` (inverse of F-V).

    Args:
        p: CC force, N (>= 0).
        po_eff: Force potential act * FL * Po, N (>= 0).
        a, b: Hill's constants, N and m/s.
        saturation: Ps / Po.

    Returns:
        v, m/s: negative (shortening) for p < Po_eff, +inf for p >= Ps.
    """
    if p <= po_eff:
        return -b * (po_eff - p) / (p + a)
    ps = saturation * po_eff
    if p >= ps:
        return math.inf
    return b * (ps - po_eff) * (p - po_eff) / ((po_eff + a) * (ps - p))


# --- SECf -----------------------------------------------------------------------------------


@njit(cache=True)
def secf_stiffness(act, k_passive, k_gain, exponent):
    """Fibre series elastic stiffness k_f = k_passive + k_gain * act**exponent, N/m (fig. 2.9)."""
    return k_passive + k_gain * act**exponent


# --- SECt tendon material -------------------------------------------------------------------


# Nodes (strain from slack, stress Pa, modulus Pa) of the integrated Rack & Ross curve:
# computed by :func:`forearm_sim.muscle.reconstruction.tendon_curve_table` (reconstructions
# 1-2 choose its constants) and stored by scripts/generate_tendon_curve.py, so that the
# laws here depend on no layer above them and importing them integrates nothing;
# ``tests/test_reconstruction.py`` checks the stored table against a fresh computation.
# Between nodes the stress is a cubic Hermite interpolant using the exact modulus at each
# node (C1, error < 1e-6 relative).
TENDON_CURVE_FILE = Path(__file__).resolve().parents[1] / "data" / "tendon_curve.npy"
_CURVE_STRAIN, _CURVE_STRESS, _CURVE_MODULUS = np.load(TENDON_CURVE_FILE)


@njit(cache=True)
def _curve_stress(eps):
    xs, ys, ms = _CURVE_STRAIN, _CURVE_STRESS, _CURVE_MODULUS
    n = xs.shape[0]
    if eps >= xs[n - 1]:
        return ys[n - 1] + ms[n - 1] * (eps - xs[n - 1]), ms[n - 1]
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xs[mid] <= eps:
            lo = mid
        else:
            hi = mid
    h = xs[hi] - xs[lo]
    t = (eps - xs[lo]) / h
    t2 = t * t
    t3 = t2 * t
    y0, y1, m0, m1 = ys[lo], ys[hi], ms[lo] * h, ms[hi] * h
    y = (
        (2 * t3 - 3 * t2 + 1) * y0
        + (t3 - 2 * t2 + t) * m0
        + (-2 * t3 + 3 * t2) * y1
        + (t3 - t2) * m1
    )
    dy = (
        (6 * t2 - 6 * t) * y0
        + (3 * t2 - 4 * t + 1) * m0
        + (-6 * t2 + 6 * t) * y1
        + (3 * t2 - 2 * t) * m1
    ) / h
    return y, dy


@njit(cache=True)
def tendon_stress(strain, model, line_modulus):
    """Tendon stress and tangent modulus at a strain from the slack length.

    Zero stress at zero or negative strain (a slack tendon carries no load).

    Args:
        strain: (L_t - L_slack) / L_slack.
        model: 0 for the line fit (σ = E ε), 1 for the integrated Rack & Ross curve.
        line_modulus: E of the line fit, Pa.

    Returns:
        (σ, dσ/dε), Pa.
    """
    if strain <= 0.0:
        return 0.0, 0.0
    if model == 0:
        return line_modulus * strain, line_modulus
    return _curve_stress(strain)


@njit(cache=True)
def tendon_strain(stress, model, line_modulus):
    """Tendon strain from slack at a stress >= 0 (inverse of :func:`tendon_stress`)."""
    if stress <= 0.0:
        return 0.0
    if model == 0:
        return stress / line_modulus
    # Newton on the monotone curve, bracketed by the node table.
    xs, ys = _CURVE_STRAIN, _CURVE_STRESS
    lo, hi = 0.0, xs[xs.shape[0] - 1]
    if stress >= ys[ys.shape[0] - 1]:
        hi = xs[xs.shape[0] - 1] + (stress - ys[ys.shape[0] - 1]) / _CURVE_MODULUS[-1] + 1e-12
    e = 0.5 * (lo + hi)
    for _ in range(100):
        s, ds = _curve_stress(e)
        r = s - stress
        if r > 0.0:
            hi = e
        else:
            lo = e
        step = r / ds if ds > 0.0 else 0.0
        e_new = e - step
        if not (lo < e_new < hi):
            e_new = 0.5 * (lo + hi)
        if abs(e_new - e) < 1e-15:
            return e_new
        e = e_new
    return e
