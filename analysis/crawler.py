"""Crawling speed from position against time, per drive frequency."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class CrawlSpeed:
    frequency: float  # Hz
    speed: float  # m/s
    speed_sigma: float  # m/s (from the fit residuals)
    stride: float  # m per cycle
    n_points: int


def crawl_speeds(time, position, segment, frequency_of_segment: dict[int, float],
                 min_points: int = 10) -> list[CrawlSpeed]:
    """Least-squares slope of position on time within each drive segment (valid positions only)."""
    t, x, seg = (np.asarray(v) for v in (time, position, segment))
    out = []
    for k, f in sorted(frequency_of_segment.items()):
        m = (seg == k) & np.isfinite(x)
        if np.count_nonzero(m) < min_points:
            continue
        tt, xx = t[m], x[m]
        A = np.vstack([tt - tt.mean(), np.ones_like(tt)]).T
        coef, res, *_ = np.linalg.lstsq(A, xx, rcond=None)
        n = tt.size
        resid = xx - A @ coef
        s2 = float(resid @ resid) / max(n - 2, 1)
        sigma = math.sqrt(s2 / float(np.sum((tt - tt.mean()) ** 2)))
        out.append(CrawlSpeed(f, float(coef[0]), sigma, float(coef[0]) / f, int(n)))
    return out
