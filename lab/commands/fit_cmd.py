"""`lab fit`: model parameters from bending runs, with honest uncertainties, and a figure."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

UNITS = {"shear_modulus": (1e3, "kPa"), "spring_rate": (1.0, "N/m"), "breakdown_field": (1e6, "V/µm"),
         "relative_permittivity": (1.0, ""), "spring_bending_stiffness": (1.0, "N·m²"), "film_thickness": (1e-3, "mm"),
         "gent_limit": (1.0, ""), "spring_modulus": (1e9, "GPa"), "prestretch_long": (1.0, ""),
         "prestretch_circ": (1.0, ""), "precompression": (1.0, "")}


def add_parser(sub) -> None:
    p = sub.add_parser("fit", help="fit model parameters to the bending angle of one or more runs")
    p.add_argument("files", nargs="+")
    p.add_argument("--free", default="shear_modulus,spring_rate",
                   help="comma-separated parameters to fit (default: shear_modulus,spring_rate)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--no-write", action="store_true", help="do not add the result to the run files")
    p.add_argument("--figure", help="figure path, or a folder for it (default: next to the first file, .fit.png)")
    p.add_argument("--no-profile", action="store_true", help="skip the profile-likelihood intervals (faster)")
    p.add_argument("--material", choices=["neo-hookean", "gent"], default="neo-hookean",
                   help="film model: the paper's neo-Hookean (default) or Gent (limit from the actuator's "
                        "gent_limit, or its documented default; add gent_limit to --free to fit it)")
    p.add_argument("--layers", choices=["uniform", "per-layer"], default="uniform",
                   help="every layer at the innermost one's stretch (the paper's) or each at its own")
    p.add_argument("--dynamics", choices=["equilibrium", "viscoelastic"], default="equilibrium",
                   help="equilibrium (the paper's) or viscoelastic: each reading compared at the time it was taken, "
                        "after the run's voltage history (tier 4, massless; one run)")
    p.add_argument("--relaxation-times", default="0.01,20", help="viscoelastic: the Maxwell branches' τ, s (held fixed)")
    p.add_argument("--modulus-ratios", default="1.0,0.5", help="viscoelastic: their μ_v/μ, one per τ (held fixed)")
    p.add_argument("--compare", action="store_true",
                   help="fit both film models to the same data and rank them (AIC, BIC, likelihood ratio)")
    p.set_defaults(func=main)


def compare(prior, data, free: list[str], layers: str = "uniform") -> dict:
    """Both film models on the same readings: neo-Hookean with ``free``, Gent with ``free`` and its
    limit. Gent contains neo-Hookean (Jm → ∞), so the likelihood ratio is a χ²(1) on a boundary."""
    import math

    from scipy import stats

    from analysis.fit import FitError
    from analysis.measure_fit import fit_readings

    rows = {}
    for material, extra in (("neo-hookean", []), ("gent", ["gent_limit"])):
        names = free + [n for n in extra if n not in free]
        try:
            r = fit_readings(prior, data, names, profile=False, material=material, layers=layers)
        except FitError as exc:
            rows[material] = {"material": material, "free": names, "error": str(exc)}
            continue
        k, n = r.n_params, r.n_points
        rows[material] = {"material": material, "free": names, "chi2": r.chi2, "dof": r.dof, "p_value": r.p_value,
                          "n_fitted": k, "aic": r.chi2 + 2 * k, "bic": r.chi2 + k * math.log(max(n, 1)),
                          "success": r.success, "parameters": r.to_json_dict()["parameters"]}
    ok = [m for m, r in rows.items() if "chi2" in r]
    good = [m for m in ok if rows[m]["success"]]  # a MISFIT is not preferred, however low its AIC
    out = {"models": list(rows.values()), "preferred": min(good, key=lambda m: rows[m]["aic"]) if good else None}
    if len(ok) == 2:
        d = max(rows["neo-hookean"]["chi2"] - rows["gent"]["chi2"], 0.0)
        out["likelihood_ratio"] = {"delta_chi2": d, "p_value": 0.5 * float(stats.chi2.sf(d, 1)),
                                   "test": "neo-Hookean (Jm = inf) against Gent: chi2(1) on the boundary, halved"}
        out["delta_aic"] = rows["neo-hookean"]["aic"] - rows["gent"]["aic"]
    return out


def main(args: argparse.Namespace) -> int:
    # imported here, not with the module: `lab model` need not load matplotlib and SciPy
    from analysis.figures import fit_figure
    from analysis.geometry import angle_from_deflection
    from analysis.measure_fit import fit_readings

    from tqdm import tqdm

    from ..analysis_io import write_measurement_fit
    from ..api import readings

    free = [x.strip() for x in args.free.split(",") if x.strip()]
    visco = None
    if args.dynamics == "viscoelastic":
        from .model_inputs import viscoelastic_from

        visco = viscoelastic_from(args, inertia=0.0)
        if args.compare:
            from analysis.errors import InputError
            raise InputError("--compare ranks the film models at equilibrium; run --dynamics viscoelastic on its own")
    prior, data = readings(args.files, progress=True)  # refuses a file twice and mixed actuators
    if args.compare:
        doc = compare(prior, data, free, args.layers)
        if args.json:
            print(json.dumps(doc))
            return 0
        print(f"film models on the same {data.volts.size} readings (lower AIC/BIC is better):")
        for r in doc["models"]:
            if "error" in r:
                print(f"  {r['material']:12s} not fitted: {r['error']}")
                continue
            pars = ", ".join(f"{n} = {v['value']:.4g} ± {v['sigma']:.2g}" for n, v in r["parameters"].items())
            print(f"  {r['material']:12s} chi2/dof = {r['chi2']:.4g}/{r['dof']}  AIC = {r['aic']:.4g}  "
                  f"BIC = {r['bic']:.4g}  ({pars})" + ("" if r["success"] else "  MISFIT"))
        if "likelihood_ratio" in doc:
            lr = doc["likelihood_ratio"]
            print(f"  likelihood ratio: delta chi2 = {lr['delta_chi2']:.4g}, p = {lr['p_value']:.3g} "
                  "(small p: the data need the Gent stiffening)")
        print(f"  preferred: {doc['preferred']}" if doc["preferred"] else
              "  preferred: none: no film model fits these data (a MISFIT, or not separable); try --layers per-layer")
        return 0
    bar = tqdm(total=len(free), desc="profile intervals", unit="parameter", leave=False, file=sys.stderr,
               disable=None if (len(free) >= 3 or args.layers == "per-layer") and not args.no_profile else True)

    def advance(i: int, m: int) -> None:
        bar.update(i - bar.n)
    try:
        res = fit_readings(prior, data, free, profile=not args.no_profile, material=args.material, layers=args.layers,
                           progress=advance, viscoelastic=visco)
    finally:
        bar.close()
    # the readings as angles, through the fitted geometry (zero, spot distances, La), for the figure
    zeros = np.array([v["value"] for k, v in res.nuisance.items() if k.startswith("laser_zero")])
    xs = np.array([v["value"] for k, v in res.nuisance.items() if k.startswith("spot_distance")])
    run = np.zeros(data.volts.size, int) if data.run is None else data.run
    ok = np.isfinite(data.reading) & np.isfinite(data.sigma)
    V, rd, sg, pos, run = data.volts[ok], data.reading[ok], data.sigma[ok], data.position[ok], run[ok]
    from analysis.curve import analyse

    La, r = analyse(res.actuator, (), args.material, args.layers).length, res.actuator.spring_outer_radius
    ang = angle_from_deflection(rd - zeros[run], xs[pos], La, r, data.surface)
    ang_hi = angle_from_deflection(rd - zeros[run] + sg, xs[pos], La, r, data.surface)
    fig = Path(args.figure) if args.figure else Path(args.files[0]).with_suffix(".fit.png")
    if fig.exists() or (fig.suffix == "" and fig.is_dir()):
        fig = fig / (Path(args.files[0]).stem + ".fit.png") if fig.is_dir() else fig
    replaced = fig.exists()
    title = ", ".join(f"{n} = {v / UNITS.get(n, (1, ''))[0]:.4g} ± {e / UNITS.get(n, (1, ''))[0]:.2g} "
                      f"{UNITS.get(n, (1, ''))[1]}" for n, v, e in zip(res.names, res.values, res.sigmas))
    if not res.success:
        title = "MISFIT: " + title
    fit_figure(fig, V, ang, np.abs(ang_hi - ang), res.actuator, title, None, res.observed_failure_voltage,
               args.material)
    groups = [] if args.no_write else [write_measurement_fit(f, res, data, list(args.files)) for f in args.files]
    if args.json:
        doc = res.to_json_dict()
        doc.update(figure=str(fig), written=groups, not_of_the_arc_samples=data.not_of_the_arc)
        print(json.dumps(doc))
        return 0 if res.success else 1
    print(f"fit of {res.n_points} laser readings from {len(args.files)} run(s), in measurement space, "
          f"{args.material} film" + (f", viscoelastic (branches μv/μ = {visco.modulus_ratio}, τ = "
                                     f"{visco.relaxation_time} s, held fixed)" if visco else "") + f": {res.message}")
    for n, v, e, lo, hi in zip(res.names, res.values, res.sigmas, res.lower, res.upper):
        k, u = UNITS.get(n, (1.0, ""))
        edge = f", to the fit's {res.at_bound[n]} bound: one-sided" if n in res.at_bound else ""
        print(f"  {n:24s} {v / k:12.5g} ± {e / k:.3g} {u}   (68 % profile interval {lo / k:.5g} to {hi / k:.5g}{edge})")
    if len(res.names) > 1:
        print("  correlation: " + np.array2string(res.correlation, precision=3).replace("\n", "\n               "))
    for n, v in res.nuisance.items():
        prior_s = (f" (prior {v['prior']['value'] * 1e3:.4g} ± {v['prior']['sigma'] * 1e3:.2g} mm)"
                   if v.get("prior") else "")
        sig = f" ± {v['sigma'] * 1e6:.3g} µm" if v.get("sigma") is not None else ""
        print(f"  nuisance {n:15s} {v['value'] * 1e3:.5g} mm{sig}{prior_s}")
    if {"spring_rate", "spring_bending_stiffness"} <= set(res.names):
        print("  note: k and B0 are one spring's; freed apart, one bending ramp barely tells them from μ "
              "(measured: the σ hold their coverage, but a third of B0 values are >50 % off, μ ±30 %, and a "
              "quarter of B0's 68 % intervals reach zero). Fitted as one spring, --free shear_modulus,spring_modulus "
              "(k and B0 from the coil formulas), μ comes to ±2-8 % and E to ±1-3 %.")
    given = [n for n in ("spring_rate", "spring_bending_stiffness")
             if getattr(res.actuator, n) is not None and n not in res.names]
    if "spring_modulus" in res.names and given:
        print(f"  note: the actuator gives {' and '.join(given)} outright, so the fitted spring_modulus does not "
              "move it; give neither for a fit of one spring")
    c = res.censored
    print(f"  censoring: film intact up to {c['intact_levels_up_to'] / 1e3:.4g} kV (a lower bound on its breakdown); "
          f"{c['levels_above_model_failure']} level(s) above the model's failure voltage"
          + (f"; breakdown censored about where the film gives way ({c['model_breakdown_mode']} at "
             f"{c['model_breakdown'] / 1e3:.4g} kV)" if c.get("model_breakdown") is not None else ""))
    print(f"  chi2/dof = {res.chi2:.4g}/{res.dof} = {res.reduced_chi2:.3g}  (p = {res.p_value:.3g})"
          + ("" if res.success else "  <- MISFIT: do not quote these σ"))
    if data.not_of_the_arc:
        print(f"  note: {data.not_of_the_arc} sample(s) not of the facing arc (the end face, the far side or past the "
              "tip) left out, as lab report leaves them out of the angles")
    if res.off_arc:
        print(f"  warning: {res.off_arc} reading(s) where the fitted spot lies past the arc's end (end cap or miss)")
    print(f"  predicted failure: {res.predicted_failure_mode} at {res.predicted_failure_voltage / 1e3:.4g} "
          f"± {res.predicted_failure_sigma / 1e3:.2g} kV" + (f"; observed breakdown at "
          f"{res.observed_failure_voltage / 1e3:.4g} kV" if res.observed_failure_voltage is not None else ""))
    print(f"  figure: {fig}" + (" (replaced the earlier one)" if replaced else ""))
    if groups:
        print(f"  written to: {', '.join(f'{f}:/analysis/{g}' for f, g in zip(args.files, groups))}")
    return 0 if res.success else 1
