"""Tier 3: each layer's own longitudinal stretch while bending (the paper's eq. 7), compiled.

The paper takes λ1(n) = λ1 for every layer "for approximation when n is less than 20". Exactly, on
a constant-curvature bend the layer n sits n·t (t = d0/(λ1p λ2p)) farther from the axis than the
innermost one, so on the active (convex) half λn = λ + κ n (c/2) δ and on the inactive (concave)
half λ'n = λ1i − κ n (c/2) δ, with δ = λ − λ1i, c = d0/(r λ1p λ2p) and κ = 1 (docs/model.md). The
generalised force and the electrical load become weighted sums over the layers,

    f(δ) = Σ_{n=0}^{N+1} (1+nc) [(1 + κnc/2) Gg(λn) − (κnc/2) Gg(λ'n)] + (αk/2)(λ + λ1i − 2λf) + αB δ
    E(δ) = Σ_{n=1}^{N} (1+nc)(1 + κnc/2) λn,        Φ̃² = f/(λ2p² E),

so that f(0) is the paper's (the rest state is its equilibrium), and κ = 0 is exactly the paper's
uniform model (tier 1, or tier 2 with a Gent film). Breakdown is met first in the outermost active
layer; loss of tension in any active layer (with its field) or inactive concave layer (without);
the stretch limit and Gent's lock-up in the outermost layer of the active half.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .gent import _G, _g
from .roots import BISECTIONS, SCAN, converged, midpoint, scan_point

@njit(cache=True, error_model="numpy")
def _gg_diff(d, l1, l2, Jm, G1):
    """G g(λ) − G g(λ1i) at λ = λ1i + d, without cancellation as d → 0 (the identities of analysis.gent);
    G1 = G(λ1i), the same for every layer."""
    lam = l1 + d
    G = _G(lam, l2, Jm)
    il2 = 1.0 / (l2 * l2)
    dJ = (lam + l1) * (1.0 - il2 / (lam * lam * l1 * l1))
    dg = 1.0 + il2 * (lam * lam + lam * l1 + l1 * l1) / (lam ** 3 * l1 ** 3)
    return d * (G * G1 * dJ * _g(lam, l2) / Jm + G1 * dg)


@njit(cache=True, error_model="numpy")
def _gg_prime(lam, l2, Jm):
    """d(G g)/dλ."""
    G = _G(lam, l2, Jm)
    dJ = 2.0 * lam - 2.0 / (lam ** 3 * l2 * l2)
    return G * G / Jm * dJ * _g(lam, l2) + G * (1.0 + 3.0 / (l2 * l2 * lam ** 4))


@njit(cache=True, error_model="numpy")
def force(d, l1, N, c, kappa, ak, aB, l2, Jm):
    """(f(δ), E(δ), df/dδ, dE/dδ): f with its rest value, 0, subtracted term by term."""
    f = (0.5 * ak + aB) * d
    df = 0.5 * ak + aB
    E = 0.0
    dE = 0.0
    if Jm >= 1e299:  # neo-Hookean: G = Jm/(Jm − J) is 1 to the last bit, so its terms are left out
        il2 = 1.0 / (l2 * l2)
        l13 = l1 * l1 * l1
        for n in range(N + 2):
            w = 1.0 + n * c
            s = kappa * n * 0.5 * c
            a1 = 1.0 + s
            la = l1 + a1 * d  # the active half's layer n; lb the concave half's
            lb = l1 - s * d
            # (1+s) [g(λn) − g1] − s [g(λ'n) − g1], each difference d·(its divided difference of g)
            ga = 1.0 + il2 * (la * la + la * l1 + l1 * l1) / (la * la * la * l13)
            gb = 1.0 + il2 * (lb * lb + lb * l1 + l1 * l1) / (lb * lb * lb * l13)
            f += w * d * (a1 * a1 * ga + s * s * gb)
            df += w * (a1 * a1 * (1.0 + 3.0 * il2 / (la * la * la * la))
                       + (s * s * (1.0 + 3.0 * il2 / (lb * lb * lb * lb)) if s > 0 else 0.0))
            if 1 <= n <= N:
                E += w * a1 * la
                dE += w * a1 * a1
        return f, E, df, dE
    G1 = _G(l1, l2, Jm)
    for n in range(N + 2):
        w = 1.0 + n * c
        s = kappa * n * 0.5 * c
        la = l1 + (1.0 + s) * d
        # (1+s) Gg(λn) − s Gg(λ'n) − Gg(λ1i) = (1+s)[Gg(λn) − Gg1] − s[Gg(λ'n) − Gg1]
        f += w * ((1.0 + s) * _gg_diff((1.0 + s) * d, l1, l2, Jm, G1) - s * _gg_diff(-s * d, l1, l2, Jm, G1))
        df += w * ((1.0 + s) ** 2 * _gg_prime(la, l2, Jm) + (s * s * _gg_prime(l1 - s * d, l2, Jm) if s > 0 else 0.0))
        if 1 <= n <= N:
            E += w * (1.0 + s) * la
            dE += w * (1.0 + s) ** 2
    return f, E, df, dE


@njit(cache=True, error_model="numpy")
def margin(kind, d, l1, u, N, c, kappa, S1, ak, aB, l2, Jm, Ect):
    """< 0 before the criterion is met. 0 EMI, 1 EB, 2 LT1, 3 LT2 (u = λ1i − λ2p^-1/2)."""
    f, E, df, dE = force(d, l1, N, c, kappa, ak, aB, l2, Jm)
    return _criterion(kind, d, l1, u, N, c, kappa, l2, Jm, Ect, f, E, df, dE)


@njit(cache=True, error_model="numpy")
def _criterion(kind, d, l1, u, N, c, kappa, l2, Jm, Ect, f, E, df, dE):
    """margin() given the force at δ (the scan evaluates it once for every criterion)."""
    phi2 = f / (l2 * l2 * E)
    if kind == 0:
        return f * dE - df * E  # Φ̃² = f/(λ2p² E) stops rising
    sN = kappa * N * 0.5 * c
    if kind == 1:
        lam_out = l1 + d + sN * d
        return phi2 * lam_out * lam_out * l2 * l2 - Ect * Ect
    worst = -math.inf
    l0 = l2 ** -0.5
    s2 = math.expm1(1.5 * math.log1p(l2 - 1.0)) + u * l2 * l2  # λ1i λ2p² − 1, without cancellation
    for n in range(0, N + 2):
        s = kappa * n * 0.5 * c
        la = l1 + d + s * d
        G = _G(la, l2, Jm)
        field = phi2 * la * la * l2 * l2 if 1 <= n <= N else 0.0
        if kind == 2:
            # active half: μG(λ² − λ⁻²λ2p⁻²) ≤ εE²; concave half (no field): λ' ≤ λ0
            m_a = field - G * (u + (1.0 + s) * d) * (la + l0) * (la * la + l0 * l0) / (la * la)
            m_i = -(u - s * d)
        else:
            # μG(λ2p² − λ⁻²λ2p⁻²) ≤ εE², with λ²λ2p⁴ − 1 = (λλ2p² − 1)(λλ2p² + 1)
            m_a = field - G * (s2 + (1.0 + s) * d * l2 * l2) * (la * l2 * l2 + 1.0) / (la * la * l2 * l2)
            m_i = -(s2 - s * d * l2 * l2)
        worst = max(worst, m_a, m_i if n > 0 else -math.inf)
    return worst


@njit(cache=True, error_model="numpy")
def first_roots(l1, u, N, c, kappa, S1, ak, aB, l2, Jm, Ect, dc, out):
    """out[k]: δ at which criterion k (0 EMI, 1 EB, 2 LT1, 3 LT2) is first met in (0, dc]: 0 if met
    at 0 V, NaN if not by dc. One scan for all four (the force once a scan point, the costly part
    with many layers), then bisection of each bracket (analysis.roots)."""
    found = np.zeros(4, dtype=np.bool_)
    lo = np.zeros(4)
    hi = np.zeros(4)
    for k in range(4):
        out[k] = math.nan
        if k != 0 and margin(k, 0.0, l1, u, N, c, kappa, S1, ak, aB, l2, Jm, Ect) >= 0.0:
            out[k] = 0.0
            found[k] = True
    if dc > 0.0:
        prev = 0.0
        for j in range(1, SCAN + 1):
            if found.all():
                break
            x = scan_point(j, dc)
            if x > prev:
                f, E, df, dE = force(x, l1, N, c, kappa, ak, aB, l2, Jm)
                for k in range(4):
                    if not found[k] and _criterion(k, x, l1, u, N, c, kappa, l2, Jm, Ect, f, E, df, dE) >= 0.0:
                        found[k] = True
                        lo[k], hi[k] = prev, x
                        out[k] = -1.0  # bracketed: bisected below
            prev = max(prev, x)
    for k in range(4):
        if out[k] == -1.0:
            a, b = lo[k], hi[k]
            for _ in range(BISECTIONS):
                mid = midpoint(a, b)
                if margin(k, mid, l1, u, N, c, kappa, S1, ak, aB, l2, Jm, Ect) < 0.0:
                    a = mid
                else:
                    b = mid
                if converged(a, b):
                    break
            out[k] = b


@njit(cache=True, error_model="numpy")
def solve(l1, u, v, N, c, kappa, S1, ak, aB, l2, lf, lm, Jm, Ect, vscale, volts, out_modes, out_delta):
    """Failure analysis (EMI, EB, LT1, LT2, STRETCH) and δ at each |voltage|; returns δc."""
    sN1 = kappa * (N + 1) * 0.5 * c  # the outermost layer of the active half: λ_{N+1} = λ1i + (1 + s)δ
    lock = math.inf
    if math.isfinite(Jm) and Jm < 1e299:
        B = Jm + 3.0 - l2 * l2
        lock = math.sqrt(0.5 * (B + math.sqrt(max(B * B - 4.0 / (l2 * l2), 0.0))))
    dc = min(v, (min(lm, lock) - l1) / (1.0 + sN1))
    first_roots(l1, u, N, c, kappa, S1, ak, aB, l2, Jm, Ect, dc, out_modes)
    out_modes[4] = dc if dc > 0.0 else 0.0
    d_fail = math.inf
    for k in range(5):
        if out_modes[k] == out_modes[k] and out_modes[k] < d_fail:
            d_fail = out_modes[k]
    f, E, _, _ = force(d_fail, l1, N, c, kappa, ak, aB, l2, Jm)
    phi2_fail = f / (l2 * l2 * E) if d_fail > 0.0 else 0.0
    order = np.argsort(np.abs(volts), kind="mergesort")
    d, slope, q_prev = 0.0, 0.0, 0.0
    for idx in order:
        phi = abs(volts[idx]) / vscale
        q = phi * phi * l2 * l2
        if not phi * phi < phi2_fail:
            out_delta[idx] = math.nan
            continue
        if q == 0.0:
            out_delta[idx] = 0.0
            continue
        lo, hi = d, d_fail
        x = d + slope * (q - q_prev)  # first-order predictor from the previous root (0 V: the slope at rest)
        if d == 0.0:
            _, E0, df0, _ = force(0.0, l1, N, c, kappa, ak, aB, l2, Jm)
            x = q * E0 / df0
        if not (lo <= x < hi):
            x = 0.5 * (lo + hi)
        dr = 1.0
        E = 1.0
        s_prev = math.inf  # the last Newton step (inf: none yet, or a bisection)
        for _ in range(200):
            f, E, df, dE = force(x, l1, N, c, kappa, ak, aB, l2, Jm)
            r = f - q * E
            if r == 0.0:
                break
            if r < 0.0:
                lo = x
            else:
                hi = x
            dr = df - q * dE
            newton = dr > 0
            xn = x - r / dr if newton else 0.5 * (lo + hi)
            if not (lo <= xn <= hi):
                newton = False
                xn = math.sqrt(lo * hi) if (lo > 0.0 and hi > 1e3 * lo) else 0.5 * (lo + hi)
            step = abs(xn - x)
            if step <= 4.5e-16 * abs(xn) or hi - lo <= 4.5e-16 * hi:
                x = xn
                break
            # two Newton steps in a row show the quadratic rate, e_k+1 ~ s_k^3 / s_k-1^2: when that is
            # below an ulp, this step lands on the root and the evaluation that would confirm it is saved
            if newton and s_prev < math.inf and step * step * step <= 1e-17 * abs(xn) * s_prev * s_prev:
                x = xn
                break
            s_prev = step if newton else math.inf
            x = xn
        out_delta[idx] = x
        slope = E / dr if dr > 0 else 0.0  # dδ/dq = E / r′
        d, q_prev = x, q
    return dc


# ---- tier 3 with tier 4: one Maxwell branch state per layer and half (analysis.dynamics) ----
@njit(cache=True, error_model="numpy")
def slot(j, d, l1, N, c, kappa):
    """(λ, weight 1 + nc, dλ/dδ) of branch slot j: j = 0..N+1 the active half's layer n = j, j = N+2..2N+2
    the concave half's layer n = j − N − 1 (its layer 0 never moves: no slot). 2N + 3 slots."""
    if j < N + 2:
        s = kappa * j * 0.5 * c
        return l1 + (1.0 + s) * d, 1.0 + j * c, 1.0 + s
    n = j - N - 1
    s = kappa * n * 0.5 * c
    return l1 - s * d, 1.0 + n * c, -s


@njit(cache=True, error_model="numpy")
def branch_force(d, xis, betas, l1, N, c, kappa):
    """Σ over branches k and slots j of w_j λ'_j β_k (λe − λe⁻³)/ξ (λe = λ_j/ξ), and its δ-derivative:
    the uniform model's S0 β (λe − λe⁻³)/ξ when κ = 0 (every active slot at λ, the concave ones still)."""
    L = 2 * N + 3
    F = 0.0
    dF = 0.0
    for k in range(betas.size):
        for j in range(L):
            lam, w, dl = slot(j, d, l1, N, c, kappa)
            if dl == 0.0:
                continue
            xi = xis[k * L + j]
            le = lam / xi
            F += w * dl * betas[k] * (le - 1.0 / (le * le * le)) / xi
            dF += w * dl * dl * betas[k] * (1.0 + 3.0 / (le * le * le * le)) / (xi * xi)
    return F, dF
