"""Which model tier a scene needs: each tier's angle error against the richest on the scene's own
readings, its measured cost, and the cheapest whose error the measurement cannot resolve.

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
    """Every tier's error against the richest and cost on this scene, and the cheapest whose error is
    within the resolution at every reading (a reading where one has failed and the other not is an
    error no resolution covers)."""
    v = v or Viscoelastic()
    rows = {}
    for tier in TIERS:
        th, cost = _timed(lambda t=tier: tier_angles(a, scene, t, v))
        rows[tier] = (th, cost)
    rich = rows[RICHEST][0]
    res_angle = resolution(a, scene, rich)
    out = []
    for tier, (th, cost) in rows.items():
        both = np.isfinite(th) & np.isfinite(rich)
        one = np.isfinite(th) != np.isfinite(rich)
        d = np.abs(th - rich)
        err = float(np.max(d[both])) if np.any(both) else 0.0
        ratio = float(np.max(d[both] / res_angle[both])) if np.any(both) else 0.0
        out.append({"material": tier[0], "layers": tier[1], "dynamics": tier[2], "seconds": cost,
                    "angle_error_max": err, "error_over_resolution": None if np.any(one) else ratio,
                    "readings_failed_in_one_only": int(np.count_nonzero(one))})  # None: they fail apart
    ok = [r for r in out if r["error_over_resolution"] is not None and r["error_over_resolution"] <= 1.0]
    chosen = min(ok, key=lambda r: r["seconds"]) if ok else None
    finite = res_angle[np.isfinite(res_angle)]
    return {"tiers": out, "chosen": chosen,
            "resolution_angle": {"min": float(finite.min()) if finite.size else None,
                                 "median": float(np.median(finite)) if finite.size else None},
            "richest": "Gent per layer, viscoelastic (each layer and half its own stretch and branch states)",
            "branches": {"modulus_ratio": list(v.modulus_ratio), "relaxation_time": list(v.relaxation_time)},
            "units": {"seconds": "s", "angle_error_max": "rad", "resolution_angle": "rad"}}
