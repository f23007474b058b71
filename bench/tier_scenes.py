"""Speed against error of every tier on the shipped scenes, and tier 4 on its hard cases, in one run.

    python bench/tier_scenes.py

Scenes (the shipped simulated bench's actuator, the laser at its 0.5 µm): the staircase ramp, the
continuous ramp, the gripper's holds (spot at 35 mm) — each tier's time for the scene's readings
and its largest angle error against the richest (analysis.tiers) — and the crawler at 10, 15,
20 Hz: the stride from the equilibrium angle (no branches, no inertia) against tier 4 on its feet.
And what the richest would be off by if composed additively from three cheaper tiers.
Tier 4's speed for each material and layer choice, and its hard cases: a fast branch τ from 1e-5 s to 1 s under the 20 Hz, 0-6 kV drive: time per
simulated second (best of 3), with DOP853 alone beside it (the stiff switch to Rodas5 off), and the
error against the independent Radau integration of tests/analysis.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from analysis.crawler_model import DEFAULT_FEET, bending, stride  # noqa: E402
from analysis.dynamics import Viscoelastic, simulate  # noqa: E402
from analysis.tiers import choose, resolution, tier_angles  # noqa: E402
from lab.config import BENCHES, load_bench  # noqa: E402
from lab.scenes import scene_of_plan  # noqa: E402
from protocols.load import library_protocol, protocol_from_toml  # noqa: E402
from protocols.plan import compile_plan  # noqa: E402


def scenes() -> None:
    cfg = load_bench(BENCHES / "simulated.toml")
    a = cfg.actuator
    print("| scene | tier | time | largest angle error vs richest | largest reading error / σ | bias bound |")
    print("|---|---|---|---|---|---|")
    for name in ("bending_ramp_2_6kV", "bending_ramp_continuous", "gripper_holds"):
        plan = compile_plan(protocol_from_toml(library_protocol(name).read_text()))
        doc = choose(a, scene_of_plan(plan, 0.5e-6, cfg.laser["surface"], spot=0.035))
        for t in doc["tiers"]:
            tier = f"{t['material']}, {t['layers']}, {t['dynamics']}"
            if not t["applicable"]:
                print(f"| {name} | {tier} | does not apply | | | |")
                continue
            r, b = t["error_over_resolution"], t["bias_bound_sigma"]
            print(f"| {name} | {tier} | {t['seconds'] * 1e3:.3g} ms | {math.degrees(t['angle_error_max']):.3g}° | "
                  f"{'fails apart' if r is None else f'{r:.3g}'} | {'' if b is None else f'{b:.3g} σ'} |")
        c = doc["chosen"]
        print(f"| {name} | chosen: {c['material']}, {c['layers']}, {c['dynamics']} | | | | |")
    additive(cfg)


def additive(cfg) -> None:
    """What composing the richest would cost: the per-layer Gent equilibrium plus the uniform Gent
    film's viscoelastic departure, against the richest built as one model (each layer its branches)."""
    a, v = cfg.actuator, Viscoelastic()
    print("\n| scene | per-layer eq. + uniform visco. departure, vs the richest | / resolution |")
    print("|---|---|---|")
    for name in ("bending_ramp_2_6kV", "bending_ramp_continuous", "gripper_holds"):
        plan = compile_plan(protocol_from_toml(library_protocol(name).read_text()))
        sc = scene_of_plan(plan, 0.5e-6, cfg.laser["surface"], spot=0.035)
        rich = tier_angles(a, sc, ("gent", "per-layer", "viscoelastic"), v)
        comp = (tier_angles(a, sc, ("gent", "per-layer", "equilibrium"), v)
                + tier_angles(a, sc, ("gent", "uniform", "viscoelastic"), v)
                - tier_angles(a, sc, ("gent", "uniform", "equilibrium"), v))
        ok = np.isfinite(rich) & np.isfinite(comp)
        d = np.abs(comp - rich)[ok]
        r = d / resolution(a, sc, rich)[ok]
        print(f"| {name} | {math.degrees(d.max()):.3g}° | {r.max():.3g} |")


def crawler() -> None:
    a = load_bench(BENCHES / "crawler.toml").actuator
    eq = Viscoelastic(modulus_ratio=(0.0,), relaxation_time=(1.0,), inertia=0.0)
    print("\n| crawler | stride, equilibrium θ(t) | stride, tier 4 on its feet | time (eq / tier 4) |")
    print("|---|---|---|---|")
    for f in (10.0, 15.0, 20.0):
        t0 = time.perf_counter()
        s_eq = stride(bending(a, eq, f), DEFAULT_FEET)
        t1 = time.perf_counter()
        s_v = stride(bending(a, Viscoelastic(), f), DEFAULT_FEET)
        t2 = time.perf_counter()
        print(f"| {f:g} Hz | {s_eq.stride * 1e3:.3f} mm | {s_v.stride * 1e3:.3f} mm | "
              f"{(t1 - t0) * 1e3:.0f} / {(t2 - t1) * 1e3:.0f} ms |")


def tier4_speed() -> None:
    """Tier 4 under the crawler's 0-6 kV, 20 Hz drive at rtol 1e-10 (the default branches): time per
    simulated second, best of 3, and the error against each model's independent Radau integration."""
    from tests.analysis.test_dynamics import CRAWLER, _reference
    from tests.analysis.test_layer_dynamics import _reference as layers_reference

    v = Viscoelastic()
    print("\n| tier 4, 0-6 kV at 20 Hz | steps / simulated s | time / simulated s | vs real time | error vs Radau (0.3 s) |")
    print("|---|---|---|---|---|")
    for material, layers in (("neo-hookean", "uniform"), ("gent", "uniform"), ("neo-hookean", "per-layer"),
                             ("gent", "per-layer")):
        t = np.linspace(0, 1.0, 2001)
        simulate(CRAWLER, v, t[:3], ("sine", 6000.0, 20.0), material, layers=layers)
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            tr = simulate(CRAWLER, v, t, ("sine", 6000.0, 20.0), material, layers=layers)
            best = min(best, time.perf_counter() - t0)
        err = ""
        if material == "neo-hookean":  # the references are written for the neo-Hookean film
            ts = np.linspace(0, 0.3, 301)
            got = simulate(CRAWLER, v, ts, ("sine", 6000.0, 20.0), material, layers=layers)
            ref = (_reference if layers == "uniform" else layers_reference)(CRAWLER, v, ts, 6000.0, 20.0)
            err = f"{np.nanmax(np.abs(got.angle - ref)):.1e} rad"
        print(f"| {material}, {layers} ({tr.xi.shape[1] + 2} states) | {tr.steps:,} | {best * 1e3:.2f} ms | "
              f"{1 / best:,.0f}× | {err} |")


def stiff() -> None:
    from tests.analysis.test_dynamics import CRAWLER, _reference

    print("\n| fast branch τ | steps / simulated s (Rodas5's) | time / simulated s | vs real time | DOP853 alone "
          "| error vs Radau (0.3 s) |")
    print("|---|---|---|---|---|---|")
    for tau in (1e-5, 3e-5, 1e-4, 3e-4, 1e-3, 1e-2, 1.0):
        v = Viscoelastic(modulus_ratio=(1.0, 0.5), relaxation_time=(tau, 20.0))
        t = np.linspace(0, 1.0, 2001)
        simulate(CRAWLER, v, t[:3], ("sine", 6000.0, 20.0))
        best = {}
        for stiff_ok in (True, False):
            best[stiff_ok] = math.inf
            for _ in range(3):
                t0 = time.perf_counter()
                tr = simulate(CRAWLER, v, t, ("sine", 6000.0, 20.0), stiff=stiff_ok)
                best[stiff_ok] = min(best[stiff_ok], time.perf_counter() - t0)
                if stiff_ok:
                    auto = tr
        ts = np.linspace(0, 0.3, 301)
        got = simulate(CRAWLER, v, ts, ("sine", 6000.0, 20.0))
        err = np.nanmax(np.abs(got.angle - _reference(CRAWLER, v, ts, 6000.0, 20.0)))
        dt, dt_e = best[True], best[False]
        print(f"| {tau:g} s | {auto.steps:,} ({auto.stiff_steps:,}) | {dt * 1e3:.1f} ms | {1 / dt:,.0f}× | "
              f"{dt_e * 1e3:.1f} ms ({1 / dt_e:,.0f}×) | {err:.1e} rad |")


if __name__ == "__main__":
    scenes()
    crawler()
    tier4_speed()
    stiff()
