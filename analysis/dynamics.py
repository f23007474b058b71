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
run stops there: the time to failure). When the inertial system may be stiff (a branch relaxing so
fast that DOP853's step is held by its stability, h|λ| ≲ 6 with |λ| ≥ 1/τ: 30 accepted steps of
h ≥ 2τ_min), Rodas5 (analysis.rodas) is tried for 40 steps and integrates the rest if it advances
farther per right-hand side; otherwise DOP853 carries on. The equations are in analysis.visco_rhs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .dop853 import C, dense, dense_coefficients, error_norm, stage
from .visco_rhs import _massless_delta, _rhs, _volts, clip_step, volts_at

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


@njit(cache=True, error_model="numpy")
def integrate(p, betas, taus, y, t_out, kind, tk, vk, vpp, freq, rtol, atol, ect, out_y, h0, stiff, t0, j0):
    """Integrate by DOP853 (analysis.dop853) from (t0, y) — y is updated in place — filling out_y at
    t_out[j0:] (sorted) from its 7th-order dense output; stop at electrical breakdown, checked at every
    accepted step. With ``stiff``, stop where the system may be stiff (30 accepted steps of h ≥ 2τ_min)
    for the caller to try Rodas5 (see run()).

    Returns (time of failure or NaN, steps accepted, steps rejected, stopped for Rodas5, t, j, h, the
    simulated time DOP853 advanced per right-hand side over its last 15 steps)."""
    n = y.size
    K = np.empty((16, n))
    yt = np.empty(n)
    yn = np.empty(n)
    F = np.empty((7, n))
    t, h = t0, h0
    j = j0
    acc = rej = 0
    t_end = t_out[t_out.size - 1]
    while j < t_out.size and t_out[j] <= t0:
        out_y[j] = y
        j += 1
    Kd = n - 1  # the massless δ's place in y (the ξ come first): carried, its rates 0, solved in _rhs
    di = 0 if p[11] > 0.0 else Kd  # where δ sits in y
    n_err = n if p[11] > 0.0 else Kd
    _rhs(t, y, K[0], p, betas, taus, kind, tk, vk, vpp, freq)
    rejected = False
    detect = stiff and p[11] > 0.0 and betas.size > 0  # the massless system stays with DOP853
    rate = 1.0 / taus.min() if betas.size > 0 else 0.0  # the fastest branch relaxes at ≥ 1/τ (docs/model.md)
    stiff_run = calm = 0  # accepted steps with h ≥ 2τ_min, and the steps below it since
    ring_t = np.zeros(16)  # the last 16 accepted steps' ends and the steps tried by then: DOP853's recent pace
    ring_n = np.zeros(16)
    kn = 0  # the table drive's next kink: no step crosses one (a kink would stall an 8th-order step)
    while t < t_end:
        h, snap, kn = clip_step(t, h, t_end, kind, tk, vk, kn)
        for s in range(1, 12):
            stage(K, s, y, yt, h, n)
            _rhs(t + C[s] * h, yt, K[s], p, betas, taus, kind, tk, vk, vpp, freq)
        stage(K, 12, y, yn, h, n)  # row 12 of A is B: the 8th-order solution
        _rhs(t + h, yn, K[12], p, betas, taus, kind, tk, vk, vpp, freq)
        err = error_norm(K, h, y, yn, atol, rtol, n_err)
        if err <= 1.0:
            t_new = snap if snap == snap else t + h
            if detect:  # a step near DOP853's stability bound (h ≈ 6/|λ|): it may be the bound that holds it
                if h * rate >= 2.0:
                    stiff_run += 1
                    calm = 0
                else:
                    calm += 1
                    if calm >= 6:
                        stiff_run = 0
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
                return t, acc, rej, False, t, j, h, 0.0
            ring_t[acc % 16], ring_n[acc % 16] = t, acc + rej
            if detect and stiff_run >= 30:  # Rodas5 may be the faster: the caller tries it (run())
                old = (acc + 1) % 16  # the oldest of the ring
                return math.nan, acc, rej, True, t, j, h, (t - ring_t[old]) / (12.0 * (acc + rej - ring_n[old]))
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
    return math.nan, acc, rej, False, t, j, h, 0.0


def run(p, betas, taus, y0, t_out, kind, tk, vk, vpp, freq, rtol, atol, ect, out_y, h0, stiff=True):
    """From t = 0 to t_out[-1]: DOP853, and where it stops for stiffness Rodas5 (analysis.rodas, compiled
    only when first needed) for 40 steps, keeping the rest if it advanced farther per right-hand side (a
    step counted as 10: 8 stages, the Jacobian and the solves); if not, DOP853 carries on to the end.

    Returns (time of failure or NaN, steps accepted, steps rejected, of those accepted Rodas5's)."""
    y = y0.copy()
    tf, acc, rej, stop, t, j, h, pace = integrate(p, betas, taus, y, t_out, kind, tk, vk, vpp, freq, rtol, atol,
                                                  ect, out_y, h0, stiff, 0.0, 0)
    if not stop:
        return tf, acc, rej, 0
    from .rodas import rosenbrock

    tf, a2, r2, t, j, h, back = rosenbrock(p, betas, taus, y, t, j, t_out, kind, tk, vk, vpp, freq, rtol, atol,
                                           ect, out_y, h, pace)
    if not back:
        return tf, acc + a2, rej + r2, a2
    tf, a3, r3, _, _, _, _, _ = integrate(p, betas, taus, y, t_out, kind, tk, vk, vpp, freq, rtol, atol, ect, out_y,
                                          h, False, t, j)
    return tf, acc + a2 + a3, rej + r2 + r3, a2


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
    stiff_steps: int = 0  # of the steps, those taken by Rodas5 once the system proved stiff


def masses(a, length: float | None = None) -> tuple[float, float]:
    """(actuator mass, kg; its inertia about the clamp for the constant-curvature bend, without cap, kg m²).
    ``length``: the rest length La of the tier asking (a Gent film's differs from the neo-Hookean
    one, which is the default).

    Clamped at one end, a point at arc length s moves s²θ/(2La) across: ∫ s⁴/(4La²) dm = m La²/20.
    Standing on both end caps (the crawler) a point at s from the middle moves La θ (1/8 − s²/(2La²))
    up (the caps stay on the ground, to first order in θ): ∫ La² (1/8 − u²/2)² dm = m La²/120, and
    the caps add nothing; their sliding is second order in θ and is the crawler module's business."""
    from .curve import analyse

    D = 2.0 * a.spring_outer_radius - a.wire_diameter
    m_spring = RHO_STEEL * math.pi * a.wire_diameter ** 2 / 4.0 * a.coils * math.pi * D
    m_film = RHO_VHB * 2.0 * a.L1 * a.L2 * a.film_thickness * a.S0  # both halves, every layer (reference volume)
    La = analyse(a).length if length is None else length
    m = m_spring + m_film
    return m, m * La * La / 20.0


def _params(a, v: Viscoelastic, material: str, layers: str = "uniform") -> tuple[np.ndarray, float]:
    from .curve import analyse, gent_limit

    Jm = gent_limit(a) if material == "gent" else NEO_HOOKEAN_JM
    res = analyse(a, (), material, layers)
    La = analyse(a, (), material).length
    m, I_act = masses(a, La)  # the inertia of this material's rest state, not the neo-Hookean one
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
             breakdown: bool = True, layers: str = "uniform", stiff: bool = True) -> Trajectory:
    """θ(t) at the times ``t`` (s, increasing from 0) for ``drive``: ("sine", Vpp, f) — 0 → Vpp at f —
    or ("table", times, volts) — piecewise linear. The actuator starts at rest at 0 V. ``breakdown``
    False: electrical breakdown does not end the run (only the stretch bound does). ``layers``
    "per-layer": each layer's own stretch (tier 3) with its own branch states — the richest model.
    ``stiff`` False: DOP853 throughout, never Rodas5 (for comparisons)."""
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
    tf, acc, rej, by_rodas = run(p, betas, taus, y0, t, kind, tk, vk, vpp, freq, rtol, atol,
                                 a.breakdown_field_tilde if breakdown else math.inf, out, h0, stiff)
    d = out[:, 0] if inertial else out[:, nx]
    xi = out[:, 2:] if inertial else out[:, :nx]
    volts = volts_at(t, kind, tk, vk, vpp, freq)
    return Trajectory(t, volts, d * a.angle_scale, l1 + d, xi, float(tf), int(acc), int(rej), int(by_rodas))


STEADY_TOL = 1e-3  # relative: a steady state's last cycle changes by less when the run is doubled
MAX_CYCLES = 16384  # the longest run (cycles) frequency_response tries before saying it is not steady


def _last_cycle(a, v: Viscoelastic, f: float, vpp: float, cycles: int, material: str, rtol: float,
                layers: str, n: int = 256) -> tuple[float, complex, bool]:
    """(peak-to-peak angle, the fundamental's complex amplitude against the drive's, failed) of the
    last of ``cycles`` drive cycles from rest; only the last cycle is sampled finely."""
    T = 1.0 / f
    t = np.concatenate([np.arange(cycles - 1) * T, (cycles - 1) * T + np.linspace(0.0, T, n + 1)])
    tr = simulate(a, v, t, ("sine", vpp, f), material, rtol, layers=layers)
    th, tt = tr.angle[-n - 1:], tr.time[-n - 1:]
    failed = bool(math.isfinite(tr.failure_time))
    if failed or not np.all(np.isfinite(th)):
        return math.nan, complex(math.nan), True
    c = np.exp(-2j * np.pi * f * tt[:-1])
    ref = np.sum(-np.cos(2 * np.pi * f * tt[:-1]) * c)  # the drive's fundamental
    return float(np.max(th) - np.min(th)), complex(np.sum(th[:-1] * c) / ref), False


def frequency_response(a, v: Viscoelastic, freqs, vpp: float, cycles: int = 12, material: str = "neo-hookean",
                       rtol: float = 1e-9, layers: str = "uniform") -> list[dict]:
    """Per drive frequency: the angle's peak-to-peak over the last cycle, and the phase lag (deg) of
    its fundamental behind the drive's, in the steady state. From rest the free oscillation decays
    at the rate of the slowest damped mode, which above resonance takes hundreds of cycles, so the
    run starts at ``cycles`` and doubles until the last cycle changes by less than STEADY_TOL
    (relative, in peak-to-peak and in the fundamental); ``cycles`` then says how long it took, and
    ``steady`` is False where MAX_CYCLES were not enough. A run that fails has None for both. The
    branches' slow creep under the drive's mean voltage goes on below that tolerance a doubling, so
    much longer runs still drift by a fraction of a percent."""
    from .errors import InputError

    if any(not (f > 0 and math.isfinite(f)) for f in freqs):
        raise InputError(f"frequencies: each > 0 Hz, got {list(freqs)}")
    if not (isinstance(cycles, int) and 2 <= cycles <= MAX_CYCLES):
        raise InputError(f"cycles: an integer from 2 to {MAX_CYCLES}, got {cycles!r}")
    out = []
    for f in freqs:
        n_cyc = cycles
        pp, amp, failed = _last_cycle(a, v, f, vpp, n_cyc, material, rtol, layers)
        steady = False
        while not failed and n_cyc < MAX_CYCLES:
            pp2, amp2, failed = _last_cycle(a, v, f, vpp, 2 * n_cyc, material, rtol, layers)
            if failed:
                break
            steady = (abs(pp2 - pp) <= STEADY_TOL * abs(pp2) and abs(amp2 - amp) <= STEADY_TOL * abs(amp2))
            n_cyc, pp, amp = 2 * n_cyc, pp2, amp2
            if steady:
                break
        out.append({"frequency": float(f), "angle_pp": None if failed else pp,
                    "phase_lag_deg": None if failed else float(-np.degrees(np.angle(amp))),
                    "failed": failed, "cycles": n_cyc, "steady": steady})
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
        run(self.p, self.betas, self.taus, self.y, self._t, 0, self._tk, self._vk, 0.0, 0.0, 1e-10,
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
