"""Fit time against the number of points and of free parameters, side by side in one run.

Angle space (analysis.fit): synthetic data from the model with 1 % noise; each fit starts from
Table 1's shear modulus and half the true spring rate. Measurement space (analysis.measure_fit, what
``lab fit`` runs): seeded ``bending_ramp_2_6kV`` runs on the simulated bench, as
bench/fit_coverage.py makes them, fitted one at a time. Both with and without the profile-likelihood
intervals.

    python bench/fit_speed.py [--runs 10]
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.fit import FitError, fit_angles, model_angles  # noqa: E402
from tests.support.model_cases import CONSISTENT  # noqa: E402

# the curve depends on μ/ε, k/μ and B0/μ only, and B0 barely matters here: (μ, k, ε) or (μ, k, B0) are
# not separable from one curve (the fit says so); the third parameter is the circumferential prestretch
SETS = (["shear_modulus"], ["shear_modulus", "spring_rate"], ["shear_modulus", "spring_rate", "prestretch_circ"])


def measurement_space(runs: int) -> None:
    """lab fit's own fit on simulated runs: median and slowest of ``runs`` seeds, one at a time."""
    import tempfile

    sys.path.insert(0, str(Path(__file__).resolve().parent))
    from fit_coverage import CASES, bench_text
    from lab.analysis_io import measurement_points
    from analysis.measure_fit import fit_readings
    from tests.support.runs import lab_run_in_process

    print(f"\nmeasurement space (lab fit), {runs} simulated runs each, one at a time")
    print(f"{'case':>16} {'free':>5} {'fit (median / max)':>22} {'with profiles (median / max)':>32} {'starts':>7}")
    with tempfile.TemporaryDirectory() as d:
        for case in ("mu", "mu_k", "mu_k_prior_off", "mu_k_B0_length"):
            free, prior_off, factor = CASES[case]
            t1, t2, starts = [], [], []
            for seed in range(1, runs + 1):
                path = Path(d) / f"{case}_{seed}.h5"
                lab_run_in_process(path, bench_text(seed, prior_off, factor))
                r, prior = measurement_points(path)
                for profile, out in ((False, t1), (True, t2)):
                    t = time.perf_counter()
                    try:
                        f = fit_readings(prior, r, free, profile=profile)
                    except Exception:  # a refused fit (degenerate) still took its time
                        f = None
                    out.append(time.perf_counter() - t)
                starts.append(f.starts if f is not None else 0)
            print(f"{case:>16} {len(free):>5} {np.median(t1) * 1e3:>10.0f} / {max(t1) * 1e3:.0f} ms "
                  f"{np.median(t2) * 1e3:>18.0f} / {max(t2) * 1e3:.0f} ms {np.median(starts):>7.0f}")


def main() -> None:
    import argparse
    import platform

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=10, help="simulated runs per measurement-space case")
    args = ap.parse_args()
    print(f"machine: {platform.node()} {platform.machine()}, python {platform.python_version()}")
    angle_space()
    measurement_space(args.runs)


def angle_space() -> None:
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
            try:
                fit_angles(start, V, y, sig, free, profile=False)
            except FitError as exc:  # timed all the same: a refusal is an answer too
                print(f"{n:>7} {len(free):>5} refused after {(time.perf_counter() - t) * 1e3:.1f} ms: {exc}")
                continue
            t1 = time.perf_counter() - t
            t = time.perf_counter()
            fit_angles(start, V, y, sig, free, profile=True)
            t2 = time.perf_counter() - t
            base = base or t1
            print(f"{n:>7} {len(free):>5} {t1 * 1e3:>7.1f} ms {t2 * 1e3:>11.1f} ms")
    print(f"(the 1000-point, 3-parameter fit costs {t1 / base:.1f}x the 10-point, 1-parameter one)")


if __name__ == "__main__":
    main()
