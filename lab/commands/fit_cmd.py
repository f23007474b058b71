"""`lab fit`: model parameters from bending runs, with honest uncertainties, and a figure."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

UNITS = {"shear_modulus": (1e3, "kPa"), "spring_rate": (1.0, "N/m"), "breakdown_field": (1e6, "V/µm"),
         "relative_permittivity": (1.0, ""), "spring_bending_stiffness": (1.0, "N·m²"), "film_thickness": (1e-3, "mm")}


def add_parser(sub) -> None:
    p = sub.add_parser("fit", help="fit model parameters to the bending angle of one or more runs")
    p.add_argument("files", nargs="+")
    p.add_argument("--free", default="shear_modulus,spring_rate",
                   help="comma-separated parameters to fit (default: shear_modulus,spring_rate)")
    p.add_argument("--json", action="store_true")
    p.add_argument("--no-write", action="store_true", help="do not add the result to the run files")
    p.add_argument("--figure", help="figure path (default: next to the first file, .fit.png)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    # imported here, not with the module: `lab model` need not load matplotlib and SciPy
    from analysis.figures import (
        fit_figure,
    )
    from analysis.fit import fit_angles

    from ..analysis_io import fit_points, write_fit

    free = [x.strip() for x in args.free.split(",") if x.strip()]
    pts = [fit_points(f) for f in args.files]
    V = np.concatenate([p.volts for p in pts])
    y = np.concatenate([p.angles for p in pts])
    s = np.concatenate([p.sigmas for p in pts])
    obs = [p.observed_failure for p in pts if p.observed_failure is not None]
    res = fit_angles(pts[0].actuator, V, y, s, free, observed_failure=min(obs) if obs else None)
    fig = Path(args.figure) if args.figure else Path(args.files[0]).with_suffix(".fit.png")
    title = ", ".join(f"{n} = {v / UNITS.get(n, (1, ''))[0]:.4g} ± {e / UNITS.get(n, (1, ''))[0]:.2g} "
                      f"{UNITS.get(n, (1, ''))[1]}" for n, v, e in zip(res.names, res.values, res.sigmas))
    samples = (np.concatenate([p.samples[0] for p in pts]), np.concatenate([p.samples[1] for p in pts]))
    fit_figure(fig, V, y, s, res.actuator, title, samples, res.observed_failure_voltage)
    groups = [] if args.no_write else [write_fit(f, res, p, list(args.files)) for f, p in zip(args.files, pts)]
    if args.json:
        doc = res.to_json_dict()
        doc.update(figure=str(fig), written=groups)
        print(json.dumps(doc))
        return 0
    print(f"fit of {res.n_points} points from {len(args.files)} run(s): {res.message}")
    for n, v, e, lo, hi in zip(res.names, res.values, res.sigmas, res.lower, res.upper):
        k, u = UNITS.get(n, (1.0, ""))
        print(f"  {n:24s} {v / k:12.5g} ± {e / k:.3g} {u}   (68 % profile interval {lo / k:.5g} to {hi / k:.5g})")
    if len(res.names) > 1:
        print("  correlation: " + np.array2string(res.correlation, precision=3).replace("\n", "\n               "))
    print(f"  chi2/dof = {res.chi2:.4g}/{res.dof} = {res.reduced_chi2:.3g}  (p = {res.p_value:.3g})")
    print(f"  predicted failure: {res.predicted_failure_mode} at {res.predicted_failure_voltage / 1e3:.4g} "
          f"± {res.predicted_failure_sigma / 1e3:.2g} kV" + (f"; observed breakdown at "
          f"{res.observed_failure_voltage / 1e3:.4g} kV" if res.observed_failure_voltage is not None else ""))
    print(f"  figure: {fig}")
    if groups:
        print(f"  written to: {', '.join(f'{f}:/analysis/{g}' for f, g in zip(args.files, groups))}")
    return 0
