"""End-to-end coverage of the fitted uncertainties: simulated runs through the run engine and the
recorder (as `lab run` makes them), then the measurement-space fit (as `lab fit` does it).

For each case, over seeds: the fraction of runs whose ±1σ and ±2σ intervals, and 68 % profile
interval, hold the simulator's truth, the pull sd, how many fits report success, and the fit time.
The simulated operator places the spot with 0.2 mm rms error (``[sim] spot_error``), the protocol's
``distance_sigma`` prior. Cases: the file's prior equal to the truth, and 2.4× off (``[sim.truth]``
μ = 15 kPa under a nominal 36 kPa).

    python bench/fit_coverage.py [--seeds 200] [--cases mu,mu_k,mu_k_prior] [--workers 2]
"""

from __future__ import annotations

import argparse
import multiprocessing
import platform
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.curve import analyse  # noqa: E402
from lab.config import DEFAULT_BENCH, bench_from_toml  # noqa: E402

_DEFAULT = bench_from_toml(DEFAULT_BENCH.read_text()).actuator  # the simulated world: the default, μ = 15 kPa
TRUTH = {"shear_modulus": 15e3, "spring_rate": _DEFAULT.k, "spring_bending_stiffness": _DEFAULT.B0,
         "spring_modulus": _DEFAULT.spring_modulus}
TRUE_LENGTH = analyse(_DEFAULT).length  # m: what [specimen] active_length records (measured at 0 V)
CASES = {
    "mu": (["shear_modulus"], False, 10.0),
    "mu_k": (["shear_modulus", "spring_rate"], False, 10.0),
    "mu_prior_off": (["shear_modulus"], True, 10.0),
    "mu_k_prior_off": (["shear_modulus", "spring_rate"], True, 10.0),
    "mu_k_start_10x": (["shear_modulus", "spring_rate"], True, 25.0),  # prior μ 10x off the truth
    "mu_k_B0": (["shear_modulus", "spring_rate", "spring_bending_stiffness"], False, 10.0),
    "mu_k_B0_length": (["shear_modulus", "spring_rate", "spring_bending_stiffness"], True, 1.0),  # prior = truth
    "mu_k_B0_prior_off": (["shear_modulus", "spring_rate", "spring_bending_stiffness"], True, 10.0),  # μ 2.4x off
    "mu_visco": (["shear_modulus"], False, 10.0),  # a creeping world, fitted by tier 4 (lab fit --dynamics)
    # one spring: its modulus E moves k and B0 together through the coil formulas (the default gives
    # neither, so both follow E), the physically consistent way to fit the spring
    "mu_E": (["shear_modulus", "spring_modulus"], False, 10.0),
    "mu_E_length": (["shear_modulus", "spring_modulus"], True, 1.0),
}


def bench_text(seed: int, prior_off: bool, factor: float, truth_model: str = "neo-hookean-equilibrium") -> str:
    t = DEFAULT_BENCH.read_text().replace("seed = 1", f"seed = {seed}")
    t = t.replace("[sim.faults]", f"spot_error = 0.2e-3\n\n[sim.truth]\nshear_modulus = 15e3\nmodel = \"{truth_model}\""
                                  "\n\n[sim.faults]")
    if prior_off:  # the measured length lets the run go where the prior's model would refuse it
        # measured as with calipers: the truth plus a seeded 0.5 mm error, the σ the file states
        measured = TRUE_LENGTH + np.random.default_rng(10_000 + seed).normal(0.0, 0.5e-3)
        t = t.replace("[sim]\n", f"[specimen]\nactive_length = {measured:.6f}\nactive_length_sigma = 0.5e-3\n\n[sim]\n", 1)
        off = {10.0: 2.4, 25.0: 10.0, 1.0: 1.0}[factor]  # 1.0: the prior is the truth, the length measured
        t = t.replace("[actuator]\npreset = \"table1\"\nshear_modulus = 15e3",
                      f"[actuator]\npreset = \"table1\"\nshear_modulus = {15e3 * off}")
    return t


def one(args) -> dict:
    seed, case, censoring, profile = args
    from lab.analysis_io import measurement_points
    from analysis.fit import FitError
    from analysis.measure_fit import fit_readings
    from tests.support.runs import lab_run_in_process

    free, prior_off, factor = CASES[case]
    with tempfile.TemporaryDirectory() as d:
        path = Path(d) / "run.h5"
        visco = None
        if case == "mu_visco":
            from analysis.dynamics import Viscoelastic

            visco = Viscoelastic(inertia=0.0)  # the world's branches (the defaults), held fixed as --dynamics does
        res = lab_run_in_process(path, bench_text(seed, prior_off, factor, "neo-hookean-viscoelastic" if visco
                                                  else "neo-hookean-equilibrium"))
        t = time.perf_counter()
        try:
            r, prior = measurement_points(path)
            fit = fit_readings(prior, r, free, profile=profile, censoring=censoring, viscoelastic=visco)
        except FitError as exc:
            return {"seed": seed, "error": str(exc)}
        dt = time.perf_counter() - t
    out = {"seed": seed, "time": dt, "success": fit.success, "run": res.status, "at_bound": sorted(fit.at_bound)}
    for n, v, s, lo, hi, sl, lo95, hi95 in zip(fit.names, fit.values, fit.sigmas, fit.lower, fit.upper,
                                               fit.sigma_linear, fit.lower95, fit.upper95):  # (no profile: ±1σ, ±2σ)
        out[n] = (float(v), float(s), float(lo), float(hi), float(sl), float(lo95), float(hi95))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--first-seed", type=int, default=1, help="seeds run from this one (more seeds, new draws)")
    ap.add_argument("--cases", default=",".join(CASES))
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--censoring", default="interval", choices=["interval", "hinge"],
                    help="the failure's likelihood: interval-censored (the default), or the earlier hinge")
    ap.add_argument("--no-profile", action="store_true",
                    help="the linearised σ only, as lab fit --no-profile (faster; three parameters take ~15 s a fit)")
    ap.add_argument("--dump", help="write every fit's row (seed, values, σ, intervals) to this JSON file")
    args = ap.parse_args()
    dump = {}
    print(f"machine: {platform.node()} {platform.machine()}, python {platform.python_version()}; "
          f"{args.seeds} seeds per case (from {args.first_seed}); censoring {args.censoring}; truth μ = 15 kPa, k = {TRUTH['spring_rate']:.4g} N/m, "
          f"B0 = {TRUTH['spring_bending_stiffness']:.3g} N·m²")
    for case in args.cases.split(","):
        with ProcessPoolExecutor(args.workers, mp_context=multiprocessing.get_context("spawn")) as ex:
            rows = list(ex.map(one, [(s, case, args.censoring, not args.no_profile)
                                    for s in range(args.first_seed, args.first_seed + args.seeds)]))
        dump[case] = rows
        errors = [r for r in rows if "error" in r]
        good = [r for r in rows if "error" not in r]
        line = [f"{case}: {len(good)} fits ({len(errors)} refused), success {sum(r['success'] for r in good)}"]
        for n in CASES[case][0]:
            v = np.array([r[n][0] for r in good])
            s = np.array([r[n][1] for r in good])
            lo = np.array([r[n][2] for r in good])
            hi = np.array([r[n][3] for r in good])
            truth = TRUTH[n]
            pull = (v - truth) / s
            c1, c2 = np.mean(np.abs(pull) <= 1), np.mean(np.abs(pull) <= 2)
            cp = np.mean((lo <= truth) & (truth <= hi))
            far = np.mean(np.abs(v / truth - 1) > 0.5)
            lo95 = np.array([r[n][5] for r in good])
            hi95 = np.array([r[n][6] for r in good])
            cp95 = np.mean((lo95 <= truth) & (truth <= hi95))
            line.append(f"{n}: ±1σ {c1:.1%}, ±2σ {c2:.1%}, profile {cp:.1%} / 95 % {cp95:.1%}, pull sd "
                        f"{np.std(pull):.2f}, mean pull {np.mean(pull):+.2f}, >50 % off {far:.1%}")
            flag = np.array([bool(r.get("at_bound")) for r in good])
            if flag.any():  # fits that said ONE-SIDED (an interval ran to the fit's bound), and the rest
                inside = (lo <= truth) & (truth <= hi)
                line.append(f"  one-sided fits {flag.sum()}: profile {np.mean(inside[flag]):.1%}, ±1σ "
                            f"{np.mean(np.abs(pull[flag]) <= 1):.1%}; the other {(~flag).sum()}: profile "
                            f"{np.mean(inside[~flag]):.1%} / 95 % {np.mean(((lo95 <= truth) & (truth <= hi95))[~flag]):.1%}"
                            f", ±1σ {np.mean(np.abs(pull[~flag]) <= 1):.1%}, ±2σ {np.mean(np.abs(pull[~flag]) <= 2):.1%}")
            sl = np.array([r[n][4] for r in good])
            alt = {"linear σ": sl, "68 % half-width (mean)": 0.5 * (hi - lo),
                   "max(linear, 68 % wider half)": np.maximum(sl, np.maximum(hi - v, v - lo)),
                   "sided 68 % (the half toward the truth)": np.where(truth > v, hi - v, v - lo)}
            line.append("  alternatives: " + ", ".join(
                f"{k}: ±1σ {np.mean(np.abs(v - truth) <= x):.1%} ±2σ {np.mean(np.abs(v - truth) <= 2 * x):.1%} "
                f"sd {np.std((v - truth) / x):.2f}" for k, x in alt.items()))
        line.append(f"fit time median {np.median([r['time'] for r in good]) * 1e3:.0f} ms")
        print("; ".join(line), flush=True)
        if errors:
            print("  refused:", errors[0]["error"][:200])
    if args.dump:
        import json

        Path(args.dump).write_text(json.dumps(dump))


if __name__ == "__main__":
    main()
