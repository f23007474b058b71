"""The compiled core of the model: one scalar root finder, looped over designs or voltages.

Every equation the model solves after the initial deformation belongs to one family, written in
the increment δ = λ − λ1i so that nothing cancels near λ1i (docs/model.md):

    r(δ) = λ³ δ F(λ) − S1 [p4 (λ⁴ − λ1i⁴) + p2 (λ² − λ1i²)] − S1 m,   λ = λ1i + δ,

with F(λ) = f(λ)/δ = A + c0 (λ² + λλ1i + λ1i²)/(λ³ λ1i³) a sum of positive terms and m the
criterion's margin at 0 V (m ≤ 0: already met at 0 V). The members:

    inverse at voltage Φ̃:  p4 = Φ̃² λ2p², p2 = 0,     m = p4 λ1i⁴
    EB (eq. 27):           p4 = 0,       p2 = Ẽc²,    m = Ẽc² λ1i²
    LT1 (eq. 28):          p4 = 1,       p2 = 0,      m = λ1i⁴ − λ2p⁻²
    LT2 (eq. 29):          p4 = 0,       p2 = λ2p²,   m = λ1i² λ2p² − λ2p⁻²

Each has exactly one positive root (Descartes' rule on its quartic), so a sign change on
[0, δc] is proof of the root and a bracketed Newton iteration finds it: Newton steps that stay in
the bracket, bisection otherwise (geometric when the bracket spans decades, so tiny roots keep
their relative accuracy).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

REL_TOL = 1e-15  # a few ulps: below this, residual rounding makes the step noise
MAX_ITER = 200


@njit(cache=True)
def initial_stretch(S0: float, ak: float, lam2p: float, lf: float) -> tuple[float, float, float]:
    """(λ1i, u = λ1i − λ0, v = λf − λ1i) of eq. 16, u and v without cancellation.

    h(λ) = S0 (λ − λ0⁴ λ⁻³) + αk (λ − λf) is increasing with its root between λ0 = λ2p^-1/2 and
    λf; dropping the λ⁻³ term gives a lower bound αk λf/(S0 + αk) to start from.
    """
    l0 = lam2p ** -0.5
    l04 = 1.0 / (lam2p * lam2p)
    lo, hi = min(l0, lf), max(l0, lf)
    x = max(lo, ak * lf / (S0 + ak))
    for _ in range(MAX_ITER):
        q = l04 / (x * x * x)
        r = S0 * (x - q) + ak * (x - lf)
        if r < 0:
            lo = x
        else:
            hi = x
        xn = x - r / (S0 * (1.0 + 3.0 * q / x) + ak)
        if not (lo <= xn <= hi):
            xn = 0.5 * (lo + hi)
        if abs(xn - x) <= REL_TOL * abs(xn) or hi - lo <= REL_TOL * hi:
            x = xn
            break
        x = xn
    # S0 P u = αk v and u + v = λf − λ0, with P = (λ + λ0)(λ² + λ0²)/λ³
    P = (x + l0) * (x * x + l0 * l0) / (x * x * x)
    delta = lf - l0
    u = delta * ak / (S0 * P + ak)
    v = delta * S0 * P / (S0 * P + ak)
    return x, u, v


@njit(cache=True)
def residual(d: float, l1: float, A: float, c0: float, S1: float, p4: float, p2: float,
             m: float) -> tuple[float, float]:
    """(r, dr/dδ) of the family above."""
    lam = l1 + d
    lam2 = lam * lam
    lam3 = lam2 * lam
    F = A + c0 * (lam2 + lam * l1 + l1 * l1) / (lam3 * l1 * l1 * l1)
    f = d * F
    fp = A + 3.0 * c0 / (lam2 * lam2)
    s = lam + l1
    r = lam3 * f - S1 * (p4 * d * s * (lam2 + l1 * l1) + p2 * d * s) - S1 * m
    dr = 3.0 * lam2 * f + lam3 * fp - S1 * (4.0 * p4 * lam3 + 2.0 * p2 * lam)
    return r, dr


@njit(cache=True)
def first_root(l1: float, A: float, c0: float, S1: float, p4: float, p2: float, m: float,
               dc: float, start: float = 0.0, check_top: bool = True) -> float:
    """δ at which r first reaches 0 in [0, dc]: 0 if met at 0 V (m <= 0), NaN if not by dc.

    ``start`` is a point known to lie at or below the root (a continuation hint), else 0; where
    r(start) >= 0 the root can only be ``start`` itself within rounding, and start is returned, so
    that roots found by continuation never decrease. ``check_top=False`` skips the proof that a
    root exists below dc, for callers that know it.
    """
    if m <= 0.0:
        return 0.0
    if dc <= 0.0:
        return math.nan
    if check_top and residual(dc, l1, A, c0, S1, p4, p2, m)[0] < 0.0:
        return math.nan
    lo, hi = 0.0, dc
    x = start if 0.0 < start < dc else 0.0
    for it in range(MAX_ITER):
        r, dr = residual(x, l1, A, c0, S1, p4, p2, m)
        if r < 0.0:
            lo = x
        elif it == 0 and x > 0.0:
            return x
        else:
            hi = x
        xn = x - r / dr
        if not (lo <= xn <= hi):  # also catches NaN
            xn = math.sqrt(lo * hi) if (lo > 0.0 and hi > 1e3 * lo) else 0.5 * (lo + hi)
        if abs(xn - x) <= REL_TOL * abs(xn) or hi - lo <= REL_TOL * hi:
            return xn
        x = xn
    return x


@njit(cache=True)
def design_modes(S0, S1, ak, aB, l2, lf, lm, Ect, out_modes):
    """One design: returns (λ1i, u, v, δc) and fills out_modes with δ of EMI, EB, LT1, LT2, STRETCH
    (0: met at 0 V; NaN: not met before the stretch limit)."""
    l1, u, v = initial_stretch(S0, ak, l2, lf)
    dc = min(lm - l1, v)
    l0 = l2 ** -0.5
    A = S0 + 0.5 * ak + aB
    c0 = S0 / (l2 * l2)
    # EMI (eq. 26): f′λ − f = 4 c0 λ⁻³ − b, met from λ = (4 c0 / b)^(1/3) on when b > 0
    b = 0.5 * ak * (l1 - 2.0 * lf) - aB * l1
    emi = math.nan
    if b > 0.0:
        lam_emi = (4.0 * c0 / b) ** (1.0 / 3.0)
        emi = 0.0 if lam_emi <= l1 else lam_emi - l1
        if emi > max(dc, 0.0):
            emi = math.nan
    m1 = u * (l1 + l0) * (l1 * l1 + l0 * l0)  # λ1i⁴ − λ2p⁻²
    s = math.expm1(1.5 * math.log1p(l2 - 1.0)) + u * l2 * l2  # λ1i λ2p² − 1
    m2 = s * (l1 * l2 * l2 + 1.0) / (l2 * l2)  # (λ1i² λ2p⁴ − 1)/λ2p²
    E2 = Ect * Ect
    out_modes[0] = emi
    out_modes[1] = first_root(l1, A, c0, S1, 0.0, E2, E2 * l1 * l1, dc)
    out_modes[2] = first_root(l1, A, c0, S1, 1.0, 0.0, m1, dc)
    out_modes[3] = first_root(l1, A, c0, S1, 0.0, l2 * l2, m2, dc)
    out_modes[4] = 0.0 if dc <= 0.0 else dc
    return l1, u, v, dc


@njit(cache=True)
def solve_designs(S0, S1, ak, aB, lam2p, lf, lm, Ect, out_lam, out_modes):
    """Per design i: out_lam[i] = (λ1i, u, v, δc); out_modes[i] as in :func:`design_modes`."""
    for i in range(S0.size):
        l1, u, v, dc = design_modes(S0[i], S1[i], ak[i], aB[i], lam2p[i], lf[i], lm[i], Ect[i], out_modes[i])
        out_lam[i, 0], out_lam[i, 1], out_lam[i, 2], out_lam[i, 3] = l1, u, v, dc


@njit(cache=True)
def phi_sq(d, l1, A, c0, S1, lam2p):
    """Φ̃² = δ F(λ) / (λ λ2p² S1) at λ = λ1i + δ on the equilibrium curve."""
    lam = l1 + d
    F = A + c0 * (lam * lam + lam * l1 + l1 * l1) / (lam ** 3 * l1 ** 3)
    return d * F / (lam * lam2p * lam2p * S1)


@njit(cache=True)
def phi_tilde_sq(d, l1, A, c0, S1, lam2p):
    """:func:`phi_sq` over arrays of equal length (one entry per design)."""
    out = np.empty(d.size)
    for j in range(d.size):
        out[j] = phi_sq(d[j], l1[j], A[j], c0[j], S1[j], lam2p[j])
    return out
