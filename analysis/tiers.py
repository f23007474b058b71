"""Which model tier a scene needs: each tier's predicted readings against the richest's on the scene's
own readings, and the cheapest whose difference the fit cannot see.

Each tier's reading comes from its own angle through the geometry with its own rest length (a Gent
film's La differs from the neo-Hookean one). The difference, in units of each reading's σ, is a vector
e over the scene; a least-squares fit that uses the cheaper tier in place of the richest is biased,
in any fitted quantity, by at most ‖e‖₂ of that quantity's own σ (Cauchy-Schwarz on the linearised
estimator), so a tier is good enough when ‖e‖₂ ≤ 1; one reading at a time would not bound it (17
readings each 0.9 σ off in one direction move a parameter by several σ). "Cheapest" is the order of
TIERS, each of which adds physics and cost; the measured time is reported, not used (timer noise on
a loaded machine reversed it).

A scene is what a run reads: the voltage, time and spot distance of each reading, the laser's 1σ
for it, and the voltage history (tier 4 has memory). The richest model is Gent, per layer,
viscoelastic: every layer and half with its own stretch and its own branch states (tier 3 with
tier 4). The resolution of a reading, as an angle, is the laser's σ over the
reading's sensitivity to the angle at that spot (d reading/dθ from the exact outline).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from .curve import analyse
from .dynamics import Viscoelastic, angles_at
from .geometry import deflection

TIERS = (("neo-hookean", "uniform", "equilibrium"), ("gent", "uniform", "equilibrium"),
         ("neo-hookean", "per-layer", "equilibrium"), ("gent", "per-layer", "equilibrium"),
         ("neo-hookean", "uniform", "viscoelastic"), ("gent", "uniform", "viscoelastic"),
         ("neo-hookean", "per-layer", "viscoelastic"), ("gent", "per-layer", "viscoelastic"))
"""Every tier `lab model` and `lab fit` can run: (material, layers, dynamics), the richest last."""
RICHEST = TIERS[-1]


@dataclass(frozen=True)
class Scene:
    volts: np.ndarray  # V per reading
    times: np.ndarray  # s per reading
    drive: tuple[np.ndarray, np.ndarray]  # (s, V) the voltage history, piecewise linear
    distance: np.ndarray  # m, the spot's distance from the clamp per reading
    sigma: np.ndarray  # m, the laser's 1σ per reading
    surface: str = "active"


def tier_angles(a, scene: Scene, tier: tuple[str, str, str], v: Viscoelastic) -> np.ndarray:
    """The tier's angle (rad) at each reading; NaN where its film has failed."""
    material, layers, dynamics = tier
    res = analyse(a, scene.volts, material, layers)
    if dynamics == "equilibrium":
        return res.angle
    th, _ = angles_at(a, v, scene.times, scene.drive[0], scene.drive[1], material, rtol=1e-9, breakdown=False,
                      layers=layers)
    return np.where(np.isfinite(res.angle), th, np.nan)


def tier_length(a, tier: tuple[str, str, str]) -> float:
    """The tier's own rest length La (m): its material's and layers' analysis at 0 V."""
    return float(analyse(a, (), tier[0], tier[1]).length)


def tier_readings(a, scene: Scene, tier: tuple[str, str, str], theta: np.ndarray) -> np.ndarray:
    """The reading (m, deflection at each spot) the tier predicts for its angles, with its own La."""
    th = np.where(np.isfinite(theta), theta, np.nan)
    d, _ = deflection(np.where(np.isfinite(th), th, 0.0), scene.distance, tier_length(a, tier),
                      a.spring_outer_radius, scene.surface)
    return np.where(np.isfinite(th), d, np.nan)


def resolution(a, scene: Scene, theta: np.ndarray) -> np.ndarray:
    """The smallest angle change (rad) each reading resolves: laser σ / |d reading/dθ| there."""
    La = analyse(a).length
    h = 1e-6
    th = np.where(np.isfinite(theta), theta, 0.0)
    up, _ = deflection(th + h, scene.distance, La, a.spring_outer_radius, scene.surface)
    dn, _ = deflection(np.maximum(th - h, 0.0), scene.distance, La, a.spring_outer_radius, scene.surface)
    slope = np.abs(up - dn) / (th + h - np.maximum(th - h, 0.0))
    with np.errstate(divide="ignore"):
        return np.where(slope > 0, scene.sigma / slope, np.inf)


def _timed(fn, repeats: int = 3) -> tuple[np.ndarray, float]:
    fn()  # compiled kernels load on the first call: not the tier's cost
    best, out = math.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def choose(a, scene: Scene, v: Viscoelastic | None = None) -> dict:
    """Every tier's predicted readings against the richest's on this scene, in the readings' σ: the
    largest (``error_over_resolution``) and the bound on a fit's bias (``bias_bound_sigma``, ‖e‖₂);
    the chosen tier is the first of TIERS with the bound ≤ 1 and no reading where one has failed and
    the other not (an error no σ covers)."""
    from .errors import InputError

    v = v or Viscoelastic()
    rows, refused = {}, {}
    for tier in TIERS:
        try:
            th, cost = _timed(lambda t=tier: tier_angles(a, scene, t, v))
            rows[tier] = (th, cost, tier_readings(a, scene, tier, th))
        except InputError as exc:  # e.g. a Gent film whose default Jm the prestretch alone exceeds
            refused[tier] = str(exc)
    if not rows:
        raise InputError("no model tier can describe this actuator: " + "; ".join(sorted(set(refused.values()))))
    reference = [t for t in TIERS if t in rows][-1]  # the richest that applies
    rich, _, rich_read = rows[reference]
    res_angle = resolution(a, scene, rich)
    out = [{"material": t[0], "layers": t[1], "dynamics": t[2], "applicable": False, "why": why}
           for t, why in refused.items()]
    for tier, (th, cost, read) in rows.items():
        both = np.isfinite(th) & np.isfinite(rich)
        one = np.isfinite(th) != np.isfinite(rich)
        e = (read - rich_read)[both] / scene.sigma[both]
        out.append({"material": tier[0], "layers": tier[1], "dynamics": tier[2], "applicable": True,
                    "seconds": cost, "rest_length": tier_length(a, tier),
                    "angle_error_max": float(np.max(np.abs(th - rich)[both])) if np.any(both) else 0.0,
                    "error_over_resolution": None if np.any(one) else float(np.max(np.abs(e), initial=0.0)),
                    "bias_bound_sigma": None if np.any(one) else float(np.sqrt(np.sum(e * e))),
                    "readings_failed_in_one_only": int(np.count_nonzero(one))})  # None: they fail apart
    out.sort(key=lambda r: TIERS.index((r["material"], r["layers"], r["dynamics"])))
    ok = [r for r in out if r["applicable"] and r["bias_bound_sigma"] is not None and r["bias_bound_sigma"] <= 1.0]
    chosen = ok[0] if ok else None  # TIERS is in order of cost
    finite = res_angle[np.isfinite(res_angle)]
    return {"tiers": out, "chosen": chosen,
            "resolution_angle": {"min": float(finite.min()) if finite.size else None,
                                 "median": float(np.median(finite)) if finite.size else None},
            "richest": ("Gent per layer, viscoelastic (each layer and half its own stretch and branch states)"
                        if reference == RICHEST else f"{', '.join(reference)} (the richest tier that applies)"),
            "branches": {"modulus_ratio": list(v.modulus_ratio), "relaxation_time": list(v.relaxation_time)},
            "units": {"seconds": "s", "angle_error_max": "rad", "resolution_angle": "rad", "rest_length": "m",
                      "error_over_resolution": "reading σ", "bias_bound_sigma": "σ of any fitted quantity"}}
