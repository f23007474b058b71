"""`lab model BENCH --protocol P`: which model tier this scene needs, and why (analysis.tiers)."""

from __future__ import annotations

import json

from analysis.errors import InputError
from lab.units import deg


def run_scene(args) -> int:
    """Every tier's error against the richest on the protocol's readings, its cost, and the cheapest
    the laser cannot tell from the richest."""
    import tomllib
    from pathlib import Path

    from analysis.actuator import load_actuator
    from analysis.dynamics import Viscoelastic
    from analysis.tiers import choose
    from protocols.load import load_protocol
    from protocols.plan import compile_plan

    from ..api import resolve_protocol
    from ..config import load_bench
    from ..scenes import scene_of_plan
    from .model_cmd import _floats

    if args.actuator is None:
        raise InputError("--protocol needs a bench or actuator file (its laser and actuator)")
    try:
        is_bench = "bench" in tomllib.loads(Path(args.actuator).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        is_bench = False
    surface, noise = "active", None
    if is_bench:
        cfg = load_bench(args.actuator)
        a, surface = cfg.actuator, cfg.laser["surface"]
        noise = cfg.sim.get("laser_noise", 0.5e-6) if cfg.kind == "simulated" else None
    else:
        a = load_actuator(args.actuator)
    if args.laser_noise is not None:
        noise = args.laser_noise * 1e-6
    if noise is None:
        raise InputError("--laser-noise (µm rms per sample) is needed: a hardware bench does not say it")
    protocol, _ = load_protocol(resolve_protocol(args.protocol))
    from analysis.curve import analyse

    spot = args.spot * 1e-3 if args.spot is not None else 0.5 * analyse(a).length
    scene = scene_of_plan(compile_plan(protocol), noise, surface, spot=spot)
    v = Viscoelastic(_floats(args.modulus_ratios, "--modulus-ratios"), _floats(args.relaxation_times,
                                                                               "--relaxation-times"))
    doc = choose(a, scene, v)
    doc.update(protocol=protocol.name, laser_noise=noise, readings=int(scene.volts.size))
    doc["units"].update(laser_noise="m")
    if args.json:
        print(json.dumps(doc, allow_nan=False))
        return 0
    r = doc["resolution_angle"]
    print(f"scene: {protocol.name}, {scene.volts.size} readings, laser {noise * 1e6:g} µm rms a sample; the "
          f"smallest angle a reading resolves: {deg(r['min'])} (median {deg(r['median'])})")
    print(f"  {'tier':42s} {'time':>10s} {'largest angle error':>20s} {'/ resolution':>13s}")
    for t in doc["tiers"]:
        name = f"{t['material']}, {t['layers']}, {t['dynamics']}"
        ratio = t["error_over_resolution"]
        rs = "fails apart" if ratio is None else f"{ratio:.3g}"
        print(f"  {name:42s} {t['seconds'] * 1e3:8.3g} ms {deg(t['angle_error_max']):>20s} {rs:>13s}")
    c = doc["chosen"]
    print(f"chosen: {c['material']}, {c['layers']}, {c['dynamics']} — the cheapest whose error the laser cannot "
          f"resolve at any reading (against {doc['richest']}; Jm and the branches as given: their values decide "
          "this)")
    return 0
