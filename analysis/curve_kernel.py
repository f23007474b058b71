"""One actuator's whole answer in one compiled call: failure analysis and a many-voltage curve.

The inverse (voltage → δ = λ − λ1i on the stable branch) is the inverse member of the family in
:mod:`analysis.kernel`, multiplied out so that it is a polynomial and costs one division per
Newton step:

    r(δ) = δ P(λ) − q λ⁴,   P(λ) = A λ³ + c1 (λ² + λ λ1i + λ1i²),   c1 = c0/λ1i³,   q = S1 λ2p² Φ̃².

δ P has positive coefficients in δ, so nothing cancels at small voltages. A curve is solved in
three passes over the voltages in increasing order:

1. every ``NODE_STRIDE``-th voltage (and the last) with the bracketed, proven solver
   :func:`analysis.kernel.first_root`, continuing from the previous node;
2. every voltage from a cubic Hermite guess in q between its two nodes (slopes dδ/dq = λ⁴/r′),
   then two Newton steps. This loop has no data-dependent branch, so it runs in SIMD lanes;
3. a point is accepted only when the second step's own error estimate, |r″/2r′|·step², is below
   an ulp and the root lies between its nodes' roots (δ rises with voltage); any other point —
   near an EMI peak, where δ(q) has a square-root branch — is solved again by pass 1's solver.

Equal voltages then get one root, and roots are made non-decreasing with voltage (they can
differ from it by rounding only).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .kernel import design_modes, first_root, phi_sq

NODE_STRIDE = 64
ACCEPT = 2.0 ** -52  # relative error estimate below which a Newton-polished point is accepted


@njit(cache=True, error_model="numpy", fastmath={"contract"})
def _residual(d, l1, A, c1, q):
    """(r, r′, r″) of r(δ) = δ P(λ) − q λ⁴ at λ = λ1i + δ."""
    lam = l1 + d
    lam2 = lam * lam
    P = A * lam2 * lam + c1 * (lam2 + lam * l1 + l1 * l1)
    P1 = 3.0 * A * lam2 + c1 * (2.0 * lam + l1)
    P2 = 6.0 * A * lam + 2.0 * c1
    r = d * P - q * lam2 * lam2
    r1 = P + d * P1 - 4.0 * q * lam2 * lam
    r2 = 2.0 * P1 + d * P2 - 12.0 * q * lam2
    return r, r1, r2


@njit(cache=True, error_model="numpy")
def _slope(d, l1, A, c1, q):
    """dδ/dq = λ⁴ / r′(δ) on the curve (inf where r′ = 0: its points then fail pass 3's test)."""
    lam = l1 + d
    return lam ** 4 / _residual(d, l1, A, c1, q)[1]


@njit(cache=True, error_model="numpy", fastmath={"contract"})  # vectorises: no ZeroDivisionError checks, FMA
def _polish(qs, lo_k, hi_k, qa, qb, da, db, sa, sb, l1, A, c1, ds, ok):
    """Pass 2 for sorted points lo_k..hi_k-1 between nodes (qa, da, sa) and (qb, db, sb)."""
    h = qb - qa
    inv_h = 1.0 / h if h > 0.0 else 0.0
    for k in range(lo_k, hi_k):
        q = qs[k]
        t = (q - qa) * inv_h
        t2 = t * t
        t3 = t2 * t
        g = ((2.0 * t3 - 3.0 * t2 + 1.0) * da + (t3 - 2.0 * t2 + t) * h * sa
             + (3.0 * t2 - 2.0 * t3) * db + (t3 - t2) * h * sb)
        r, r1, _ = _residual(g, l1, A, c1, q)  # Newton step 1
        d1 = g - r / r1
        r, r1, r2 = _residual(d1, l1, A, c1, q)  # step 2, with r″ for its error estimate
        step = r / r1
        d2 = d1 - step
        est = abs(0.5 * r2 / r1) * step * step
        ds[k] = d2
        ok[k] = (r1 > 0.0) & (est <= ACCEPT * d2) & (d2 >= da) & (d2 <= db)


@njit(cache=True)
def analyse_curve(S0, S1, ak, aB, l2, lf, lm, Ect, vscale, volts, out_modes, out_phi_modes, out_delta):
    """Failure analysis and the stable-branch δ at each voltage (NaN at or beyond failure).

    Fills out_modes (δ of each mode, as design_modes), out_phi_modes (Φ̃ at each mode, 0 for
    NaN modes) and out_delta; returns (λ1i, u, v, δc, failure mode index, Φ̃ at failure,
    number of points pass 3 solved again), the mode index -1 when a voltage is not finite.
    """
    l1, u, v, dc = design_modes(S0, S1, ak, aB, l2, lf, lm, Ect, out_modes)
    A = S0 + 0.5 * ak + aB
    c0 = S0 / (l2 * l2)
    c1 = c0 / (l1 * l1 * l1)
    mode, d_fail = 0, math.inf
    for j in range(out_modes.size):
        dm = out_modes[j]
        out_phi_modes[j] = math.sqrt(phi_sq(dm, l1, A, c0, S1, l2)) if dm == dm else 0.0
        if dm == dm and dm < d_fail:
            mode, d_fail = j, dm
    phi_fail = out_phi_modes[mode]
    v_fail = phi_fail * vscale if d_fail > 0.0 else 0.0

    n = volts.size
    absv = np.empty(n)
    ascending, finite = True, True
    for j in range(n):
        absv[j] = abs(volts[j])
        finite &= math.isfinite(volts[j])
    for j in range(1, n):
        if absv[j] < absv[j - 1]:
            ascending = False
            break
    if not finite:
        return l1, u, v, dc, -1, phi_fail, 0
    descending = not ascending
    for j in range(1, n):
        if absv[j] > absv[j - 1]:
            descending = False
            break
    if ascending:
        order = np.empty(0, dtype=np.int64)
        vs = absv
    else:
        order = np.arange(n - 1, -1, -1) if descending else np.argsort(absv, kind="mergesort")
        vs = absv[order]
    nv = 0  # sorted points below failure come first
    while nv < n and vs[nv] < v_fail:
        nv += 1
    ds = out_delta if ascending else np.empty(n)
    for k in range(nv, n):
        ds[k] = math.nan
    redone = 0
    if nv > 0:
        redone = _solve_sorted(vs[:nv], vscale, l1, A, c0, c1, S1, l2, d_fail, ds[:nv])
    if not ascending:
        for k in range(n):
            out_delta[order[k]] = ds[k]
    return l1, u, v, dc, mode, phi_fail, redone


@njit(cache=True)
def _solve_sorted(vs, vscale, l1, A, c0, c1, S1, l2, d_fail, ds):
    """δ at each of the increasing voltages ``vs``, all below failure (passes 1-3 above); returns
    how many points pass 3 solved again."""
    nv = vs.size
    p4s = np.empty(nv)
    qs = np.empty(nv)
    for k in range(nv):
        phi_t = vs[k] / vscale
        p4s[k] = phi_t * phi_t * (l2 * l2)
        qs[k] = S1 * p4s[k]

    # pass 1: nodes
    nn = (nv - 1) // NODE_STRIDE + 2 if nv > 1 else 1
    node_k = np.empty(nn, dtype=np.int64)
    for i in range(nn - 1):
        node_k[i] = i * NODE_STRIDE
    node_k[nn - 1] = nv - 1
    node_d = np.empty(nn)
    node_s = np.empty(nn)
    prev = 0.0
    for i in range(nn):
        p4 = p4s[node_k[i]]
        d = first_root(l1, A, c0, S1, p4, 0.0, p4 * l1 ** 4, d_fail, prev, False)
        node_d[i] = d
        node_s[i] = _slope(d, l1, A, c1, qs[node_k[i]])
        prev = d

    # pass 2: Hermite guess and two Newton steps between nodes; pass 3: fall back where unproven
    ok = np.empty(nv, dtype=np.bool_)
    redone = 0
    for i in range(nn - 1):
        a, b = node_k[i], node_k[i + 1]
        _polish(qs, a, b, qs[a], qs[b], node_d[i], node_d[i + 1], node_s[i], node_s[i + 1], l1, A, c1, ds, ok)
        ds[a] = node_d[i]
        for k in range(a + 1, b):
            if not ok[k]:
                redone += 1
                p4 = p4s[k]
                ds[k] = first_root(l1, A, c0, S1, p4, 0.0, p4 * l1 ** 4, d_fail, node_d[i], False)
    ds[nv - 1] = node_d[nn - 1]
    # one voltage, one answer; non-decreasing with voltage (neighbours can differ by rounding only)
    for k in range(1, nv):
        if ds[k] < ds[k - 1] or vs[k] == vs[k - 1]:
            ds[k] = ds[k - 1]
    return redone
