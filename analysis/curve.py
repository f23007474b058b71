"""One actuator's answer: initial deformation, failure, and the state at given voltages.

This is the interface the CLI, the simulated bench and the fitting use; it wraps the vectorised
core in :mod:`analysis.model` for a single design.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from scipy import optimize

from .errors import InputError
from .actuator import Actuator
from . import gent
from .curve_kernel import analyse_curve
from .model import MODES, Design, Equilibrium


class ModeState(NamedTuple):
    """Where a failure criterion is first met: voltage (V), stretch λ1b, bending angle (rad)."""

    voltage: float
    lam: float
    angle: float


@dataclass(frozen=True)
class Analysis:
    """The model's full answer for one actuator (SI units, angles in radians)."""

    actuator: Actuator
    lambda_1i: float
    length: float
    alpha_k: float
    alpha_B: float
    failure_mode: str
    failure: ModeState
    modes: dict[str, ModeState | None]
    voltages: np.ndarray
    lam: np.ndarray  # NaN at or beyond the failure voltage
    angle: np.ndarray
    warnings: list[str] = field(default_factory=list)
    end: ModeState | None = None  # where the curve ends if no mode ends it (tier 3: the concave half crushed)

    def to_json_dict(self) -> dict:
        def num(x: float) -> float | None:
            return None if not math.isfinite(x) else float(x)

        return {
            "lambda_1i": self.lambda_1i,
            "length": self.length,
            "alpha_k": self.alpha_k,
            "alpha_B": self.alpha_B,
            "failure": {"mode": self.failure_mode, "voltage": self.failure.voltage,
                        "lambda": self.failure.lam, "angle": self.failure.angle},
            "breakdown": {"mode": (b := rupture(self))[0], "voltage": b[1].voltage, "lambda": b[1].lam,
                          "angle": b[1].angle},
            "modes": {m: (None if s is None else {"voltage": s.voltage, "lambda": s.lam})
                      for m, s in self.modes.items()},
            "points": [{"voltage": float(v), "lambda": num(l), "angle": num(t)}
                       for v, l, t in zip(self.voltages, self.lam, self.angle)],
            "warnings": list(self.warnings),
        }


def validity_warnings(a: Actuator, lam1i: float, u: float, v: float) -> list[str]:
    """Plain statements of where the description is not physically consistent (computed anyway).

    ``u`` = λ1i − λ2p^-1/2 and ``v`` = λ1p/λs − λ1i are the initial deformation's margins.
    """
    out = []
    La = lam1i * a.L1
    if u <= 0:
        out.append(f"film slack: lambda_1i = {lam1i:.6g} <= prestretch_circ^-1/2 = {a.prestretch_circ ** -0.5:.6g}; "
                   "the film has no tension at 0 V (loss of tension at 0 V)")
    solid = a.coils * a.wire_diameter
    if La <= solid:
        out.append(f"spring at or below its solid length: actuator length {La * 1e3:.4g} mm <= "
                   f"coils x wire_diameter = {solid * 1e3:.4g} mm; the coils would touch")
    if La < a.spring_free_length / 2:
        out.append(f"spring compressed below half its free length: {La * 1e3:.4g} mm < "
                   f"{a.spring_free_length * 500:.4g} mm (the paper's plasticity warning)")
    if v <= 0:
        out.append(f"no room to bend: lambda_1i = {lam1i:.6g} >= prestretch_long/precompression = "
                   f"{a.lambda_free:.6g}; the actuator fails at 0 V")
    elif a.stretch_limit <= lam1i:
        out.append(f"no room to bend: lambda_1i = {lam1i:.6g} >= stretch_limit = {a.stretch_limit:.6g}")
    return out


MATERIALS = ("neo-hookean", "gent")


LAYERS = ("uniform", "per-layer")


def analyse(a: Actuator, voltages=(), material: str = "neo-hookean", layers: str = "uniform",
            kappa: float = 1.0) -> Analysis:
    """Initial deformation, every failure mode, the failure state and the curve at ``voltages`` (V),
    with the paper's neo-Hookean film or (``material="gent"``) a Gent film of limit a.gent_limit, every
    layer at the innermost one's stretch (the paper's approximation) or (``layers="per-layer"``) each
    at its own (``kappa`` scales that correction: 1 exact, 0 the paper's)."""
    V = np.ascontiguousarray(voltages, dtype=float).reshape(-1)
    if layers == "per-layer":
        return _analyse_layers(a, V, material, kappa)
    if layers != "uniform":
        raise InputError(f"layers must be one of {', '.join(LAYERS)}, got {layers!r}")
    if material == "gent":
        return _analyse_gent(a, V)
    if material != "neo-hookean":
        raise InputError(f"material must be one of {', '.join(MATERIALS)}, got {material!r}")
    d_modes, phi_modes, delta = np.empty(len(MODES)), np.empty(len(MODES)), np.empty(V.size)
    vscale, scale = a.voltage_scale, a.angle_scale
    lam1i, u, v, _, mode_i, _, _ = analyse_curve(
        a.S0, a.S1, a.alpha_k, a.alpha_B, a.prestretch_circ, a.lambda_free, a.stretch_limit,
        a.breakdown_field_tilde, vscale, V, d_modes, phi_modes, delta)
    if mode_i < 0:
        raise InputError("voltages: every voltage must be finite")
    modes = {m: (None if dm != dm else ModeState(pm * vscale, lam1i + dm, dm * scale))
             for m, dm, pm in zip(MODES, d_modes.tolist(), phi_modes.tolist())}
    failure_mode = MODES[mode_i]
    fail = modes[failure_mode]
    assert fail is not None
    return Analysis(a, lam1i, lam1i * a.L1, a.alpha_k, a.alpha_B, failure_mode, fail, modes,
                    V, lam1i + delta, delta * scale, validity_warnings(a, lam1i, u, v))


CURVE_ENDS = ("EMI", "STRETCH")
"""The failure modes where the equilibrium itself ends (no stable state beyond, or the stretch bound
and Gent's lock-up). The others (EB, LT1, LT2) are criteria met on a curve that goes on."""


RUPTURES = ("EB", "EMI", "STRETCH")
"""The failure modes that end a run: electrical breakdown, the snap-through of EMI (to breakdown) and
the stretch bound. Loss of tension (LT1, LT2) wrinkles the film, where the paper's actuator stops
working as designed, but breaks nothing: no current spike, and the run goes on."""


def rupture(res: Analysis) -> tuple[str, ModeState]:
    """Where a film that holds through the paper's failure criteria gives way: the first of RUPTURES
    along its curve (continued past loss of tension, as intact_angles does). What the simulated
    world draws its breakdown about, and what a fit's censoring compares a run's breakdown with; a
    smooth function of the parameters where loss of tension and breakdown trade places, which the
    paper's failure voltage (the first of all modes) is not. Returns (mode, state)."""
    ends = [(m, res.modes[m]) for m in RUPTURES if res.modes[m] is not None]
    return min(ends, key=lambda t: t[1].lam) if ends else (res.failure_mode, res.failure)


def intact_angles(a: Actuator, voltages, material: str = "neo-hookean", layers: str = "uniform",
                  res: Analysis | None = None) -> np.ndarray:
    """The angle (rad) at each |V| of a film that held: the equilibrium curve continued past the
    model's failure voltage when that failure is a criterion met on a curve that goes on (electrical
    breakdown, a strength that scatters; loss of tension, where the taut-film equations are continued
    and wrinkling is left out), up to where the equilibrium ends (CURVE_ENDS), held at that angle
    beyond. No kink where the model's failure voltage crosses a level: the fit and the simulated
    world both use it. ``res``: the analysis at these voltages, if already made."""
    V = np.abs(np.ascontiguousarray(voltages, dtype=float).reshape(-1))
    res = res if res is not None else analyse(a, V, material, layers)
    theta = np.array(res.angle, dtype=float)
    past = ~np.isfinite(theta)
    if not past.any():
        return theta
    end = _curve_end(res)
    if end is None:
        theta[past] = res.failure.angle
        return theta
    phi2 = _phi2_along(a, res, material, layers)
    q_end = (end.voltage / a.voltage_scale) ** 2
    d0, d1 = res.failure.lam - res.lambda_1i, end.lam - res.lambda_1i
    for i in np.flatnonzero(past):
        q = (V[i] / a.voltage_scale) ** 2
        if q >= q_end:
            theta[i] = end.angle
            continue
        d = optimize.brentq(lambda x: phi2(x) - q, d0, d1, xtol=1e-16, rtol=1e-15, maxiter=200)
        theta[i] = d * a.angle_scale
    return theta


def curve_past_failure(a: Actuator, material: str = "neo-hookean", layers: str = "uniform",
                       points: int = 1000) -> tuple[np.ndarray, np.ndarray]:
    """Exact points (V, angle) of the intact film's curve from the model's failure to where the
    equilibrium ends (see intact_angles), evenly spaced in δ; empty if the failure ends the curve."""
    res = analyse(a, (), material, layers)
    end = _curve_end(res)
    if end is None:
        return np.empty(0), np.empty(0)
    phi2 = _phi2_along(a, res, material, layers)
    d = np.linspace(res.failure.lam, end.lam, points) - res.lambda_1i
    V = np.sqrt(np.maximum([phi2(x) for x in d], 0.0)) * a.voltage_scale
    return V, d * a.angle_scale


def _curve_end(res: Analysis) -> ModeState | None:
    """Where the intact film's curve ends (the first of CURVE_ENDS), or None if the failure ends it."""
    ends = [res.modes[m] for m in CURVE_ENDS if res.modes[m] is not None] + ([res.end] if res.end else [])
    end = min(ends, key=lambda m: m.lam) if ends else None
    if res.failure_mode in CURVE_ENDS or end is None or end.lam <= res.failure.lam:
        return None
    return end


def curve_end_voltage(a: Actuator, material: str = "neo-hookean", layers: str = "uniform") -> float | None:
    """V where the intact film's equilibrium ends (EMI or the stretch bound) before it fails, else None:
    past it :func:`intact_angles` holds the end's angle, so a level near it is where a fit has a kink."""
    end = _curve_end(analyse(a, (), material, layers))
    return None if end is None else float(end.voltage)


def _phi2_along(a: Actuator, res: Analysis, material: str, layers: str):
    """Φ̃²(δ) on the equilibrium curve, explicit in δ (tier 1-2: δ f(δ)/δ over λ λ2p² S1; tier 3: f/(λ2p² E))."""
    l1, l2 = res.lambda_1i, a.prestretch_circ
    Jm = gent_limit(a) if material == "gent" else 1e300
    if layers == "per-layer":
        from . import layers as pl

        def phi2(d: float) -> float:
            f, E, _, _ = pl.force(d, l1, a.active_layers, a.c, 1.0, a.alpha_k, a.alpha_B, l2, Jm)
            return f / (l2 * l2 * E)
        return phi2

    def phi2u(d: float) -> float:
        return d * gent.f_over_delta(d, l1, a.S0, a.alpha_k, a.alpha_B, l2, Jm) / ((l1 + d) * l2 * l2 * a.S1)
    return phi2u


def gent_limit(a: Actuator) -> float:
    """The actuator's Jm, or the literature default for VHB 4910 when it gives none."""
    return float(a.gent_limit) if a.gent_limit is not None else gent.DEFAULT_GENT_LIMIT


def _gent_lock(a: Actuator, Jm: float) -> float:
    """The Gent film's lock-up stretch, or a clear error if the prestretch alone reaches it."""
    l2 = a.prestretch_circ
    lock = gent.lock_stretch(l2, Jm)
    if not lock > l2 ** -0.5:
        raise InputError(f"actuator.gent_limit: Jm = {Jm:g} is below what the circumferential prestretch "
                         f"{l2:g} already uses (I1 - 3 >= Jm at every stretch)")
    return lock


def _lock_note(l1: float, dc: float, lock: float, Jm: float) -> list[str]:
    """The warning that the film locks before the stretch limit (dc: the uniform film's stretch bound)."""
    if l1 + dc >= lock * (1 - 1e-12):
        return [f"Gent lock-up: the film locks at lambda = {lock:.6g} (I1 - 3 = Jm = {Jm:g}) before the "
                "stretch limit"]
    return []


def _analyse_gent(a: Actuator, V: np.ndarray) -> Analysis:
    if not np.all(np.isfinite(V)):
        raise InputError("voltages: every voltage must be finite")
    Jm = gent_limit(a)
    l2 = a.prestretch_circ
    _gent_lock(a, Jm)
    modes_d, delta = np.empty(len(MODES)), np.empty(V.size)
    vscale, scale = a.voltage_scale, a.angle_scale
    lam1i, u, v, dc, lock, _ = gent.solve(a.S0, a.S1, a.alpha_k, a.alpha_B, l2, a.lambda_free, a.stretch_limit,
                                 a.breakdown_field_tilde, Jm, vscale, V, modes_d, delta)

    def state(dm: float) -> ModeState:
        fo = gent.f_over_delta(dm, lam1i, a.S0, a.alpha_k, a.alpha_B, l2, Jm)
        phi2 = dm * fo / ((lam1i + dm) * l2 * l2 * a.S1)
        return ModeState(math.sqrt(max(phi2, 0.0)) * vscale if dm > 0 else 0.0, lam1i + dm, dm * scale)

    modes = {m: (None if dm != dm else state(dm)) for m, dm in zip(MODES, modes_d.tolist())}
    stack = np.where(np.isnan(modes_d), np.inf, modes_d)
    failure_mode = MODES[int(np.argmin(stack))]
    fail = modes[failure_mode]
    assert fail is not None
    warnings = validity_warnings(a, lam1i, u, v) + _lock_note(lam1i, dc, lock, Jm)
    return Analysis(a, lam1i, lam1i * a.L1, a.alpha_k, a.alpha_B, failure_mode, fail, modes,
                    V, lam1i + delta, delta * scale, warnings)


def _analyse_layers(a: Actuator, V: np.ndarray, material: str, kappa: float) -> Analysis:
    from . import layers as pl
    from .layer_sum import gram_rules

    if material not in MATERIALS:
        raise InputError(f"material must be one of {', '.join(MATERIALS)}, got {material!r}")
    if not np.all(np.isfinite(V)):
        raise InputError("voltages: every voltage must be finite")
    # the rest state is the uniform model's (no bending, no correction), its warnings too
    Jm = gent_limit(a) if material == "gent" else 1e300
    l2 = a.prestretch_circ
    if material == "gent":  # the uniform Gent film's rest state, its warnings and lock-up note, without its curve
        lock = _gent_lock(a, Jm)
        l1, u, v = gent.initial_stretch(a.S0, a.alpha_k, l2, a.lambda_free, Jm)
        warnings = validity_warnings(a, l1, u, v) + _lock_note(l1, min(a.stretch_limit - l1, v, lock - l1), lock, Jm)
    else:
        from .kernel import initial_stretch

        l1, u, v = initial_stretch(a.S0, a.alpha_k, l2, a.lambda_free)
        warnings = validity_warnings(a, l1, u, v)
    modes_d, delta = np.empty(len(MODES)), np.empty(V.size)
    N, c, ak, aB, vscale, ascale = a.active_layers, a.c, a.alpha_k, a.alpha_B, a.voltage_scale, a.angle_scale
    X, W = gram_rules(N + 1)
    geo = pl.criteria_geo(l1, u, N, c, kappa, l2, Jm)
    d_end = pl.solve(l1, u, v, N, c, kappa, a.S1, ak, aB, l2, a.lambda_free, a.stretch_limit, Jm,
                     a.breakdown_field_tilde, vscale, V, modes_d, delta, X, W, geo)

    def state(dm: float) -> ModeState:  # the force by the layer rule: O(1) in N, as the curve's
        f, E, _, _ = pl.force_q(dm, l1, N, c, kappa, ak, aB, l2, Jm, X, W, geo)
        phi2 = f / (l2 * l2 * E) if dm > 0 else 0.0
        return ModeState(math.sqrt(max(phi2, 0.0)) * vscale, l1 + dm, dm * ascale)

    modes = {m: (None if dm != dm else state(dm)) for m, dm in zip(MODES, modes_d.tolist())}
    stack = np.where(np.isnan(modes_d), np.inf, modes_d)
    failure_mode = MODES[int(np.argmin(stack))]
    fail = modes[failure_mode]
    assert fail is not None
    crushed = modes["STRETCH"] is None and d_end > 0  # the curve ends before the stretch limit
    return Analysis(a, l1, l1 * a.L1, ak, aB, failure_mode, fail, modes, V, l1 + delta,
                    delta * ascale, warnings, state(d_end) if crushed else None)


def _margins(a: Actuator, l1: float, material: str, Jm: float) -> tuple[float, float]:
    """u = λ1i − λ2p^-1/2 and v = λf − λ1i of the rest state, without cancellation."""
    if material == "gent":
        _, u, v = gent.initial_stretch(a.S0, a.alpha_k, a.prestretch_circ, a.lambda_free, Jm)
        return u, v
    from .kernel import initial_stretch

    _, u, v = initial_stretch(a.S0, a.alpha_k, a.prestretch_circ, a.lambda_free)
    return u, v


def equilibrium_states(a: Actuator, voltages) -> dict[str, np.ndarray]:
    """Full state at each voltage: λ, angle, charges (C), true field (V/m), film stresses (Pa).

    ``charge_layer1`` is the paper's Q (one electrode of the first active layer); ``charge`` is the
    total over the N active layers, Q·S1, what the amplifier delivers.

    NaN where the voltage is at or beyond failure.
    """
    res = analyse(a, voltages)
    eq = Equilibrium(Design.from_actuator(a))
    delta = res.angle / a.angle_scale  # δ = λ − λ1i without cancellation
    D2 = np.where(np.isnan(delta), np.nan, eq.charge_tilde_sq(np.nan_to_num(delta)))
    Dt = np.sqrt(D2)
    Q = Dt * math.sqrt(a.permittivity * a.shear_modulus) * a.L1 * a.L2
    lam, l2 = res.lam, a.prestretch_circ
    field = np.abs(res.voltages) * lam * l2 / a.film_thickness
    eps_E2 = D2 / (lam**2 * l2**2)  # ε E² / μ
    s1 = a.shear_modulus * (lam**2 - lam**-2 * l2**-2 - eps_E2)
    s2 = a.shear_modulus * (l2**2 - lam**-2 * l2**-2 - eps_E2)
    return {"lambda": lam, "angle": res.angle, "charge_layer1": Q, "charge": Q * a.S1, "field": field,
            "stress_long": s1,
            "stress_circ": s2}
