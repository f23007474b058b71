"""Tier 4: viscoelastic dynamics — the angle θ(t) for any drive V(t), compiled.

The paper's free energy plus one Maxwell branch in the film and the kinetic energy of the bending
actuator (docs/model.md derives it and says what it leaves out):

    M θ-mass:  M_λ δ̈ = −C [f(λ) + h(λ, ξ) − q(t) λ],      q = (V/voltage_scale)² λ2p² S1,
    branch:    ξ̇ = ξ (λe² − λe⁻²) / (4τ),  λe = λ/ξ,       h = S0 β (λe − λe⁻³)/ξ,

with δ = λ − λ1i, f the equilibrium tiers' generalised force (neo-Hookean, or Gent with Jm), β =
μ_v/μ the branch's modulus over the relaxed modulus μ (the actuator's shear_modulus), τ its
relaxation time, C = μ L1 L2 L3 the paper's energy scale (L2 = 2πr/λ2p), and M_λ = I (L1/2r)² the
inertia of the actuator (a uniform arc: m La²/20) and its end cap (m_cap La²/4) about the clamp.
The branch is relaxed at the prestretched rest state (ξ = λ1i), so the rest state is the paper's.

As τ → 0 (or a drive slower than τ) the branch relaxes and the equilibrium model with the relaxed
modulus μ is recovered; at t ≪ τ the branch is frozen (ξ = λ1i) and, without inertia, the response is
the equilibrium of f + h(λ, λ1i) = qλ: the instantaneous response. ``inertia = 0`` integrates that
massless limit (λ from the force balance at each instant, only ξ evolves).

Integration: DOP853 (Dormand–Prince 8(5,3), analysis.dop853) with its error estimate, step control and
7th-order dense output, compiled; the film's breakdown field is checked at every accepted step (the
run stops there: the time to failure).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .dop853 import C, dense, dense_coefficients, error_norm, stage
from .gent import f_over_delta, f_prime
from .layers import branch_force, force as layer_force, force_fE, slot

RHO_STEEL = 7850.0  # kg/m³, the spring
RHO_VHB = 960.0  # kg/m³, VHB 4910 (3M's data sheet value; not measured here)
NEO_HOOKEAN_JM = 1e300  # G = 1 to the last bit: the Gent expressions reduce to the neo-Hookean ones


@dataclass(frozen=True)
class Viscoelastic:
    """Maxwell branches, each a modulus ratio β = μ_v/μ and a relaxation time τ (s); the end cap's
    mass; an inertia scale (1: the actuator and end cap as built, 0: massless); the support: "clamped"
    at one end (the bending ramp and the gripper) or "feet" (the crawler, both end caps on the ground).

    The defaults are illustrative, not measured (docs/model.md): a fast branch (τ = 10 ms, where a
    10-20 Hz drive is damped) and a slow one (τ = 20 s, the creep of a held gripper)."""

    modulus_ratio: tuple[float, ...] = (1.0, 0.5)
    relaxation_time: tuple[float, ...] = (0.01, 20.0)
    end_cap_mass: float = 2e-3  # kg
    inertia: float = 1.0
    support: str = "clamped"  # or "feet": the crawler standing on both end caps (see masses)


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
def _kink(tk, vk, i):
    """Whether the piecewise-linear drive's slope changes at knot i (collinear knots are not kinks)."""
    n = tk.size
    s0 = 0.0 if i == 0 else (vk[i] - vk[i - 1]) / (tk[i] - tk[i - 1])
    s1 = 0.0 if i == n - 1 else (vk[i + 1] - vk[i]) / (tk[i + 1] - tk[i])
    return abs(s1 - s0) > 1e-9 * max(abs(s0), abs(s1))


@njit(cache=True, error_model="numpy")
def integrate(p, betas, taus, y0, t_out, kind, tk, vk, vpp, freq, rtol, atol, ect, out_y, h0):
    """Integrate from t = 0 by DOP853 (analysis.dop853) and fill out_y at t_out (sorted) from its 7th-order
    dense output; stop at electrical breakdown, checked at every accepted step.

    Returns (time of failure or NaN, steps accepted, steps rejected)."""
    n = y0.size
    y = y0.copy()
    K = np.empty((16, n))
    yt = np.empty(n)
    yn = np.empty(n)
    F = np.empty((7, n))
    t, h = 0.0, h0
    j = 0
    acc = rej = 0
    t_end = t_out[t_out.size - 1]
    while j < t_out.size and t_out[j] <= 0.0:
        out_y[j] = y
        j += 1
    Kd = n - 1  # the massless δ's place in y (the ξ come first): carried, its rates 0, solved in _rhs
    di = 0 if p[11] > 0.0 else Kd  # where δ sits in y
    n_err = n if p[11] > 0.0 else Kd
    _rhs(t, y, K[0], p, betas, taus, kind, tk, vk, vpp, freq)
    rejected = False
    kn = 0  # the table drive's next kink: no step crosses one (a kink would stall an 8th-order step)
    while t < t_end:
        snap = math.nan  # the end or the kink a clipped step lands on: t is set to it exactly, not t + h
        if t + h >= t_end:
            h, snap = t_end - t, t_end
        if kind == 0:
            while kn < tk.size and (tk[kn] <= t or not _kink(tk, vk, kn)):
                kn += 1
            if kn < tk.size and t + h >= tk[kn]:
                h, snap = tk[kn] - t, tk[kn]
        for s in range(1, 12):
            stage(K, s, y, yt, h, n)
            _rhs(t + C[s] * h, yt, K[s], p, betas, taus, kind, tk, vk, vpp, freq)
        stage(K, 12, y, yn, h, n)  # row 12 of A is B: the 8th-order solution
        _rhs(t + h, yn, K[12], p, betas, taus, kind, tk, vk, vpp, freq)
        err = error_norm(K, h, y, yn, atol, rtol, n_err)
        if err <= 1.0:
            t_new = snap if snap == snap else t + h
            if j < t_out.size and t_out[j] <= t_new:  # the interpolant's three extra stages, when asked
                for s in range(13, 16):
                    stage(K, s, y, yt, h, n)
                    if p[11] <= 0.0:
                        yt[Kd] = yn[Kd]  # the massless δ: a Newton guess, not a state
                    _rhs(t + C[s] * h, yt, K[s], p, betas, taus, kind, tk, vk, vpp, freq)
                dense_coefficients(K, F, y, yn, h, n)
            while j < t_out.size and t_out[j] <= t_new:
                dense(F, y, (t_out[j] - t) / h, out_y[j], n)
                if p[11] <= 0.0:
                    V = _volts(t_out[j], kind, tk, vk, vpp, freq)
                    q = (V / p[7]) ** 2 * p[4] * p[4] * p[8]
                    out_y[j, Kd] = _massless_delta(out_y[j, 0:Kd], q, p, betas, yn[Kd])
                j += 1
            t = t_new
            for i in range(n):
                y[i] = yn[i]
                K[0, i] = K[12, i]
            acc += 1
            # breakdown: the true field Φ λ λ2p / d0 reaches Ec  ⇔  Φ̃ λ λ2p ≥ Ẽc
            d = y[di]
            V = _volts(t, kind, tk, vk, vpp, freq)
            if abs(V) / p[7] * (p[0] + p[6] * d) * p[4] >= ect or p[0] + d >= p[0] + p[9]:
                for jj in range(j, t_out.size):
                    for i in range(n):
                        out_y[jj, i] = math.nan
                return t, acc, rej
            fac = 10.0 if err == 0.0 else min(10.0, 0.9 * err ** -0.125)
            h *= min(1.0, fac) if rejected else fac
            rejected = False
        else:
            rej += 1
            h *= max(0.2, 0.9 * err ** -0.125)
            rejected = True
        if h < 1e-14:  # the step control gave up: what is left is not computed, and says so
            for jj in range(j, t_out.size):
                for i in range(n):
                    out_y[jj, i] = math.nan
            break
    return math.nan, acc, rej


@dataclass(frozen=True)
class Trajectory:
    time: np.ndarray  # s
    voltage: np.ndarray  # V
    angle: np.ndarray  # rad (NaN after failure)
    lam: np.ndarray  # λ1b
    xi: np.ndarray  # the branches' viscous stretches, one column each (per layer: each branch's 2N + 3 slots)
    failure_time: float  # s, NaN if the film survived
    steps: int
    rejected: int


def masses(a) -> tuple[float, float]:
    """(actuator mass, kg; its inertia about the clamp for the constant-curvature bend, without cap, kg m²).

    Clamped at one end, a point at arc length s moves s²θ/(2La) across: ∫ s⁴/(4La²) dm = m La²/20.
    Standing on both end caps (the crawler) a point at s from the middle moves La θ (1/8 − s²/(2La²))
    up (the caps stay on the ground, to first order in θ): ∫ La² (1/8 − u²/2)² dm = m La²/120, and
    the caps add nothing; their sliding is second order in θ and is the crawler module's business."""
    from .curve import analyse

    D = 2.0 * a.spring_outer_radius - a.wire_diameter
    m_spring = RHO_STEEL * math.pi * a.wire_diameter ** 2 / 4.0 * a.coils * math.pi * D
    m_film = RHO_VHB * 2.0 * a.L1 * a.L2 * a.film_thickness * a.S0  # both halves, every layer (reference volume)
    La = analyse(a).length
    m = m_spring + m_film
    return m, m * La * La / 20.0


def _params(a, v: Viscoelastic, material: str, layers: str = "uniform") -> tuple[np.ndarray, float]:
    from .curve import analyse, gent_limit

    Jm = gent_limit(a) if material == "gent" else NEO_HOOKEAN_JM
    res = analyse(a, (), material, layers)
    La = analyse(a, (), material).length
    m, I_act = masses(a)
    if v.support == "feet":
        I = v.inertia * I_act * 20.0 / 120.0  # see masses: on its feet only the arch moves (m La²/120)
    else:
        I = v.inertia * (I_act + v.end_cap_mass * La * La / 4.0)
    M = I * a.angle_scale ** 2
    C = a.shear_modulus * a.L1 * a.L2 * a.film_thickness
    dc = (res.modes["STRETCH"] or res.end).lam - res.lambda_1i  # the stretch bound, or where the curve ends
    N = a.active_layers
    per_layer = layers == "per-layer"
    p = np.array([res.lambda_1i, a.S0, a.alpha_k, a.alpha_B, a.prestretch_circ, Jm,
                  1.0 + (0.5 * N * a.c if per_layer else 0.0),  # the outermost field layer: λ1i + p[6] δ
                  a.voltage_scale, a.S1, dc, C / M if M > 0 else 0.0, 1.0 if M > 0 else 0.0,
                  1.0 if per_layer else 0.0, N, a.c, 1.0])
    return p, res.lambda_1i


def _slots(a, layers: str) -> int:
    """Branch states per branch: 1 uniform, 2N + 3 per layer (analysis.layers.slot)."""
    return 2 * a.active_layers + 3 if layers == "per-layer" else 1


def simulate(a, v: Viscoelastic, t, drive, material: str = "neo-hookean", rtol: float = 1e-10,
             breakdown: bool = True, layers: str = "uniform") -> Trajectory:
    """θ(t) at the times ``t`` (s, increasing from 0) for ``drive``: ("sine", Vpp, f) — 0 → Vpp at f —
    or ("table", times, volts) — piecewise linear. The actuator starts at rest at 0 V. ``breakdown``
    False: electrical breakdown does not end the run (only the stretch bound does). ``layers``
    "per-layer": each layer's own stretch (tier 3) with its own branch states — the richest model."""
    from .errors import InputError

    t = np.ascontiguousarray(t, dtype=float)
    if t.size == 0 or np.any(np.diff(t) < 0) or t[0] < 0:
        raise InputError("times: increasing, from 0")
    betas = np.asarray(v.modulus_ratio, float).reshape(-1)
    taus = np.asarray(v.relaxation_time, float).reshape(-1)
    if betas.size != taus.size or np.any(taus <= 0) or np.any(betas < 0) or v.inertia < 0 or v.end_cap_mass < 0:
        raise InputError("viscoelastic: one relaxation_time > 0 per modulus_ratio >= 0; inertia, end_cap_mass >= 0")
    if v.support not in ("clamped", "feet"):
        raise InputError(f"viscoelastic support: 'clamped' or 'feet', got {v.support!r}")
    if layers not in ("uniform", "per-layer"):
        raise InputError(f"layers: 'uniform' or 'per-layer', got {layers!r}")
    p, l1 = _params(a, v, material, layers)
    K = betas.size
    nx = K * _slots(a, layers)
    if drive[0] == "sine":
        kind, tk, vk, vpp, freq = 1, np.zeros(1), np.zeros(1), float(drive[1]), float(drive[2])
    elif drive[0] == "table":
        kind, tk, vk, vpp, freq = 0, np.asarray(drive[1], float), np.asarray(drive[2], float), 0.0, 0.0
        if tk.size < 1 or np.any(np.diff(tk) <= 0):
            raise InputError("drive table: times strictly increasing")
    else:
        raise InputError(f"drive: 'sine' or 'table', got {drive[0]!r}")
    inertial = p[11] > 0
    y0 = np.concatenate([[0.0, 0.0], np.full(nx, l1)]) if inertial else np.concatenate([np.full(nx, l1), [0.0]])
    atol = np.full(y0.size, 1e-13)
    if inertial:
        atol[1] = 1e-13 * max(1.0, math.sqrt(p[10]))
    out = np.empty((t.size, y0.size))
    period = 1.0 / freq if kind == 1 and freq > 0 else max(float(t[-1]), 1e-6)
    h0 = min(1e-4 * period, 1e-3 * float(taus.min()) if K else 1.0, 1e-5)
    tf, acc, rej = integrate(p, betas, taus, y0, t, kind, tk, vk, vpp, freq, rtol, atol,
                             a.breakdown_field_tilde if breakdown else math.inf, out, h0)
    d = out[:, 0] if inertial else out[:, nx]
    xi = out[:, 2:] if inertial else out[:, :nx]
    volts = np.array([_volts(x, kind, tk, vk, vpp, freq) for x in t])
    return Trajectory(t, volts, d * a.angle_scale, l1 + d, xi, float(tf), int(acc), int(rej))


def frequency_response(a, v: Viscoelastic, freqs, vpp: float, cycles: int = 12, material: str = "neo-hookean",
                       rtol: float = 1e-9, layers: str = "uniform") -> list[dict]:
    """Per drive frequency: the angle's peak-to-peak over the last cycle, and the phase lag (deg) of
    its fundamental behind the drive's, once the start-up transient has had ``cycles`` − 1 cycles."""
    from .errors import InputError

    if any(not (f > 0 and math.isfinite(f)) for f in freqs):
        raise InputError(f"frequencies: each > 0 Hz, got {list(freqs)}")
    out = []
    for f in freqs:
        n = 256
        t = np.linspace(0.0, cycles / f, cycles * n + 1)
        tr = simulate(a, v, t, ("sine", vpp, f), material, rtol, layers=layers)
        last = slice(-n - 1, None)
        th, tt = tr.angle[last], tr.time[last]
        ref = -np.cos(2 * np.pi * f * tt)  # the drive's fundamental
        c = np.exp(-2j * np.pi * f * tt[:-1])
        phase = np.angle(np.sum(th[:-1] * c)) - np.angle(np.sum(ref[:-1] * c))
        out.append({"frequency": float(f), "angle_pp": float(np.nanmax(th) - np.nanmin(th)),
                    "phase_lag_deg": float(-np.degrees((phase + np.pi) % (2 * np.pi) - np.pi)),
                    "failed": bool(math.isfinite(tr.failure_time))})
    return out


class Stepper:
    """The massless viscoelastic film stepped forward in time: the simulated world's actuator when
    its truth is viscoelastic. Each step integrates the same equations as ``simulate`` (DOP853 with
    step control, rtol 1e-10) under a drive linear across the step; breakdown is the caller's."""

    def __init__(self, a, v: Viscoelastic, material: str = "neo-hookean", layers: str = "uniform"):
        massless = Viscoelastic(v.modulus_ratio, v.relaxation_time, v.end_cap_mass, 0.0, v.support)
        self.p, l1 = _params(a, massless, material, layers)
        self.betas = np.asarray(v.modulus_ratio, float).reshape(-1)
        self.taus = np.asarray(v.relaxation_time, float).reshape(-1)
        self.K = self.betas.size * _slots(a, layers)  # δ's place in y
        self.y = np.concatenate([np.full(self.K, l1), [0.0]])
        self.scale = a.angle_scale
        self._atol = np.full(self.K + 1, 1e-13)
        self._out = np.empty((1, self.K + 1))
        self._t = np.empty(1)
        self._tk = np.zeros(2)
        self._vk = np.zeros(2)

    @property
    def angle(self) -> float:
        return float(self.y[self.K]) * self.scale

    def advance(self, dt: float, v0: float, v1: float) -> float:
        """The angle (rad) after ``dt`` s with the voltage going linearly from v0 to v1 (V)."""
        if dt <= 0:
            return self.angle
        self._t[0] = self._tk[1] = dt
        self._vk[0], self._vk[1] = v0, v1
        integrate(self.p, self.betas, self.taus, self.y, self._t, 0, self._tk, self._vk, 0.0, 0.0, 1e-10,
                  self._atol, math.inf, self._out, min(dt, 1e-3 * float(self.taus.min()) if self.K else dt))
        if np.all(np.isfinite(self._out[0])):  # past the stretch bound the state is held (the caller's breakdown)
            self.y = self._out[0].copy()
        return self.angle


def angles_at(a, v: Viscoelastic, times, drive_t, drive_v, material: str = "neo-hookean",
              rtol: float = 1e-9, breakdown: bool = True, layers: str = "uniform") -> tuple[np.ndarray, float]:
    """The massless viscoelastic angle (rad) at ``times`` (s, any order) for a piecewise-linear drive
    (``drive_t`` s, ``drive_v`` V), and the time the run ended (breakdown, or the stretch bound; NaN
    if neither): what a fit compares with a run's readings (a slow staircase: the inertia, a matter
    of milliseconds, is left out)."""
    times = np.asarray(times, float)
    order = np.argsort(times)
    ts = np.concatenate([[0.0], np.maximum(times[order], 0.0)])
    massless = Viscoelastic(v.modulus_ratio, v.relaxation_time, v.end_cap_mass, 0.0, v.support)
    tr = simulate(a, massless, ts, ("table", drive_t, drive_v), material, rtol, breakdown, layers)
    out = np.empty(times.size)
    out[order] = tr.angle[1:]
    return out, tr.failure_time
