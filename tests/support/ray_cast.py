"""A brute-force reference for the laser geometry: the bent surface as a dense polyline."""

from __future__ import annotations

import numpy as np


def ray_cast(theta: float, x: float, La: float, r: float, surface: str, n: int = 200_001) -> float | None:
    """Brute force: sample the bent surface as a dense polyline, find where the vertical line at x
    crosses it, and return the surface's displacement there (None if it never reaches x)."""
    if theta == 0:
        return 0.0
    R = La / theta + r  # the inactive side keeps its length La
    rho = R - r if surface == "inactive" else R + r
    phi = np.linspace(0.0, theta, n)
    px = rho * np.sin(phi)
    py = -R + rho * np.cos(phi)
    if px.max() < x:
        return None
    k = int(np.argmax(px >= x))  # the first crossing from the clamp
    t = (x - px[k - 1]) / (px[k] - px[k - 1])
    y = py[k - 1] + t * (py[k] - py[k - 1])
    return (-r if surface == "inactive" else r) - y
