"""The scan that finds where a criterion's margin first turns non-negative along the curve, for the
tiers whose criteria are not polynomials (Gent, per layer), then bisection to an ulp.

Each tier keeps its own short loop over these (numba cannot cache a function that takes another as
an argument, and an uncached kernel would compile again on every start).
"""

from __future__ import annotations

import math

from numba import njit

SCAN = 256  # 127 points geometric from 1e-12·δc, then 129 uniform up to δc
BISECTIONS = 200


@njit(cache=True, error_model="numpy")
def scan_point(j, dc):
    """The j-th scan point (1 ≤ j ≤ SCAN) on (0, δc]: dense near 0, where small voltages live."""
    half = SCAN // 2
    if j < half:
        return dc * 10.0 ** (-12.0 + 12.0 * j / half)
    return dc * (j - half + 1) / (half + 1)


@njit(cache=True, error_model="numpy")
def midpoint(lo, hi):
    """Bisection's next point: geometric while the bracket spans decades (tiny roots keep their
    relative accuracy), arithmetic otherwise."""
    return math.sqrt(lo * hi) if (lo > 0.0 and hi > 1e3 * lo) else 0.5 * (lo + hi)


@njit(cache=True, error_model="numpy")
def converged(lo, hi):
    """The bracket is an ulp or two wide: no double lies strictly between its ends, or it is within 1e-16.
    (1e-16 alone is below an ulp at every magnitude, so it never held and every bisection ran BISECTIONS.)"""
    m = 0.5 * (lo + hi)
    return hi - lo <= 1e-16 * hi or m <= lo or m >= hi
