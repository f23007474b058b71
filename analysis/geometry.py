"""Bending angle from a laser reading: the exact constant-curvature inversion, and its uncertainty.

Geometry (docs/model.md, notes): the actuator is clamped with its tangent along the rest axis and
bends into a circular arc; the inactive (concave) side keeps its length La (λ′1b = λ1i). A beam
fixed in the lab at distance x from the clamp, perpendicular to the rest axis, sees the surface
move by δ (zeroed on the 0 V reading, positive in the bending direction). The surface is then a
circle through the rest point, tangent there, of radius R_s = (x² + δ²)/(2δ). The spring axis is
offset from the surface by the outer radius r, so

    spot on the active (convex) side:   θ = La / (R_s − 2r) = 2 La δ / (x² + δ² − 4 r δ)
    spot on the inactive (concave) side: θ = La / R_s       = 2 La δ / (x² + δ²)

both smooth through δ = 0. The small-angle shortcut is θ ≈ 2 La δ / x². The spot has left the
facing surface when the arc no longer reaches x (the paper moves the spot from the tip to mid-length
for that reason), or when the body's end face lies between it and the sensor: on the concave side
the beam meets the end face just past the inner arc's tip at any angle, and hides the arc once
θ > 90°. :func:`beam_hit` intersects the beam with the whole outline (both surfaces, both branches
of each circle, the end face) and says which part it met first; a reading is trusted only when
inverting it and casting the beam again lands on the facing arc at the same reading.
"""

from __future__ import annotations

from dataclasses import dataclass

import math

import numpy as np
from numba import njit

from .errors import InputError


@dataclass(frozen=True)
class Spot:
    """Where the laser looks: distance x from the clamp (m), on which surface, with what sign."""

    surface: str = "active"  # "active" (convex side) or "inactive" (concave side)
    sign: float = 1.0  # +1 if the reading grows as the actuator bends away from the sensor


def angle_from_deflection(delta, x, length: float, radius: float, surface: str = "active") -> np.ndarray:
    """Exact bending angle (rad) from surface deflections δ (m) seen at distances x (m)."""
    d = np.asarray(delta, dtype=float)
    x = np.asarray(x, dtype=float)
    if surface == "active":
        den = x * x + d * d - 4.0 * radius * d
    elif surface == "inactive":
        den = x * x + d * d
    else:
        raise InputError(f"surface must be 'active' or 'inactive', got {surface!r}")
    with np.errstate(divide="ignore", invalid="ignore"):
        theta = 2.0 * length * d / den
    return np.where(den > 0, theta, np.nan)


def small_angle(delta, x, length: float) -> np.ndarray:
    """The shortcut 2 La δ / x² (ignores the surface offset and the arc's geometry)."""
    return 2.0 * length * np.asarray(delta, float) / np.asarray(x, float) ** 2


ARC, END_FACE, OTHER, MISS = 0, 1, 2, 3
"""What the beam meets first: the facing arc (a trusted reading), the end face, another part of the
outline (the far surface, or the arc's far branch once it curls past 90°), or nothing."""


def beam_hit(theta, x, length: float, radius: float, surface: str = "active") -> tuple[np.ndarray, np.ndarray]:
    """(δ, part): the first point of the bent actuator's outline that a beam at distance x from the
    clamp meets, coming from the sensor's side, as a displacement from the facing surface's rest
    position (m, positive in the bending direction; NaN where the beam misses), and which part it is.

    The outline in the bending plane: the facing and far surfaces (circles of radius R ± r about
    the centre of curvature, R = La/θ + r, each over polar angles 0..θ, both branches of each), and
    the flat end face at polar angle θ. Closed form; the facing arc's δ = ρ s²/(1 + c) is free of
    cancellation at small angles.
    """
    th, x = np.broadcast_arrays(np.asarray(theta, float), np.asarray(x, float))
    r = radius
    act = surface != "inactive"
    if surface not in ("active", "inactive"):
        raise InputError(f"surface must be 'active' or 'inactive', got {surface!r}")
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        bent = th > 1e-12
        R = np.where(bent, length / np.where(bent, th, 1.0) + r, np.inf)
        rho_f = R + r if act else R - r  # the facing surface's radius
        cands = []  # (δ, part), δ = (facing rest height + R) − ρ cos φ
        for rho, facing in ((R + r, act), (R - r, not act)):
            s = x / rho
            reach = s <= 1.0
            c = np.sqrt(np.maximum(1.0 - s * s, 0.0))
            near = np.arcsin(np.clip(s, 0.0, 1.0)) <= th
            far = np.pi - np.arcsin(np.clip(s, 0.0, 1.0)) <= th
            d1 = rho * s * s / (1.0 + c) + (rho_f - rho) if facing else rho_f - rho * c
            cands.append((np.where(reach & near, d1, np.nan), ARC if facing else OTHER))
            cands.append((np.where(reach & far, rho_f + rho * c, np.nan), OTHER))
        st = np.sin(th)
        rc = x / st
        on_face = (st > 0) & (rc >= R - r) & (rc <= R + r)
        cands.append((np.where(on_face, rho_f - rc * np.cos(th), np.nan), END_FACE))
        D = np.stack([c[0] for c in cands])
        parts = np.array([c[1] for c in cands])
        # the sensor above the active side meets the highest point (least δ); below the concave side,
        # the lowest (greatest δ)
        key = np.where(np.isnan(D), np.inf if act else -np.inf, D)
        k = np.argmin(key, axis=0) if act else np.argmax(key, axis=0)
        d = np.take_along_axis(D, k[None], 0)[0]
        part = np.where(np.isnan(d), MISS, parts[k])
        flat_on = x <= length
        d = np.where(bent, d, np.where(flat_on, 0.0, np.nan))
        part = np.where(bent, part, np.where(flat_on, ARC, MISS))
    return d, part


def reading_on_arc(delta, x, theta, length: float, radius: float, surface: str = "active",
                   rel_tol: float = 1e-7) -> np.ndarray:
    """True where a reading δ at x, inverted to θ, is a reading of the facing arc: the beam cast at
    that θ meets the facing arc first, at the same δ. End-face hits and far-branch hits fail it. A
    slightly negative θ (noise about the 0 V zero) is a reading of the straight actuator where x is
    within its length."""
    d = np.asarray(delta, float)
    th = np.asarray(theta, float)
    x = np.asarray(x, float)
    ok = np.isfinite(th) & np.isfinite(d)
    d2, part = beam_hit(np.where(ok & (th > 0), th, 0.0), x, length, radius, surface)
    with np.errstate(invalid="ignore"):
        same = np.abs(d2 - d) <= 1e-12 + rel_tol * np.maximum(np.abs(d), np.abs(x))
    return ok & np.where(th > 0, (part == ARC) & same, x <= length)


def angle_sigma(delta, x, length: float, radius: float, surface: str, sigma_delta: float,
                sigma_x: float) -> np.ndarray:
    """1σ of the angle from the reading's noise/resolution and the distance's uncertainty (first order)."""
    d = np.asarray(delta, float)
    x = np.asarray(x, float)
    hd = 1e-9 + 1e-6 * np.abs(d)
    hx = 1e-9 + 1e-6 * np.abs(x)
    f = angle_from_deflection
    dth_dd = (f(d + hd, x, length, radius, surface) - f(d - hd, x, length, radius, surface)) / (2 * hd)
    dth_dx = (f(d, x + hx, length, radius, surface) - f(d, x - hx, length, radius, surface)) / (2 * hx)
    return np.sqrt((dth_dd * sigma_delta) ** 2 + (dth_dx * sigma_x) ** 2)


@dataclass(frozen=True)
class AngleSeries:
    """Per-sample angles of a run: value, 1σ, and whether each sample is usable."""

    angle: np.ndarray  # rad (NaN where not usable)
    sigma: np.ndarray  # rad
    valid: np.ndarray  # bool
    off_actuator: np.ndarray  # bool: the spot had left the actuator
    zero: float  # the 0 V reading subtracted (m)


def angles_from_run(displacement, laser_distance, command, length: float, radius: float, spot: Spot = Spot(),
                    sigma_reading: float = 1e-6, sigma_distance: float = 0.2e-3) -> AngleSeries:
    """Angles for every sample: zeroed on the 0 V readings, each sample at its own spot distance,
    so segments where the laser was moved stitch into one curve."""
    disp = np.asarray(displacement, float)
    x = np.asarray(laser_distance, float)
    cmd = np.asarray(command, float)
    base = np.isfinite(disp) & (np.abs(cmd) < 1.0)
    if not np.any(base):
        raise InputError("no valid 0 V readings to zero the laser on")
    zero = float(np.median(disp[base]))
    d = spot.sign * (disp - zero)
    theta = angle_from_deflection(d, x, length, radius, spot.surface)
    on = reading_on_arc(d, x, theta, length, radius, spot.surface) & np.isfinite(x)
    on &= ~_after_leaving(on, np.isfinite(d), x, cmd)
    valid = np.isfinite(theta) & on
    sig = angle_sigma(d, x, length, radius, spot.surface, sigma_reading, sigma_distance)
    return AngleSeries(np.where(valid, theta, np.nan), np.where(valid, sig, np.nan), valid,
                       np.isfinite(d) & ~on, zero)


def _after_leaving(on, seen, x, cmd) -> np.ndarray:
    """Samples at or above the |command| at which the spot first left the facing arc at this spot
    distance. Bending grows with |V|, and once the spot has left the arc it does not come back while
    it grows, yet a reading of the far branch can mimic an arc reading at a smaller angle; so
    everything at that distance from there on up is left out."""
    out = np.zeros(on.shape, dtype=bool)
    a = np.abs(cmd)
    for dist in np.unique(x[np.isfinite(x)]):
        at = x == dist
        left = np.flatnonzero(at & seen & ~on)
        if left.size:
            first = left[0]
            out |= at & (np.arange(on.size) > first) & (a >= a[first])
    return out


def deflection(theta, x, length: float, radius: float, surface: str = "active",
               flag: bool = True) -> tuple[np.ndarray, np.ndarray | None]:
    """The forward chain's last step: (δ, on_arc) where a beam at distance x from the clamp meets the
    bent surface, as that surface's displacement from rest (m, positive in the bending direction).

    The inverse of :func:`angle_from_deflection` on the arc. Where the beam would meet the end face,
    the far side or nothing first (``on_arc`` false, from :func:`beam_hit`), δ stays on the facing
    arc where that reaches x and continues along the tip's tangent beyond, so a fit's objective
    stays continuous; such points are flagged, never trusted. ``flag`` False: δ only (on_arc None),
    without the ray cast (a fit's objective evaluates δ thousands of times and flags once).
    """
    th = np.asarray(theta, float)
    x = np.asarray(x, float)
    th, x = np.broadcast_arrays(th, x)
    on = beam_hit(th, x, length, radius, surface)[1] == ARC if flag else None
    d = np.empty(th.shape)
    _surface_displacement(np.ascontiguousarray(th).reshape(-1), np.ascontiguousarray(x).reshape(-1),
                          float(length), float(radius), surface == "inactive", d.reshape(-1))
    return d, (np.where(np.abs(th) > 1e-12, on, x <= length) if flag else None)


@njit(cache=True, error_model="numpy")
def _surface_displacement(th, x, length, r, inactive, out):  # pragma: no cover - compiled
    """δ of :func:`deflection`, point by point (a fit evaluates it thousands of times on a few dozen
    points, where numpy's per-call overhead was most of its cost)."""
    for i in range(th.size):
        t, xi = th[i], x[i]
        if not abs(t) > 1e-12:  # at rest (and a NaN angle, as the array form had it)
            out[i] = 0.0
            continue
        R_in = length / t
        R = R_in + r
        rho = R_in if inactive else R + r
        y_rest = -r if inactive else r
        s = xi / rho
        c = math.sqrt(max(1.0 - s * s, 0.0))
        if s <= 1.0 and math.asin(min(max(s, 0.0), 1.0)) <= t:  # the facing arc reaches x
            out[i] = rho * s * s / (1.0 + c)
        else:  # the tip: end of the arc at angle t, and its tangent line beyond
            xe, ye = rho * math.sin(t), -R + rho * math.cos(t)
            out[i] = y_rest - (ye - math.tan(min(t, 1.5)) * (xi - xe))
