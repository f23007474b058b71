"""Fit time against the number of points and of free parameters, side by side in one run.

Synthetic data from the model with 1 % noise; each fit starts from Table 1's shear modulus and
half the true spring rate. Reported with and without the profile-likelihood intervals.

    python bench/fit_speed.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.fit import fit_angles, model_angles  # noqa: E402
from tests.support.model_cases import CONSISTENT  # noqa: E402

# the curve depends on μ/ε, k/μ and B0/μ only, and B0 barely matters here: (μ, k, ε) or (μ, k, B0) are
# not separable from one curve (the fit says so); the third parameter is the circumferential prestretch
SETS = (["shear_modulus"], ["shear_modulus", "spring_rate"], ["shear_modulus", "spring_rate", "prestretch_circ"])


def main() -> None:
    truth = CONSISTENT.with_(spring_bending_stiffness=CONSISTENT.B0)
    start = truth.with_(shear_modulus=36e3, spring_rate=100.0)
    rng = np.random.default_rng(0)
    print(f"{'points':>7} {'free':>5} {'fit':>10} {'with profile':>14}")
    base = None
    for n in (10, 30, 100, 300, 1000):
        V = np.linspace(100, 5500, n)
        y0 = model_angles(truth, V)
        sig = 1e-3 + 0.01 * y0
        y = y0 + rng.normal(0, sig)
        for free in SETS:
            t = time.perf_counter()
            fit_angles(start, V, y, sig, free, profile=False)
            t1 = time.perf_counter() - t
            t = time.perf_counter()
            fit_angles(start, V, y, sig, free, profile=True)
            t2 = time.perf_counter() - t
            base = base or t1
            print(f"{n:>7} {len(free):>5} {t1 * 1e3:>7.1f} ms {t2 * 1e3:>11.1f} ms")
    print(f"(the 1000-point, 3-parameter fit costs {t1 / base:.1f}x the 10-point, 1-parameter one)")


if __name__ == "__main__":
    main()
