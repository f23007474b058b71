"""Bench files are strict: every problem at once, by file and key; nothing energised, no file made."""

from __future__ import annotations

import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest

from lab.config import BENCHES, BenchError, bench_from_toml, load_bench
from tests.support.served import lab_command

BASE = (BENCHES / "simulated.toml").read_text()


@pytest.mark.parametrize("old, new, words", [
    ("gain = 1000.0", "gian = 2000.0", "amplifier.gian: unknown key"),
    ("current_monitor = 4e-3", "curent_monitor = 1e-3", "amplifier.curent_monitor: unknown key"),
    ('clock = "virtual"', 'clok = "real"', "bench.clok: unknown key"),
    ("baud = 115200", "buad = 9600", "laser.buad: unknown key"),
    ("lag_time = 0.02", "lagtime = 0.02", "sim.lagtime: unknown key"),
    ("seed = 1", 'seed = 1\nscene = "bogus"', "sim.scene"),
    ("seed = 1", 'seed = "abc"', "sim.seed"),
    ("laser_noise = 0.5e-6", "laser_noise = -1e-6", "sim.laser_noise"),
    ("lag_time = 0.02", "lag_time = -0.02", "sim.lag_time"),
    ("polarity = 1", "polarity = 1.5", "amplifier.polarity"),
    ("limit_voltage = 6500.0", "limit_voltage = 6500.0\nmax_output = 20e3", "amplifier.max_output"),
    ("gain = 1000.0", 'gain = "1000"', "amplifier.gain"),
    ('kind = "generator"', 'kind = "generator"\nadress = "x"', "source.adress: unknown key"),
    ('kind = "simulated"\n\n[actuator]', 'kind = "nidaqmx"\n\n[actuator]', "monitors.device: missing"),
    ("spring_rate = 200.0", "spring_rate = 200.0\nprestretch_long = 0.9", "actuator.prestretch_long"),
    ("[sim.faults]", "[sim.faults]\nbreakdown_at = 1.0", "sim.faults.breakdown_at: unknown fault"),
])
def test_each_mistake_is_an_error_naming_the_file_and_key(old, new, words):
    assert old in BASE, old
    bench_from_toml(BASE, "b.toml")  # the unchanged file is fine
    with pytest.raises(BenchError) as e:
        bench_from_toml(BASE.replace(old, new), "my_bench.toml")
    assert f"my_bench.toml: {words}" in str(e.value)


def test_every_problem_is_reported_at_once():
    text = BASE.replace("gain = 1000.0", "gian = 2000.0").replace("seed = 1", 'seed = "abc"').replace(
        "spring_rate = 200.0", "spring_rate = -1.0")
    with pytest.raises(BenchError) as e:
        bench_from_toml(text, "b.toml")
    msg = str(e.value)
    assert "3 problems" in msg and "amplifier.gian" in msg and "sim.seed" in msg and "actuator.spring_rate" in msg


def test_a_typo_in_a_bench_file_is_exit_2_with_no_file_and_no_traceback(tmp_path):
    bench = tmp_path / "typo.toml"
    bench.write_text(BASE.replace("gain = 1000.0", "gian = 2000.0"))
    p = subprocess.run([*lab_command(), "run", "bending_ramp_2_6kV", "--bench", str(bench), "--out",
                        str(tmp_path / "runs"), "--quiet"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and "typo.toml: amplifier.gian: unknown key" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "runs").exists()


def test_an_inverting_amplifier_runs_every_protocol_kind(tmp_path):
    """polarity = -1 benches could not run any protocol (the validator ignored polarity)."""
    from tests.support.runs import execute_on

    inv = bench_from_toml(BASE.replace("polarity = 1", "polarity = -1"), "inv.toml")
    inv = dataclasses.replace(inv, faults=dataclasses.replace(inv.faults, breakdown_voltage=1e9))
    for name in ("bending_ramp_2_6kV", "gripper_holds", "crawler_0_6kV", "bending_ramp_continuous"):
        res, sim = execute_on(tmp_path, name, inv)
        assert res.status == "completed", (name, res.reason)
        assert sim.peak_output > 3000.0 and sim.output == 0.0
        levels = [float(c.split()[-1]) for c in sim.generator.log if c.split()[0].endswith(("VOLT:OFFS", "VOLT:LOW"))]
        assert min(levels) < -2.0 and max(levels) <= 1e-12, name  # negative source volts only
