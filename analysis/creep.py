"""Creep under a held voltage: how a reading drifts over each hold, with an honest σ on the drift."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .held import settled


@dataclass(frozen=True)
class HoldCreep:
    level: float  # V held
    n_points: int
    start: float  # the reading at the start of the hold, once settled (fitted line at that time)
    end: float  # the fitted line at the end of the hold
    rate: float  # drift per second (the slope)
    rate_sigma: float  # its 1σ, from the residual scatter
    duration: float  # s between the first and last settled sample


def hold_creep(time, value, segment, level_of_segment: dict[int, float], settle: float = 0.2,
               min_points: int = 5, command=None) -> list[HoldCreep]:
    """Per hold segment: a least-squares line through the valid readings after the first ``settle``
    fraction of the hold (the step response, not creep). Units follow ``value`` (m or rad). With
    ``command`` (V), readings where it is not the level (a finite piece's dips) are left out, and each
    stretch between dips loses its first ``settle`` too (:mod:`analysis.held`)."""
    t, x, seg = (np.asarray(v) for v in (time, value, segment))
    out = []
    for k, level in sorted(level_of_segment.items()):
        idx = np.flatnonzero(seg == k)
        idx = idx[int(idx.size * settle):] if command is None else settled(idx, command, level, settle)
        idx = idx[np.isfinite(x[idx])]
        if idx.size < min_points:
            continue
        tt, xx = t[idx], x[idx]
        tm = tt.mean()
        A = np.vstack([tt - tm, np.ones_like(tt)]).T
        coef, *_ = np.linalg.lstsq(A, xx, rcond=None)
        resid = xx - A @ coef
        s2 = float(resid @ resid) / max(idx.size - 2, 1)
        sxx = float(np.sum((tt - tm) ** 2))
        sigma = math.sqrt(s2 / sxx) if sxx > 0 else math.inf
        start = float(coef[1] + coef[0] * (tt[0] - tm))
        end = float(coef[1] + coef[0] * (tt[-1] - tm))
        out.append(HoldCreep(float(level), int(idx.size), start, end, float(coef[0]), sigma, float(tt[-1] - tt[0])))
    return out
