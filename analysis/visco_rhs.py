"""Tier 4's equations, compiled: the drive, the right-hand side (analysis.dynamics states them) and, for the
stiff integrator (analysis.rodas), its Jacobian and the linear solve with it in O(n).

The Jacobian of the inertial system y = (δ, δ̇, ξ...) is an arrowhead: δ̇ moves δ; the force on δ depends
on δ and every ξ; each ξ's flow on δ and on itself alone. So (αI − J) k = r is solved by eliminating the
ξ (each a division) and δ̇, leaving one equation in δ: n operations, no matrix.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .gent import f_over_delta, f_prime
from .layers import branch_force, force as layer_force, force_fE, slot

# ---- drive: piecewise-linear table, or 0 → Vpp sinusoid V = (Vpp/2)(1 − cos 2πft) ----
@njit(cache=True, error_model="numpy")
def _volts(t, kind, tk, vk, vpp, freq):
    if kind == 1:
        return 0.5 * vpp * (1.0 - math.cos(2.0 * math.pi * freq * t))
    n = tk.size
    if t <= tk[0]:
        return vk[0]
    if t >= tk[n - 1]:
        return vk[n - 1]
    j = np.searchsorted(tk, t) - 1
    w = (t - tk[j]) / (tk[j + 1] - tk[j])
    return vk[j] + w * (vk[j + 1] - vk[j])


@njit(cache=True, error_model="numpy")
def _force(d, xis, q, p, betas):
    """f(λ) + Σ h_k(λ, ξ_k) − qλ (dimensionless) and its λ-derivative; per layer (p[12] = 1) the
    layers' f and electrical load with one branch state per layer and half (analysis.layers)."""
    l1, S0, ak, aB, l2, Jm = p[0], p[1], p[2], p[3], p[4], p[5]
    if p[12] > 0.0:
        N, c, kappa = int(p[13]), p[14], p[15]
        f, E, df, dE = layer_force(d, l1, N, c, kappa, ak, aB, l2, Jm)
        qe = q / p[8]  # q carries S1; the layers' load is Φ̃² λ2p² E(δ), E = S1 λ when κ = 0
        Fb, dFb = branch_force(d, xis, betas, l1, N, c, kappa)
        return f - qe * E + Fb, df - qe * dE + dFb
    lam = l1 + d
    F = d * f_over_delta(d, l1, S0, ak, aB, l2, Jm) - q * lam
    dF = f_prime(lam, S0, ak, aB, l2, Jm) - q
    for k in range(betas.size):
        xi = xis[k]
        le = lam / xi
        F += S0 * betas[k] * (le - 1.0 / (le * le * le)) / xi
        dF += S0 * betas[k] * (1.0 + 3.0 / (le * le * le * le)) / (xi * xi)
    return F, dF


@njit(cache=True, error_model="numpy")
def _massless_delta(xis, q, p, betas, guess):
    """λ − λ1i from the force balance at fixed ξ (bracketed Newton from ``guess``)."""
    lo, hi = -0.5 * p[0], p[9]
    x = min(max(guess, lo), hi)
    for _ in range(100):
        F, dF = _force(x, xis, q, p, betas)
        if F < 0.0:
            lo = x
        else:
            hi = x
        xn = x - F / dF if dF > 0 else 0.5 * (lo + hi)
        if not (lo <= xn <= hi):
            xn = 0.5 * (lo + hi)
        if abs(xn - x) <= 1e-15 * max(abs(xn), 1e-300) or hi - lo <= 1e-15 * max(abs(hi), 1e-300):
            return xn
        x = xn
    return x


@njit(cache=True, error_model="numpy")
def _rhs(t, y, out, p, betas, taus, kind, tk, vk, vpp, freq):
    """With inertia y = (δ, δ̇, ξ...); massless y = (ξ..., δ), δ carried (solved), not integrated. The ξ
    are one per branch (uniform), or per branch and layer slot, branch-major (per layer)."""
    V = _volts(t, kind, tk, vk, vpp, freq)
    q = (V / p[7]) ** 2 * p[4] * p[4] * p[8]
    K = betas.size
    if p[11] > 0.0 and p[12] > 0.0 and K > 0:
        _rhs_layers(y, out, q, p, betas, taus)
        return
    if p[11] > 0.0:
        nx = y.size - 2
        d = y[0]
        xis = y[2:]
        F, _ = _force(d, xis, q, p, betas)
        out[0] = y[1]
        out[1] = -p[10] * F  # C / M_λ
        off = 2
    else:
        nx = y.size - 1
        xis = y[0:nx]
        d = _massless_delta(xis, q, p, betas, y[nx])
        y[nx] = d
        out[nx] = 0.0
        off = 0
    lam = p[0] + d
    L = nx // K if K else 0
    for i in range(nx):
        if p[12] > 0.0:
            lam, _, _ = slot(i % L, d, p[0], int(p[13]), p[14], p[15])
        le = lam / y[off + i]
        out[off + i] = y[off + i] * (le * le - 1.0 / (le * le)) / (4.0 * taus[i // L])


@njit(cache=True, error_model="numpy")
def _rhs_layers(y, out, q, p, betas, taus):
    """_rhs with inertia, per layer: the branches' force on δ and their flow in one pass over the slots,
    with λ⁴ − ξ⁴ = (λ − ξ)(λ + ξ)(λ² + ξ²) shared (two divisions a slot and branch instead of eight):
    w λ' β (λe − λe⁻³)/ξ = w λ' β (λ⁴ − ξ⁴)/(λ³ξ²) and ξ(λe² − λe⁻²)/(4τ) = (λ⁴ − ξ⁴)/(4τ λ²ξ)."""
    l1, ak, aB, l2, Jm = p[0], p[2], p[3], p[4], p[5]
    N, c, kappa = int(p[13]), p[14], p[15]
    d = y[0]
    f, E = force_fE(d, l1, N, c, kappa, ak, aB, l2, Jm)
    K = betas.size
    L = (y.size - 2) // K
    Fb = 0.0
    for j in range(L):
        lam, w, dl = slot(j, d, l1, N, c, kappa)
        ia = 1.0 / lam
        ia2 = ia * ia
        for k in range(K):
            i = 2 + k * L + j
            b = y[i]
            ib = 1.0 / b
            m = (lam - b) * (lam + b) * (lam * lam + b * b)
            Fb += w * dl * betas[k] * m * ia2 * ia * ib * ib
            out[i] = 0.25 * m * ia2 * ib / taus[k]
    out[0] = y[1]
    out[1] = -p[10] * (f - q / p[8] * E + Fb)


@njit(cache=True, error_model="numpy", inline="always")
def clip_step(t, h, t_end, kind, tk, vk, kn):
    """The step from t clipped to the end and, for a table drive, to its next kink (no step crosses one:
    a kink would stall a high-order step). Returns (h, the time the step lands on exactly or NaN, kn: the
    next kink's index, advanced past t)."""
    snap = math.nan  # the end or the kink a clipped step lands on: t is set to it exactly, not t + h
    if t + h >= t_end:
        h, snap = t_end - t, t_end
    if kind == 0:
        while kn < tk.size and (tk[kn] <= t or not _kink(tk, vk, kn)):
            kn += 1
        if kn < tk.size and t + h >= tk[kn]:
            h, snap = tk[kn] - t, tk[kn]
    return h, snap, kn


@njit(cache=True, error_model="numpy", inline="always")
def _kink(tk, vk, i):
    """Whether the piecewise-linear drive's slope changes at knot i (collinear knots are not kinks)."""
    n = tk.size
    s0 = 0.0 if i == 0 else (vk[i] - vk[i - 1]) / (tk[i] - tk[i - 1])
    s1 = 0.0 if i == n - 1 else (vk[i + 1] - vk[i]) / (tk[i + 1] - tk[i])
    return abs(s1 - s0) > 1e-9 * max(abs(s0), abs(s1))



@njit(cache=True, error_model="numpy")
def volts_at(ts, kind, tk, vk, vpp, freq):
    """The drive (V) at each of ``ts``: one compiled loop, not a call from Python per time."""
    out = np.empty(ts.size)
    for i in range(ts.size):
        out[i] = _volts(ts[i], kind, tk, vk, vpp, freq)
    return out


@njit(cache=True, error_model="numpy")
def dvolts(t, kind, tk, vk, vpp, freq, right):
    """dV/dt at t; for a table the slope of the segment after t (``right``) or before it."""
    if kind == 1:
        w = 2.0 * math.pi * freq
        return 0.5 * vpp * w * math.sin(w * t)
    n = tk.size
    if n < 2:
        return 0.0
    j = (np.searchsorted(tk, t, side="right") if right else np.searchsorted(tk, t, side="left")) - 1
    if j < 0 or j >= n - 1:
        return 0.0
    return (vk[j + 1] - vk[j]) / (tk[j + 1] - tk[j])


@njit(cache=True, error_model="numpy")
def jacobian(t, y, p, betas, taus, kind, tk, vk, vpp, freq, Jx):
    """The inertial system's Jacobian at (t, y) as its arrowhead, and ∂f/∂t: returns (∂δ̈/∂δ, ∂δ̈/∂t with
    the drive's slope after t, the same with its slope before t: they differ at a table's kink) and
    fills Jx (3 × n_ξ): row 0 ∂δ̈/∂ξ_i, row 1 ∂ξ̇_i/∂δ, row 2 ∂ξ̇_i/∂ξ_i (the other entries are 0, and ∂δ̇/∂δ̇ = 1).

    With h(λ, ξ) = λ/ξ² − ξ²/λ³ a branch's stress over its modulus and g = (λ⁴ − ξ⁴)/(4τλ²ξ) its flow:
    ∂h/∂ξ = −2λ/ξ³ − 2ξ/λ³, ∂g/∂ξ = −λ²/(4τξ²) − 3ξ²/(4τλ²), ∂g/∂λ = λ/(2τξ) + ξ³/(2τλ³)."""
    V = _volts(t, kind, tk, vk, vpp, freq)
    S = p[4] * p[4] * p[8] / (p[7] * p[7])
    q = V * V * S
    q_t = 2.0 * V * S * dvolts(t, kind, tk, vk, vpp, freq, True)
    q_tl = 2.0 * V * S * dvolts(t, kind, tk, vk, vpp, freq, False)
    A = p[10]
    K = betas.size
    m = y.size - 2
    d = y[0]
    l1 = p[0]
    if p[12] > 0.0:
        N, c, kappa = int(p[13]), p[14], p[15]
        _, E, df, dE = layer_force(d, l1, N, c, kappa, p[2], p[3], p[4], p[5])
        _, dFb = branch_force(d, y[2:], betas, l1, N, c, kappa) if K > 0 else (0.0, 0.0)
        dF = df - q / p[8] * dE + dFb
        F_t = -E / p[8]
        L = m // K if K else 0
    else:
        _, dF = _force(d, y[2:], q, p, betas)
        F_t = -(l1 + d)
        L = 1
    for i in range(m):
        k = i // L
        if p[12] > 0.0:
            lam, w, dl = slot(i % L, d, l1, int(p[13]), p[14], p[15])
            wb = w * dl * betas[k]
        else:
            lam, dl, wb = l1 + d, 1.0, p[1] * betas[k]
        xi = y[2 + i]
        tau = taus[k]
        Jx[0, i] = A * wb * (2.0 * lam / (xi * xi * xi) + 2.0 * xi / (lam * lam * lam))  # −A ∂h/∂ξ
        Jx[1, i] = dl * (lam / (2.0 * tau * xi) + xi * xi * xi / (2.0 * tau * lam * lam * lam))
        Jx[2, i] = -lam * lam / (4.0 * tau * xi * xi) - 3.0 * xi * xi / (4.0 * tau * lam * lam)
    return -A * dF, -A * F_t * q_t, -A * F_t * q_tl


@njit(cache=True, error_model="numpy", inline="always")
def arrow_solve(alpha, Jdd, Jx, r, k, n):
    """k = (αI − J)⁻¹ r for the arrowhead J of ``jacobian`` (Jdd = ∂δ̈/∂δ): the ξ and δ̇ eliminated."""
    den = alpha * alpha - Jdd
    rhs = r[1] + alpha * r[0]
    for i in range(2, n):
        a = Jx[0, i - 2] / (alpha - Jx[2, i - 2])
        den -= a * Jx[1, i - 2]
        rhs += a * r[i]
    kd = rhs / den
    k[0] = kd
    acc = r[1] + Jdd * kd
    for i in range(2, n):
        k[i] = (r[i] + Jx[1, i - 2] * kd) / (alpha - Jx[2, i - 2])
        acc += Jx[0, i - 2] * k[i]
    # δ̇ from δ's row (α k_δ − r_δ) cancels when α² ≫ |∂δ̈/∂δ|, the usual case; then from δ̇'s own row
    k[1] = acc / alpha if alpha * alpha > abs(Jdd) else alpha * kd - r[0]


@njit(cache=True, error_model="numpy", inline="always")
def second_derivative(f, Jdd, Jdt, Jx, out, n):
    """y″ = J f + ∂f/∂t along the solution, for the quintic Hermite interpolant."""
    out[0] = f[1]
    acc = Jdd * f[0] + Jdt
    for i in range(2, n):
        acc += Jx[0, i - 2] * f[i]
        out[i] = Jx[1, i - 2] * f[0] + Jx[2, i - 2] * f[i]
    out[1] = acc
