"""A vectorised, bracketed Newton solver: the one root finder the model needs.

Each problem in the model is a scalar equation with a known sign change on a known bracket, so a
Newton step that stays inside the bracket is taken and anything else falls back to bisection
(geometric bisection when the bracket spans decades, so that tiny roots keep their relative
accuracy). Converged elements drop out of the working set, so a few hard elements do not make a
million easy ones iterate.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

Residual = Callable[[np.ndarray, np.ndarray | None], tuple[np.ndarray, np.ndarray]]

REL_TOL = 4e-16


def take(a: np.ndarray | float, idx: np.ndarray | None) -> np.ndarray | float:
    """Index a per-element array by the working set; scalars and size-1 arrays broadcast."""
    if idx is None or np.ndim(a) == 0 or np.size(a) == 1:
        return a
    return a[idx]


def bracketed_newton(residual: Residual, lo: np.ndarray, hi: np.ndarray, x0: np.ndarray,
                     max_iter: int = 300) -> np.ndarray:
    """Solve residual(x) = 0 for each element, given residual(lo) < 0 <= residual(hi).

    ``residual(x, idx)`` returns (r, dr/dx) for the elements ``idx`` of the problem (None: all).
    Returns x with |Δx| <= REL_TOL·|x| at the last step (or a collapsed bracket).
    """
    x = np.array(x0, dtype=float, copy=True).reshape(-1)
    lo = np.broadcast_to(np.asarray(lo, dtype=float), x.shape).copy()
    hi = np.broadcast_to(np.asarray(hi, dtype=float), x.shape).copy()
    active = np.arange(x.size)
    first = True
    for _ in range(max_iter):
        if active.size == 0:
            break
        idx = None if first else active
        xa, la, ha = x[active], lo[active], hi[active]
        r, dr = residual(xa, idx)
        first = False
        r = np.broadcast_to(r, xa.shape)
        dr = np.broadcast_to(dr, xa.shape)
        neg = r < 0
        la = np.where(neg, xa, la)
        ha = np.where(neg, ha, xa)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            xn = xa - r / dr
            ok = np.isfinite(xn) & (xn >= la) & (xn <= ha)
            geometric = (la > 0) & (ha > 1e3 * la)
            mid = np.where(geometric, np.sqrt(la * ha), 0.5 * (la + ha))
        xn = np.where(r == 0, xa, np.where(ok, xn, mid))
        done = (r == 0) | (np.abs(xn - xa) <= REL_TOL * np.abs(xn)) | (ha - la <= REL_TOL * np.abs(ha))
        x[active], lo[active], hi[active] = xn, la, ha
        active = active[~done]
    return x
