"""The tier choice: each tier's error against the richest on a scene's readings, and the cheapest
the laser cannot tell from it — which moves with the laser's noise and with the richer physics."""

from __future__ import annotations

from tests.support import inproc

import json

import numpy as np

from analysis.dynamics import Viscoelastic
from analysis.tiers import choose
from lab.config import BENCHES, DEFAULT_BENCH, bench_from_toml
from lab.scenes import scene_of_plan
from protocols.load import library_protocol, protocol_from_toml
from protocols.plan import compile_plan

A = bench_from_toml(DEFAULT_BENCH.read_text()).actuator
PLAN = compile_plan(protocol_from_toml(library_protocol("bending_ramp_2_6kV").read_text()))


def _chosen(doc) -> tuple[str, str, str]:
    c = doc["chosen"]
    return c["material"], c["layers"], c["dynamics"]


def test_a_precise_laser_needs_the_richest_and_a_coarse_one_does_not():
    fine = choose(A, scene_of_plan(PLAN, 0.5e-6))
    assert _chosen(fine) == ("gent", "per-layer", "viscoelastic")
    coarse = choose(A, scene_of_plan(PLAN, 5e-3))
    assert _chosen(coarse) != ("gent", "per-layer", "viscoelastic")
    assert next(t for t in coarse["tiers"] if (t["material"], t["layers"], t["dynamics"]) == _chosen(coarse)
                )["error_over_resolution"] <= 1.0


def test_when_the_richer_physics_is_negligible_the_papers_model_is_chosen():
    """Jm → ∞ and branches of negligible modulus: only the per-layer correction is left, and a laser
    that cannot see it gets tier 1, the cheapest."""
    a = A.with_(gent_limit=1e14)
    v = Viscoelastic(modulus_ratio=(1e-12,), relaxation_time=(1.0,))
    doc = choose(a, scene_of_plan(PLAN, 2e-3), v)
    assert _chosen(doc) == ("neo-hookean", "uniform", "equilibrium")
    by = {(t["material"], t["layers"], t["dynamics"]): t for t in doc["tiers"]}
    assert abs(by[("gent", "uniform", "equilibrium")]["angle_error_max"]
               - by[("neo-hookean", "uniform", "equilibrium")]["angle_error_max"]) < 1e-8
    assert by[("neo-hookean", "uniform", "equilibrium")]["seconds"] < by[("gent", "per-layer", "equilibrium")]["seconds"]


def test_lab_model_with_a_protocol_says_which_tier_and_why():
    p = inproc.lab("model", str(BENCHES / "simulated.toml"), "--protocol", "bending_ramp_2_6kV", "--json")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert len(doc["tiers"]) == 8 and doc["chosen"] is not None and doc["laser_noise"] == 0.5e-6
    assert doc["readings"] == 18 and np.isfinite(doc["resolution_angle"]["min"])
    bad = inproc.lab("model", str(BENCHES / "simulated.toml"), "--protocol", "crawler_0_6kV")
    assert bad.returncode == 2 and "crawler" in bad.stderr and "Traceback" not in bad.stderr


def test_the_choice_is_on_the_readings_with_each_tiers_own_rest_length():
    """28.4: each tier's angle was turned into a reading with tier 1's rest length; with Jm = 1000, one
    layer and weak branches the angles agreed to 0.023 of the resolution and neo-Hookean uniform was
    chosen, though its readings differ through a La 0.147 mm longer than Gent's."""
    a = A.with_(gent_limit=1000.0, active_layers=1)
    doc = choose(a, scene_of_plan(PLAN, 0.5e-6), Viscoelastic(modulus_ratio=(1e-4,), relaxation_time=(1.0,)))
    by = {(t["material"], t["layers"], t["dynamics"]): t for t in doc["tiers"]}
    neo = by[("neo-hookean", "uniform", "equilibrium")]
    assert neo["rest_length"] - by[("gent", "uniform", "equilibrium")]["rest_length"] > 1e-4
    assert neo["bias_bound_sigma"] > 1.0 and _chosen(doc)[0] == "gent"
    assert doc["chosen"]["bias_bound_sigma"] <= 1.0


def test_a_tier_that_cannot_describe_the_actuator_is_left_out_not_the_choice():
    """28.7: a neo-Hookean actuator with λ2p = 12 was refused with a Gent message: Gent's default Jm
    cannot hold that prestretch, and the tier choice ran every tier."""
    doc = choose(A.with_(prestretch_circ=12.0), scene_of_plan(PLAN, 0.5e-6))
    out = [t for t in doc["tiers"] if not t["applicable"]]
    assert out and all(t["material"] == "gent" and "gent_limit" in t["why"] for t in out)
    assert doc["chosen"] is not None and doc["chosen"]["material"] == "neo-hookean"
    assert "richest tier that applies" in doc["richest"]
