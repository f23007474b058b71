"""`lab model BENCH --protocol P`: which model tier this scene needs, and why (analysis.tiers)."""

from __future__ import annotations

import json
import math

from analysis.errors import InputError
from lab.units import deg


def run_scene(args) -> int:
    """Every tier's error against the richest on the protocol's readings, its cost, and the cheapest
    the laser cannot tell from the richest."""
    from analysis.curve import analyse
    from analysis.tiers import choose
    from protocols.load import load_protocol
    from protocols.plan import compile_plan

    from ..api import resolve_protocol
    from ..scenes import scene_of_plan
    from .model_inputs import actuator_and_bench, viscoelastic_from

    if args.actuator is None:
        raise InputError("--protocol needs a bench or actuator file (its laser and actuator)")
    a, cfg = actuator_and_bench(args.actuator)
    surface, noise = "active", None
    if cfg is not None:
        surface = cfg.laser["surface"]
        noise = cfg.sim["laser_noise"] if cfg.kind == "simulated" else None
    if args.laser_noise is not None:
        noise = args.laser_noise * 1e-6
    if noise is None:
        raise InputError("--laser-noise (µm rms per sample) is needed: a hardware bench does not say it")
    if args.spot is not None and not (args.spot > 0 and math.isfinite(args.spot)):
        raise InputError(f"--spot: mm from the clamp, > 0, got {args.spot!r}")
    protocol, _ = load_protocol(resolve_protocol(args.protocol))
    spot = args.spot * 1e-3 if args.spot is not None else 0.5 * analyse(a).length
    scene = scene_of_plan(compile_plan(protocol), noise, surface, spot=spot)
    v = viscoelastic_from(args)
    doc = choose(a, scene, v)
    doc.update(protocol=protocol.name, laser_noise=noise, readings=int(scene.volts.size))
    doc["units"].update(laser_noise="m")
    if args.json:
        print(json.dumps(doc, allow_nan=False))
        return 0
    r = doc["resolution_angle"]
    print(f"scene: {protocol.name}, {scene.volts.size} readings, laser {noise * 1e6:g} µm rms a sample; the "
          f"smallest angle a reading resolves: {deg(r['min'])} (median {deg(r['median'])})")
    print(f"  {'tier':42s} {'time':>10s} {'largest angle error':>20s} {'reading / σ':>12s} {'bias bound':>11s}")
    for t in doc["tiers"]:
        name = f"{t['material']}, {t['layers']}, {t['dynamics']}"
        if not t["applicable"]:
            print(f"  {name:42s} does not apply: {t['why']}")
            continue
        ratio, bound = t["error_over_resolution"], t["bias_bound_sigma"]
        rs, bs = ("fails apart", "") if ratio is None else (f"{ratio:.3g}", f"{bound:.3g} σ")
        print(f"  {name:42s} {t['seconds'] * 1e3:8.3g} ms {deg(t['angle_error_max']):>20s} {rs:>12s} {bs:>11s}")
    c = doc["chosen"]
    if c is None:
        print(f"chosen: none but the richest ({doc['richest']}) describes these readings")
        return 0
    print(f"chosen: {c['material']}, {c['layers']}, {c['dynamics']} — the cheapest whose readings (each tier "
          f"with its own rest length) bias a fit by at most 1 σ against {doc['richest']}; Jm and the "
          "branches as given: their values decide this")
    return 0
