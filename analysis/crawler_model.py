"""The inchworm crawler from physics: a stride per drive cycle from the dynamic bending (tier 4) and
an anisotropic friction law of the two feet (the paper's oriented fibres).

The crawler stands on its two end caps. Tier 4 (``support="feet"``) gives θ(t) for the drive; the
constant-curvature arch of centreline length La then sets, exactly,

    chord between the feet   c(θ) = La sin(θ/2)/(θ/2),
    height of the arch's centre of mass   z(θ) = (m/M) (La/θ) (sin(θ/2)/(θ/2) − cos(θ/2)),

with m the actuator's mass and M = m + 2 m_cap the crawler's. The ground carries the weight and the
arch's vertical acceleration, N = M (g + z̈), shared equally by the feet (the arch is symmetric),
and nothing when that is negative: the crawler leaves the ground. Horizontally each foot carries
half of M, the feet are c apart, and each slides against Coulomb friction of coefficient μ_f
forwards and μ_b backwards (μ_b > μ_f: the fibres' grain); static and sliding coefficients are taken
equal. That one degree of freedom (the rear foot's position) is integrated by an implicit step in
which the set-valued friction law is solved exactly (a 1-D monotone inclusion, no regularisation),
so sticking is exact sticking.

Slow drives ratchet: the rear foot slides up while the arch rises, the front one slides on while
it falls, and the stride is the chord's swing. Fast drives lose grip: the feet's inertia asks more
of friction than μ N gives, and the arch's acceleration unloads the feet (at N = 0 the crawler
hops, the paper's "oscillates severely with random moving direction").

Left out (docs/model.md): the friction load's feedback on the bending (estimated ≤ 2 % of the
bending moment), a rest arch from the buckled spring, the feet's own rotation, stick/slip
coefficients that differ, and anything that breaks the arch's symmetry.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from .dynamics import Viscoelastic, masses, simulate

G = 9.80665  # m/s²

PAPER_SPEEDS = ((10.0, 15e-3), (15.0, 22.5e-3), (20.0, 26.3e-3))  # (Hz, m/s) at 0-6 kV, the paper's
PAPER_VPP = 6e3


@dataclass(frozen=True)
class Feet:
    """Friction coefficients of the feet on the ground: sliding forwards and sliding backwards."""

    mu_forward: float
    mu_backward: float


DEFAULT_FEET = Feet(mu_forward=0.009966, mu_backward=0.06152)
"""Fitted by bench/crawler_physics.py (fit_feet) to the paper's three speeds, for the shipped crawler
bench's actuator and tier 4's default (illustrative) branches; tests/analysis/test_crawler_model.py
fits again and checks these digits. Another actuator or other branches need their own fit."""


@dataclass(frozen=True)
class Crawl:
    frequency: float  # Hz
    vpp: float  # V
    stride: float  # m per cycle (mean of the last cycles)
    speed: float  # m/s
    chord_swing: float  # m, the chord's peak to peak (the stride of a slow ratchet on grippy feet)
    airborne: float  # fraction of the last cycles with the feet off the ground
    failed: bool  # the film broke down during the drive


@njit(cache=True, error_model="numpy")
def _friction(v, mu_f, mu_b, upper):
    if v > 0.0:
        return mu_f
    if v < 0.0:
        return -mu_b
    return mu_f if upper else -mu_b


@njit(cache=True, error_model="numpy")
def _resid(v, v0, K, hN, cd1, mu_f, mu_b, mass, upper):
    return mass * (v - v0) + K + hN * (_friction(v, mu_f, mu_b, upper) + _friction(v + cd1, mu_f, mu_b, upper))


@njit(cache=True, error_model="numpy")
def ratchet(h, cdot, normal, mass, mu_f, mu_b, x_rear):
    """Integrate the rear foot's position (m) over samples h apart (s), given the chord's rate
    ``cdot`` (m/s) and the normal load per foot ``normal`` (N), both at the samples; the crawler's
    mass ``mass`` (kg), half on each foot. Implicit step, friction solved exactly: returns x_rear filled."""
    v = 0.0
    x = 0.0
    x_rear[0] = 0.0
    for n in range(cdot.size - 1):
        cd1 = cdot[n + 1]
        K = 0.5 * mass * (cd1 - cdot[n])  # the front foot's share of the chord's change of momentum
        hN = h * normal[n + 1]
        b1 = min(0.0, -cd1)
        b2 = max(0.0, -cd1)
        new = math.nan
        for b in (b1, b2):  # a foot sticks: v at a breakpoint, where the residual's set holds 0
            if _resid(b, v, K, hN, cd1, mu_f, mu_b, mass, False) <= 0.0 <= _resid(b, v, K, hN, cd1, mu_f, mu_b,
                                                                                   mass, True):
                new = b
                break
        if new != new:  # no foot sticks: the residual is linear in v between breakpoints
            for k in range(3):
                lo = -math.inf if k == 0 else (b1 if k == 1 else b2)
                hi = b1 if k == 0 else (b2 if k == 1 else math.inf)
                if not lo < hi:
                    continue
                s = lo + 1.0 if k == 2 else (hi - 1.0 if k == 0 else 0.5 * (lo + hi))  # inside: signs fixed
                phis = _friction(s, mu_f, mu_b, True) + _friction(s + cd1, mu_f, mu_b, True)
                cand = v - (K + hN * phis) / mass
                if lo < cand < hi:
                    new = cand
                    break
        if new != new:  # only at an exact tie between regions: take the nearest breakpoint
            new = b1
        v = new
        x += h * v
        x_rear[n + 1] = x
    return x_rear


def arch(theta: np.ndarray, La: float, mass_ratio: float) -> tuple[np.ndarray, np.ndarray]:
    """(chord between the feet, height of the crawler's centre of mass), m, for arch angles θ (rad)."""
    th = np.asarray(theta, float)
    half = 0.5 * th
    small = np.abs(half) < 1e-4
    hs = np.where(small, 1.0, half)
    sinc = np.where(small, 1.0 - half**2 / 6.0 + half**4 / 120.0, np.sin(hs) / hs)
    # R (sinc − cos) with R = La/θ: series below 1e-4 (θ/12 (1 − θ²/80)… to the digits that matter)
    z = np.where(small, La * th / 12.0 * (1.0 - th**2 / 80.0),
                 La / np.where(small, 1.0, th) * (sinc - np.cos(hs)))
    return La * sinc, mass_ratio * z


@dataclass(frozen=True)
class Bending:
    """The drive's arch, sampled: what the friction ratchet needs, computed once per drive."""

    frequency: float
    vpp: float
    h: float  # s, the sample spacing
    chord: np.ndarray  # m
    cdot: np.ndarray  # m/s
    normal: np.ndarray  # N per foot
    mass: float  # kg, the crawler's
    per_cycle: int
    measured: int
    failed: bool


def bending(a, v: Viscoelastic, freq: float, vpp: float = PAPER_VPP, cycles: int = 20, measured: int = 8,
            per_cycle: int = 1600) -> Bending:
    """Tier 4 on its feet under the 0 → ``vpp`` sinusoid at ``freq`` (Hz): the chord, its rate and the
    feet's normal load at ``per_cycle`` samples a cycle over ``cycles`` cycles."""
    from .errors import InputError

    if not (freq > 0 and math.isfinite(freq) and vpp > 0 and math.isfinite(vpp)):
        raise InputError(f"crawler drive: frequency and amplitude > 0, got {freq!r} Hz, {vpp!r} V")
    if not (0 < measured < cycles and per_cycle >= 16 and per_cycle % 2 == 0):
        raise InputError("crawler: 0 < measured < cycles, per_cycle even and >= 16")
    vf = Viscoelastic(v.modulus_ratio, v.relaxation_time, v.end_cap_mass, v.inertia, "feet")
    n = cycles * per_cycle
    t = np.linspace(0.0, cycles / freq, n + 1)
    tr = simulate(a, vf, t, ("sine", float(vpp), float(freq)), rtol=1e-10)
    theta = np.where(np.isfinite(tr.angle), tr.angle, 0.0)
    m, _ = masses(a)
    M = m + 2.0 * v.end_cap_mass
    chord, z = arch(theta, _length(a), m / M)
    h = float(t[1] - t[0])
    cdot = np.gradient(chord, h, edge_order=2)
    zdd = np.gradient(np.gradient(z, h, edge_order=2), h, edge_order=2)
    normal = 0.5 * np.maximum(M * (G + zdd), 0.0)
    return Bending(float(freq), float(vpp), h, chord, cdot, normal, M, per_cycle, measured,
                   math.isfinite(tr.failure_time))


def stride(b: Bending, feet: Feet) -> Crawl:
    """The friction ratchet on a sampled arch: the centre's mean advance a cycle over the last cycles."""
    from .errors import InputError

    if not (0 <= feet.mu_forward < feet.mu_backward and math.isfinite(feet.mu_backward)):
        raise InputError(f"feet: 0 <= mu_forward < mu_backward, got {feet.mu_forward!r}, {feet.mu_backward!r}")
    n = b.chord.size - 1
    start = n - b.measured * b.per_cycle

    def advance(k: int) -> float:  # every k-th sample
        x_rear = ratchet(b.h * k, b.cdot[::k], b.normal[::k], b.mass, feet.mu_forward, feet.mu_backward,
                         np.empty(n // k + 1))
        centre = x_rear + 0.5 * b.chord[::k]
        return float(centre[-1] - centre[start // k]) / b.measured

    s = 2.0 * advance(1) - advance(2)  # the implicit step is first order: Richardson's extrapolation
    return Crawl(b.frequency, b.vpp, s, s * b.frequency, float(np.ptp(b.chord[start:])),
                 float(np.mean(b.normal[start:] <= 0.0)), b.failed)


def crawl(a, v: Viscoelastic, feet: Feet, freq: float, vpp: float = PAPER_VPP, cycles: int = 20,
          measured: int = 8, per_cycle: int = 1600) -> Crawl:
    """Stride and speed of the crawler under the 0 → ``vpp`` sinusoid at ``freq`` (Hz): tier 4 on its
    feet for θ(t), then the friction ratchet; the stride is the centre's mean advance over the last
    ``measured`` of ``cycles`` cycles (the first ones are the start-up transient)."""
    return stride(bending(a, v, freq, vpp, cycles, measured, per_cycle), feet)


def _length(a) -> float:
    from .curve import analyse

    return analyse(a).length


@dataclass(frozen=True)
class FeetFit:
    """The two friction coefficients fitted to measured speeds, and how well they fit.

    No Jacobian σ: with three speeds and two coefficients there is one degree of freedom, and the
    stride is only piecewise smooth in the coefficients (stick/slip events come and go), so a
    linearised σ would claim what the data do not say. Stated instead: the range of each
    coefficient over the grid points that fit within ``tolerance`` (rms relative)."""

    feet: Feet
    speeds: tuple[tuple[float, float, float], ...]  # (Hz, measured m/s, model m/s)
    rms_relative: float  # root mean square of (model − measured)/measured
    tolerance: float  # the rms that bounds the ranges below
    mu_forward_range: tuple[float, float]
    mu_backward_range: tuple[float, float]
    accepted: tuple[Feet, ...]  # the grid points within tolerance (for predictions' spread)


def fit_feet(a, v: Viscoelastic, data=PAPER_SPEEDS, vpp: float = PAPER_VPP, grid: int = 24) -> FeetFit:
    """μ_f and μ_b fitted to (frequency Hz, speed m/s) pairs in relative error: a log grid over μ_f and
    μ_b − μ_f first, then a least-squares polish from the best grid points."""
    from scipy.optimize import least_squares

    from .errors import InputError

    data = tuple((float(f), float(s)) for f, s in data)
    if len(data) < 2 or any(not (f > 0 and s > 0) for f, s in data):
        raise InputError("crawler speeds: at least two (frequency > 0, speed > 0) pairs")
    arches = [bending(a, v, f, vpp) for f, _ in data]
    measured = np.array([s for _, s in data])

    def feet_of(p) -> Feet:
        mf = math.exp(p[0])
        return Feet(mf, mf + math.exp(p[1]))

    def resid(p) -> np.ndarray:
        ft = feet_of(p)
        return np.array([stride(b, ft).speed for b in arches]) / measured - 1.0

    starts = [(float(x), float(y)) for x in np.linspace(math.log(0.003), math.log(3.0), grid)
              for y in np.linspace(math.log(0.003), math.log(10.0), grid)]
    rms = np.array([math.sqrt(float(np.mean(resid(p) ** 2))) for p in starts])
    best = None
    for i in np.argsort(rms)[:4]:
        r = least_squares(resid, starts[i], diff_step=1e-4)
        if best is None or r.cost < best.cost:
            best = r
    feet = feet_of(best.x)
    model = [stride(b, feet).speed for b in arches]
    rel = np.array(model) / measured - 1.0
    best_rms = float(math.sqrt(np.mean(rel ** 2)))
    tol = max(2.0 * best_rms, 0.03)
    ok = [feet_of(p) for p, r in zip(starts, rms) if r <= tol] + [feet]
    return FeetFit(feet, tuple((f, s, m) for (f, s), m in zip(data, model)), best_rms, tol,
                   (min(x.mu_forward for x in ok), max(x.mu_forward for x in ok)),
                   (min(x.mu_backward for x in ok), max(x.mu_backward for x in ok)), tuple(ok))
