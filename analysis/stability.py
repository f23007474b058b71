"""A generic electromechanical-instability finder: the peak of a voltage–stretch curve.

The spring-roll model has its EMI point in closed form (:func:`analysis.model.emi_stretch`); this
finder serves film models without one, and is checked on the classic free equal-biaxial film.
"""

from __future__ import annotations

from typing import Callable

import numpy as np
from scipy.optimize import minimize_scalar


def curve_peak(voltage: Callable[[float], float], lo: float, hi: float, grid: int = 256) -> tuple[float, float]:
    """(λ, Φ) at the maximum of voltage(λ) on [lo, hi]: a grid bracket, then a bounded Brent search."""
    lam = np.linspace(lo, hi, grid)
    vals = np.array([voltage(x) for x in lam])
    i = int(np.nanargmax(vals))
    a, b = lam[max(i - 1, 0)], lam[min(i + 1, grid - 1)]
    res = minimize_scalar(lambda x: -voltage(x), bounds=(a, b), method="bounded",
                          options={"xatol": 1e-12 * max(abs(a), 1.0)})
    return float(res.x), float(-res.fun)


def free_equibiaxial_voltage(lam: float) -> float:
    """Φ̃ of a free neo-Hookean ideal dielectric film under equal-biaxial stretch: √(λ⁻² − λ⁻⁸)."""
    return float(np.sqrt(lam**-2 - lam**-8))
