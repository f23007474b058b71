"""`lab model`: the model's answer for one actuator, as a table for people or JSON for programs."""

from __future__ import annotations

from analysis.errors import InputError

import argparse
import json
import math

import numpy as np

from analysis.actuator import EPSILON_0, TABLE1
from analysis.curve import MATERIALS, Analysis, analyse, gent_limit, rupture
from lab.units import deg, kv, mm, parse_voltage, parse_voltage_list

from .model_inputs import _floats, actuator_and_bench, viscoelastic_from


def add_parser(sub) -> None:
    p = sub.add_parser("model", help="initial deformation, failure and bending angle of an actuator",
                       description="Evaluate the spring-roll model (paper eqs. 16-30) for one actuator.")
    p.add_argument("actuator", nargs="?", help="actuator TOML file (table [actuator], SI units), or a bench file")
    p.add_argument("--preset", choices=["table1"], help="use a named parameter set instead of a file")
    p.add_argument("--voltages", help="comma-separated voltages, in V unless suffixed (1500, 1.5kV)")
    p.add_argument("--json", action="store_true", help="print the JSON contract instead of a table")
    p.add_argument("--material", choices=list(MATERIALS), default="neo-hookean",
                   help="film model: the paper's neo-Hookean (default) or Gent (the actuator's gent_limit, or "
                        "the documented VHB default)")
    p.add_argument("--layers", choices=["uniform", "per-layer"], default="uniform",
                   help="every layer at the innermost one's stretch (the paper's) or each at its own (eq. 7)")
    p.add_argument("--dynamics", choices=["equilibrium", "viscoelastic"], default="equilibrium",
                   help="equilibrium (the paper's) or viscoelastic: θ(t) for a --drive, with inertia and "
                        "Maxwell branches (docs/model.md)")
    p.add_argument("--drive", help="viscoelastic: sine:<f>Hz:<Vpp> (0 to Vpp, e.g. sine:20Hz:6kV) or "
                                   "hold:<V>:<s> (a step held, e.g. hold:4kV:60)")
    p.add_argument("--frequencies", help="viscoelastic: frequency response at these Hz (0 to the drive's Vpp)")
    p.add_argument("--relaxation-times", default="0.01,20", help="viscoelastic: Maxwell branches' τ, s")
    p.add_argument("--modulus-ratios", default="1.0,0.5", help="viscoelastic: their μ_v/μ, one per τ")
    p.add_argument("--end-cap-mass", type=float, default=2e-3, help="viscoelastic: kg (default 0.002)")
    p.add_argument("--protocol", help="which tier this scene needs: every tier's angle error against the richest "
                                      "on the protocol's readings (a file or a shipped name), its cost, and the "
                                      "cheapest the laser cannot resolve")
    p.add_argument("--laser-noise", type=float, help="protocol: µm rms a sample (default: the simulated bench's)")
    p.add_argument("--spot", type=float, help="protocol: mm from the clamp where the plan gives no spot (a hold; "
                                              "default: half the actuator's length)")
    p.add_argument("--crawl", help="the crawler from physics (tier 4 on its feet and the fibres' friction): speed "
                                   "at these Hz (e.g. 5,10,15,20,25) for a 0 to --crawl-vpp sinusoid")
    p.add_argument("--crawl-vpp", default="6kV", help="crawl: the drive's peak to peak (default 6kV)")
    p.add_argument("--feet", help="crawl: friction coefficients mu_forward,mu_backward (default: the shipped fit)")
    p.add_argument("--fit-feet", action="store_true", help="crawl: fit the two coefficients to the paper's "
                                                           "15, 22.5, 26.3 mm/s at 10, 15, 20 Hz first")
    p.set_defaults(func=run)


def run_dynamics(args, a) -> int:
    """--dynamics viscoelastic: θ(t) for the drive, and optionally the frequency response."""
    from analysis.dynamics import frequency_response, simulate

    if not args.drive:
        raise InputError("--dynamics viscoelastic needs --drive (sine:20Hz:6kV or hold:4kV:60)")
    parts = args.drive.split(":")
    v = viscoelastic_from(args)
    usage = f"--drive: sine:<f>Hz:<Vpp> or hold:<V>:<s> with f, Vpp and s > 0, got {args.drive!r}"
    try:
        if parts[0] == "sine" and len(parts) == 3 and parts[1].lower().endswith("hz"):
            f, vpp = float(parts[1][:-2]), parse_voltage(parts[2])
            if not (f > 0 and math.isfinite(f) and vpp > 0):
                raise ValueError
            t = np.linspace(0.0, 10.0 / f, 2001)
            drive = ("sine", vpp, f)
        elif parts[0] == "hold" and len(parts) == 3:
            V, dur = parse_voltage(parts[1]), float(parts[2])
            if not (dur > 0 and math.isfinite(dur) and V > 0):
                raise ValueError
            t = np.linspace(0.0, dur, 2001)
            drive = ("table", [0.0, 1e-3, dur + 1.0], [0.0, V, V])
        else:
            raise ValueError
    except ValueError:
        raise InputError(usage) from None
    tr = simulate(a, v, t, drive, args.material, layers=args.layers)
    ok = np.isfinite(tr.angle)
    peak = float(np.max(tr.angle[ok])) if ok.any() else None
    if np.isfinite(tr.failure_time) and tr.failure_time > 0:  # the peak is reached on the way to the
        before = simulate(a, v, np.linspace(0.0, tr.failure_time * (1 - 1e-9), 2001), drive, args.material,
                          layers=args.layers)  # failure, which the output times may all fall after
        fine = before.angle[np.isfinite(before.angle)]
        peak = max(peak if peak is not None else -np.inf, float(np.max(fine))) if fine.size else peak
    doc = {"model": {"material": args.material, "layers": args.layers, "dynamics": "viscoelastic",
                     "modulus_ratio": list(v.modulus_ratio), "relaxation_time": list(v.relaxation_time),
                     "end_cap_mass": v.end_cap_mass},
           "drive": args.drive, "failure_time": tr.failure_time if np.isfinite(tr.failure_time) else None,
           "peak_angle": peak,
           "final_angle": float(tr.angle[-1]) if ok[-1] else None, "steps": tr.steps,
           "stiff_steps": tr.stiff_steps,  # of the steps, Rodas5's once the system proved stiff
           "points": [{"time": float(x), "voltage": float(u), "angle": (float(th) if np.isfinite(th) else None)}
                      for x, u, th in zip(tr.time[::20], tr.voltage[::20], tr.angle[::20])],
           "units": {"time": "s", "voltage": "V", "angle": "rad", "failure_time": "s", "end_cap_mass": "kg",
                     "relaxation_time": "s"}}
    if args.frequencies:
        vpp = drive[1] if drive[0] == "sine" else drive[2][1]
        doc["frequency_response"] = frequency_response(a, v, _floats(args.frequencies, "--frequencies"), vpp,
                                                       material=args.material, layers=args.layers)
    if args.json:
        print(json.dumps(doc, allow_nan=False))
        return 0
    print(f"viscoelastic ({args.material} film, layers {args.layers}; branches μv/μ = {v.modulus_ratio}, τ = {v.relaxation_time} s; "
          f"end cap {v.end_cap_mass * 1e3:g} g), drive {args.drive}:")
    print(f"  peak angle {deg(doc['peak_angle'] or 0.0)}" + (f", breakdown at t = {tr.failure_time:.4g} s"
                                                            if doc["failure_time"] is not None else
                                                            f", final angle {deg(doc['final_angle'])}"))
    if tr.stiff_steps > 40:  # more than the probe: Rodas5 kept the run
        print(f"  stiff: a branch relaxes far faster than the drive changes; {tr.stiff_steps} of {tr.steps} steps "
              "by Rodas5 (implicit), the rest by DOP853")
    for r in doc.get("frequency_response", []):
        amp = "breakdown" if r["failed"] else f"{deg(r['angle_pp'])} peak to peak, lag {r['phase_lag_deg']:.1f}°"
        steady = (f"steady after {r['cycles']} cycles" if r["steady"] else
                  f"NOT STEADY after {r['cycles']} cycles: the free oscillation has not decayed")
        print(f"  {r['frequency']:8.3g} Hz: {amp} ({steady})")
    return 0


def run_crawl(args, a) -> int:
    """--crawl: stride and speed of the crawler at each frequency, from the physics tier."""
    from analysis.crawler_model import DEFAULT_FEET, PAPER_SPEEDS, Feet, bending, fit_feet, stride

    v = viscoelastic_from(args)
    freqs = _floats(args.crawl, "--crawl")
    vpp = parse_voltage(args.crawl_vpp)
    if not freqs or any(not (f > 0 and math.isfinite(f)) for f in freqs) or not vpp > 0:
        raise InputError(f"--crawl: frequencies > 0 Hz and --crawl-vpp > 0, got {args.crawl!r}, {args.crawl_vpp!r}")
    fit = None
    if args.feet and args.fit_feet:
        raise InputError("give --feet or --fit-feet, not both")
    if args.feet:
        mu = _floats(args.feet, "--feet")
        if len(mu) != 2:
            raise InputError(f"--feet: mu_forward,mu_backward, got {args.feet!r}")
        feet = Feet(*mu)
    elif args.fit_feet:
        fit = fit_feet(a, v, PAPER_SPEEDS, vpp)
        feet = fit.feet
    else:
        feet = DEFAULT_FEET
    rows = [stride(bending(a, v, f, vpp), feet) for f in freqs]
    doc = {"model": {"crawler": "friction-physics", "dynamics": "viscoelastic", "support": "feet",
                     "modulus_ratio": list(v.modulus_ratio), "relaxation_time": list(v.relaxation_time),
                     "end_cap_mass": v.end_cap_mass},
           "feet": {"mu_forward": feet.mu_forward, "mu_backward": feet.mu_backward,
                    "source": "--feet" if args.feet else ("--fit-feet" if fit else "shipped fit (bench/crawler_physics.py)")},
           "vpp": vpp,
           "crawl": [{"frequency": c.frequency, "speed": c.speed, "stride": c.stride, "chord_swing": c.chord_swing,
                      "airborne": c.airborne, "failed": c.failed} for c in rows],
           "units": {"frequency": "Hz", "speed": "m/s", "stride": "m", "chord_swing": "m", "vpp": "V",
                     "airborne": "fraction of a cycle", "end_cap_mass": "kg", "relaxation_time": "s"}}
    if fit is not None:
        doc["fit"] = {"rms_relative": fit.rms_relative, "tolerance": fit.tolerance,
                      "mu_forward_range": list(fit.mu_forward_range), "mu_backward_range": list(fit.mu_backward_range),
                      "speeds": [{"frequency": f, "measured": s, "model": m} for f, s, m in fit.speeds]}
    if args.json:
        print(json.dumps(doc, allow_nan=False))
        return 0
    print(f"crawler from physics: 0 to {kv(vpp)} sinusoid; feet mu_forward = {feet.mu_forward:.4g}, "
          f"mu_backward = {feet.mu_backward:.4g} ({doc['feet']['source']})")
    if fit is not None:
        print(f"  fit to the paper's speeds: rms misfit {fit.rms_relative:.1%}; within {fit.tolerance:.0%} rms: "
              f"mu_forward {fit.mu_forward_range[0]:.4g}-{fit.mu_forward_range[1]:.4g}, "
              f"mu_backward {fit.mu_backward_range[0]:.4g}-{fit.mu_backward_range[1]:.4g}")
    for c in rows:
        note = " (film broke down)" if c.failed else (f", off the ground {c.airborne:.0%} of each cycle"
                                                      if c.airborne > 0 else "")
        print(f"  {c.frequency:6.3g} Hz: {c.speed * 1e3:7.2f} mm/s, stride {mm(c.stride)} "
              f"(chord swing {mm(c.chord_swing)}){note}")
    return 0


def error_vs_richest(a, volts, res: Analysis, material: str, layers: str = "uniform") -> dict:
    """How far this tier's answer is from the richest equilibrium tier built (Gent film, every layer
    at its own stretch) on the same voltages: the largest angle difference where both are intact,
    and the failure voltage's relative difference. (Dynamics needs a drive: --dynamics.)"""
    rich = res if (material, layers) == ("gent", "per-layer") else analyse(a, volts, "gent", "per-layer")
    both = np.isfinite(res.angle) & np.isfinite(rich.angle)
    d_angle = float(np.max(np.abs(res.angle[both] - rich.angle[both]))) if np.any(both) else 0.0
    fv = rich.failure.voltage
    return {"richest": {"material": "gent", "gent_limit": gent_limit(a), "layers": "per-layer",
                        "dynamics": "equilibrium"},
            "angle_max_abs": d_angle, "angle_units": "rad",
            "failure_voltage_rel": abs(res.failure.voltage - fv) / fv if fv > 0 else 0.0}


def run(args: argparse.Namespace) -> int:
    if (args.actuator is None) == (args.preset is None):
        raise InputError("give an actuator TOML file or --preset table1 (one of the two)")
    if args.protocol:
        from .scene_tier import run_scene

        return run_scene(args)
    a = TABLE1 if args.preset else actuator_and_bench(args.actuator)[0]
    if args.crawl:
        return run_crawl(args, a)
    if args.dynamics == "viscoelastic":
        return run_dynamics(args, a)
    if args.voltages is not None:
        volts = parse_voltage_list(args.voltages)
    else:
        v_fail = analyse(a, (), args.material, args.layers).failure.voltage
        volts = list(np.linspace(0.0, v_fail, 11)[:-1]) if v_fail > 0 else [0.0]
    res = analyse(a, volts, args.material, args.layers)
    model = {"material": args.material, "layers": args.layers, "dynamics": "equilibrium"}
    if args.material == "gent":
        model["gent_limit"] = gent_limit(a)
        model["gent_limit_source"] = "actuator file" if a.gent_limit is not None else "default (docs/model.md)"
    err = error_vs_richest(a, np.asarray(volts, float), res, args.material, args.layers)
    if args.json:
        doc = res.to_json_dict()
        doc["epsilon_0"] = EPSILON_0
        doc["model"] = model
        doc["error_vs_richest"] = err
        print(json.dumps(doc, allow_nan=False))
    else:
        print(format_table(res, "Table 1 (as printed)" if args.preset else args.actuator))
        tier = args.material + (f" (Jm = {model['gent_limit']:g}, {model['gent_limit_source']})"
                                if args.material == "gent" else "")
        print(f"model: {tier} film, layers {args.layers}, equilibrium; against Gent (Jm = {gent_limit(a):g}) per "
              f"layer the angle "
              f"differs by up to {deg(err['angle_max_abs'])} and the failure voltage by "
              f"{err['failure_voltage_rel']:.2%}")
    return 0


def format_table(r: Analysis, label: str) -> str:
    out = [f"Actuator: {label}",
           f"  initial stretch λ1i = {r.lambda_1i:.9g}   length = {mm(r.length)}   "
           f"αk = {r.alpha_k:.6g}   αB = {r.alpha_B:.6g}",
           f"Failure: {r.failure_mode} at {kv(r.failure.voltage)}  (λ = {r.failure.lam:.6g}, "
           f"max angle = {deg(r.failure.angle)})",
           *([] if (b := rupture(r))[0] == r.failure_mode else
             [f"Breakdown: {b[0]} at {kv(b[1].voltage)}  (where the film gives way and a run stops; the loss of "
              f"tension before it wrinkles the film but breaks nothing)"]),
           "Failure modes (first met along the curve):"]
    names = {"EMI": "electromechanical instability", "EB": "electrical breakdown",
             "LT1": "loss of tension, longitudinal", "LT2": "loss of tension, circumferential",
             "STRETCH": "stretch limit"}
    # per layer, the curve can end before the stretch limit: where the concave half would be crushed
    end = "the stretch limit" if r.modes["STRETCH"] is not None else "the curve's end (the concave half crushed)"
    for m, s in r.modes.items():
        where = f"not reached before {end}" if s is None else f"{kv(s.voltage):>10}  λ = {s.lam:.6g}"
        out.append(f"  {m:8s}{names[m]:34s}{where}")
    out.append(f"{'voltage':>12}  {'λ1b':>10}  {'angle':>10}")
    for v, l, t in zip(r.voltages, r.lam, r.angle):
        if math.isnan(l):
            out.append(f"{kv(v):>12}  {'failed':>10}  {'-':>10}")
        else:
            out.append(f"{kv(v):>12}  {l:10.6f}  {deg(t):>10}")
    for w in r.warnings:
        out.append(f"warning: {w}")
    return "\n".join(out)
