"""`lab sim serve` rehearses the rig: the same readings as the embedded simulator, and a film it
broke in one run is not a fresh one in the next."""

from __future__ import annotations

import os
import subprocess

import numpy as np
import pytest

from lab import api
from lab.runfile import open_run, read_samples, summarise
from tests.support.served import SIM_BENCH, Run, ServedRig, protocol

pytestmark = pytest.mark.skipif(os.name != "posix", reason="the served rig's signals are POSIX")

RAMP = """
[protocol]
kind = "bending_ramp"
name = "short ramp"
[ramp]
mode = "staircase"
start_voltage = 2000.0
stop_voltage = 3000.0
step = 500.0
dwell = 1.0
samples_per_step = 10
baseline = 1.0
[[laser_positions]]
from_voltage = 0.0
distance = 0.010
"""

HOLDS = """
[protocol]
kind = "step_hold"
name = "holds 2 and 3 kV"
[hold]
voltages = [2000.0, 3000.0]
hold = 1.0
rest = 0.5
sample_rate = 20.0
"""


def levels(path) -> dict[float, float]:
    """The median displacement over the second half of each level (m)."""
    with open_run(path) as f:
        s = read_samples(f)
    out = {}
    for v in np.unique(s["voltage_command"]):
        k = np.flatnonzero(s["voltage_command"] == v)
        out[float(v)] = float(np.nanmedian(s["displacement"][k[k.size // 2:]]))
    return out


def test_the_served_rig_reads_as_the_embedded_simulator(tmp_path):
    proto = protocol(tmp_path, RAMP)
    bench = tmp_path / "embedded.toml"
    bench.write_text(SIM_BENCH.replace('clock = "real"', 'clock = "virtual"'))
    embedded = levels(api.run(proto, bench, tmp_path / "embedded").path)
    rig = ServedRig(tmp_path)
    try:
        run = Run(rig, proto, "--unmonitored", stdin=subprocess.PIPE)
        run.wait_stderr("Move the laser spot to 10 mm")
        rig.move_spot(0.010)  # as a person moves the laser, then confirms
        run.proc.stdin.write(b"\n")
        run.proc.stdin.flush()
        code, _, err = run.wait()
        assert code == 0, err
        served = levels(run.file())
    finally:
        rig.close()
    assert sorted(served) == sorted(embedded) == [0.0, 2000.0, 2500.0, 3000.0]
    for v in (2000.0, 2500.0, 3000.0):
        assert served[v] == pytest.approx(embedded[v], rel=0.03, abs=2e-6), (v, served, embedded)
    assert embedded[3000.0] > embedded[2500.0] > embedded[2000.0] > embedded[0.0] + 1e-4  # it bends


def test_a_film_broken_in_one_run_fails_the_next_saying_so(tmp_path):
    rig = ServedRig(tmp_path, faults="breakdown_voltage = 2600.0")
    try:
        first = Run(rig, protocol(tmp_path, HOLDS), out=tmp_path / "first")
        code, _, err = first.wait()
        assert code == 0 and "breakdown" in summarise(first.file()).reason, err
        second = Run(rig, protocol(tmp_path, HOLDS, "again.toml"), out=tmp_path / "second")
        code, _, err = second.wait()
        s = summarise(second.file())
        assert code == 1 and s.status == "failed" and "never rose" in s.reason, (s.reason, err)
        assert abs(rig.output_now()) <= 1.0
    finally:
        rig.close()
