"""Dormand–Prince 8(5,3) with its 7th-order dense output (Hairer's DOP853), compiled: tier 4's integrator.

Against the 5(4) pair it replaced, on the richest model under the 0–6 kV, 20 Hz drive at rtol 1e-10:
377 steps a simulated second for 7.3e-10 rad against the independent Radau integration, instead of
3,898 for 6.5e-9 (the tests of analysis.dynamics hold it to 1e-8; `bench/tier_scenes.py` times it).
The tableau is SciPy's (`scipy.integrate._ivp.dop853_coefficients`, the same numbers as Hairer's
Fortran), read once here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit
from scipy.integrate._ivp import dop853_coefficients as _dop

_S = _dop.N_STAGES  # 12
A = np.ascontiguousarray(_dop.A, dtype=float)  # 16 × 16: the 12 stages, B as row 12, the 3 extra stages
C = np.ascontiguousarray(_dop.C, dtype=float)
B = np.ascontiguousarray(_dop.B, dtype=float)
E3 = np.ascontiguousarray(_dop.E3, dtype=float)
E5 = np.ascontiguousarray(_dop.E5, dtype=float)
D = np.ascontiguousarray(_dop.D, dtype=float)  # 4 × 16: the dense output's higher terms


@njit(cache=True, error_model="numpy", inline="always")
def stage(K, s, y, yt, h, n):
    """yt = y + h Σ_{m<s} A[s, m] K[m]."""
    for i in range(n):
        acc = 0.0
        for m in range(s):
            acc += A[s, m] * K[m, i]
        yt[i] = y[i] + h * acc


@njit(cache=True, error_model="numpy", inline="always")
def error_norm(K, h, y, yn, atol, rtol, n_err):
    """Hairer's combined estimate: |h| ‖e5‖² / √(n (‖e5‖² + 0.01 ‖e3‖²)), each component over
    atol + rtol·max(|y|, |y_new|), over the first n_err components."""
    e5 = 0.0
    e3 = 0.0
    for i in range(n_err):
        a5 = 0.0
        a3 = 0.0
        for m in range(_S + 1):
            a5 += E5[m] * K[m, i]
            a3 += E3[m] * K[m, i]
        sc = atol[i] + rtol * max(abs(y[i]), abs(yn[i]))
        e5 += (a5 / sc) ** 2
        e3 += (a3 / sc) ** 2
    if e5 == 0.0 and e3 == 0.0:
        return 0.0
    return abs(h) * e5 / math.sqrt((e5 + 0.01 * e3) * n_err)


@njit(cache=True, error_model="numpy", inline="always")
def dense(F, y_old, x, out, n):
    """The 7th-order interpolant at x = (t − t_old)/h in [0, 1]: Hairer's nested form."""
    for i in range(n):
        acc = 0.0
        for r in range(6, -1, -1):
            acc += F[r, i]
            acc *= x if (6 - r) % 2 == 0 else 1.0 - x
        out[i] = acc + y_old[i]


@njit(cache=True, error_model="numpy", inline="always")
def dense_coefficients(K, F, y_old, y_new, h, n):
    """F (7 × n) from the stages (K rows 0..15, the extra stages already in rows 13..15)."""
    for i in range(n):
        dy = y_new[i] - y_old[i]
        F[0, i] = dy
        F[1, i] = h * K[0, i] - dy
        F[2, i] = 2.0 * dy - h * (K[_S, i] + K[0, i])
        for r in range(4):
            acc = 0.0
            for m in range(16):
                acc += D[r, m] * K[m, i]
            F[3 + r, i] = h * acc
