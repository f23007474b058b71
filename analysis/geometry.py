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
actuator when the arc no longer reaches x: x > R_s or asin(x / R_s) > θ (the paper moves the spot
from the tip to mid-length for that reason).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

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


def spot_on_actuator(delta, x, theta) -> np.ndarray:
    """True where the beam still meets the arc (x within the surface circle and the arc's extent)."""
    d = np.asarray(delta, float)
    x = np.asarray(x, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        rs = np.where(np.abs(d) > 0, (x * x + d * d) / (2.0 * np.abs(d)), np.inf)
        phi = np.arcsin(np.clip(x / rs, -1.0, 1.0))
    return (x <= rs) & (phi <= np.abs(np.asarray(theta, float)) + 1e-12) | (np.abs(d) == 0)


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
    on = spot_on_actuator(d, x, theta)
    valid = np.isfinite(theta) & np.isfinite(x) & on
    sig = angle_sigma(d, x, length, radius, spot.surface, sigma_reading, sigma_distance)
    return AngleSeries(np.where(valid, theta, np.nan), np.where(valid, sig, np.nan), valid,
                       np.isfinite(d) & ~on, zero)


def deflection(theta, x, length: float, radius: float, surface: str = "active") -> tuple[np.ndarray, np.ndarray]:
    """The forward chain's last step: (δ, on_arc) where a beam at distance x from the clamp meets the
    bent surface, as that surface's displacement from rest (m, positive in the bending direction).

    The inverse of :func:`angle_from_deflection` on the arc. Past the arc's end (``on_arc`` false:
    the beam would meet the end cap or miss) δ continues along the tip's tangent, so a fit's
    objective stays continuous; such points are flagged, never trusted.
    """
    th = np.asarray(theta, float)
    x = np.asarray(x, float)
    th, x = np.broadcast_arrays(th, x)
    r = radius
    with np.errstate(divide="ignore", invalid="ignore"):
        R_in = np.where(np.abs(th) > 1e-12, length / th, np.inf)
        R = R_in + r
        rho = R_in if surface == "inactive" else R + r
        y_rest = -r if surface == "inactive" else r
        phi = np.arcsin(np.clip(x / rho, -1.0, 1.0))
        on = (x <= rho) & (phi <= th + 1e-15)
        y_arc = -R + np.sqrt(np.maximum(rho * rho - x * x, 0.0))
        # the tip: end of the arc at angle th, and its tangent line beyond
        xe, ye = rho * np.sin(th), -R + rho * np.cos(th)
        y_line = ye - np.tan(np.minimum(th, 1.5)) * (x - xe)
        y = np.where(on, y_arc, y_line)
        d = np.where(np.abs(th) > 1e-12, y_rest - y, 0.0)
    on = np.where(np.abs(th) > 1e-12, on, x <= length)
    return d, on
