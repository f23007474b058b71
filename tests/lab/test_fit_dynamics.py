"""A viscoelastic simulated world ([sim.truth] model = "neo-hookean-viscoelastic") and `lab fit
--dynamics viscoelastic`: the world creeps within each level, the equilibrium fit calls that a
misfit, and tier 4 fitted to the run's voltage history recovers the world."""

from __future__ import annotations

import math

import numpy as np
import pytest

from analysis.dynamics import Stepper, Viscoelastic, angles_at
from drivers.clock import VirtualClock
from drivers.function_generator import FunctionGenerator
from drivers.sim.bench import SimSettings, SimulatedBench
from drivers.visa import open_resource
from lab.analysis_io import drive_history
from lab.config import DEFAULT_BENCH, bench_from_toml
from tests.lab.test_fit_runs import fit_json, make_run

TRUE = bench_from_toml(DEFAULT_BENCH.read_text()).actuator


def _visco_bench() -> str:
    t = DEFAULT_BENCH.read_text()
    assert "[sim.faults]" in t
    return t.replace("[sim.faults]", '[sim.truth]\nmodel = "neo-hookean-viscoelastic"\n\n[sim.faults]')


def test_the_stepper_is_tier_4s_integration_whatever_its_steps():
    v = Viscoelastic()
    tk = np.array([0.0, 1.0, 1.001, 3.0, 3.001, 8.0])
    vk = np.array([0.0, 0.0, 3000.0, 3000.0, 4500.0, 4500.0])
    times = np.linspace(0.1, 7.9, 40)
    ref, tf = angles_at(TRUE, v, times, tk, vk, rtol=1e-11)
    assert math.isnan(tf)
    for dt in (5e-4, 0.37):
        st, t, got = Stepper(TRUE, v), 0.0, []
        wanted = set(times.tolist())
        grid = np.unique(np.concatenate([np.arange(0.0, 8.0, dt), times, tk]))
        for t1 in grid[1:]:
            st.advance(t1 - t, float(np.interp(t, tk, vk)), float(np.interp(t1, tk, vk)))
            t = t1
            if t in wanted:
                got.append(st.angle)
        assert np.max(np.abs(np.array(got) - ref)) < 1e-7


def test_the_viscoelastic_world_creeps_during_a_level():
    clock = VirtualClock()
    cfg = bench_from_toml(_visco_bench())
    assert cfg.sim["truth_dynamics"] == "viscoelastic"
    with SimulatedBench(SimSettings(actuator=TRUE, truth_dynamics="viscoelastic", breakdown_spread=0.0),
                        clock) as bench:
        gen = FunctionGenerator(open_resource(bench.generator_address))
        gen.prepare(0.0, 6.0)
        gen.output(True)
        gen.set_dc(4.0)
        clock.sleep(0.5)
        bench.advance()
        early = bench.theta
        clock.sleep(5.0)
        bench.advance()
        late = bench.theta
        relaxed = bench.bending.equilibrium_angle(4000.0)
        assert early < late < relaxed  # the slow branch (τ = 20 s) relaxes towards the equilibrium angle
        assert late - early > 0.01 * relaxed
        gen.output(False)


def test_the_drive_history_keeps_the_operators_zero_volt_interval():
    time = np.array([0.1, 0.5, 1.1, 1.5, 5.1, 5.5])
    cmd = np.array([0.0, 0.0, 2000.0, 2000.0, 3000.0, 3000.0])
    seg = np.array([0, 0, 1, 1, 2, 2])
    events = [(0.0, "segment 0: baseline 0 V"), (1.0, "segment 1: 2 kV"), (2.0, "output to 0 V for the operator"),
              (5.0, "segment 2: 3 kV")]
    t, v = drive_history(time, cmd, seg, events, levels=True)
    assert np.all(np.diff(t) > 0)
    assert np.interp(1.5, t, v) == 2000.0 and np.interp(3.0, t, v) == 0.0 and np.interp(5.2, t, v) == 3000.0
    t2, v2 = drive_history(time, cmd, seg, [], levels=False)  # a continuous ramp: its samples
    assert list(v2[1:]) == list(cmd)


@pytest.fixture(scope="module")
def visco_run(tmp_path_factory):
    return make_run(tmp_path_factory.mktemp("visco"), _visco_bench())


def test_an_equilibrium_fit_to_a_creeping_world_is_a_misfit(visco_run):
    code, doc = fit_json(visco_run, "--free", "shear_modulus", "--no-write", "--no-profile")
    assert code == 1 and doc["success"] is False and "MISFIT" in doc["message"]


def test_tier_4_fitted_to_the_runs_history_recovers_the_world(visco_run):
    code, doc = fit_json(visco_run, "--free", "shear_modulus", "--dynamics", "viscoelastic", "--no-profile")
    assert code == 0, doc["message"]
    mu = doc["parameters"]["shear_modulus"]
    assert abs(mu["value"] - 15e3) < 3 * mu["sigma"], mu
    assert mu["sigma"] < 0.05 * 15e3
    assert doc["model"]["dynamics"] == "viscoelastic" and doc["model"]["relaxation_time"] == [0.01, 20.0]
    assert doc["p_value"] > 1e-3


@pytest.fixture(scope="module")
def richest_run(tmp_path_factory):
    t = _visco_bench().replace('"neo-hookean-viscoelastic"', '"gent-per-layer-viscoelastic"')
    return make_run(tmp_path_factory.mktemp("richest"), t)


def test_the_richest_world_is_fitted_back_by_the_richest_model_and_not_by_a_cheaper_one(richest_run):
    """Gent, per layer, viscoelastic: every layer and half creeping on its own. The per-layer
    equilibrium fit (no creep) is a misfit; the richest fit recovers the world."""
    code, doc = fit_json(richest_run, "--free", "shear_modulus", "--material", "gent", "--layers", "per-layer",
                         "--no-write", "--no-profile")
    assert code == 1 and "MISFIT" in doc["message"]
    code, doc = fit_json(richest_run, "--free", "shear_modulus", "--material", "gent", "--layers", "per-layer",
                         "--dynamics", "viscoelastic", "--no-profile")
    assert code == 0, doc["message"]
    mu = doc["parameters"]["shear_modulus"]
    assert abs(mu["value"] - 15e3) < 3 * mu["sigma"] and mu["sigma"] < 0.05 * 15e3, mu
    assert doc["model"]["layers"] == "per-layer" and doc["model"]["dynamics"] == "viscoelastic"
    assert doc["p_value"] > 1e-3
