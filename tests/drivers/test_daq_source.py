"""A DAQ analog output as the source: every exit path of a run ends at 0 V on the line (asserted on
the simulator's own state), the NI-DAQmx backend asks the hardware for the right things (a
recording fake of nidaqmx's Task), the bench file and the watchdog."""

from __future__ import annotations

import dataclasses
import io
import json
import os
import signal
import sys

import h5py
import numpy as np
import pytest
from nidaqmx.constants import AcquisitionType

from analysis.crawler import crawl_speeds
from analysis.crawler_model import DEFAULT_FEET, crawl
from analysis.dynamics import Viscoelastic
from drivers.daq_source import DaqSource, NidaqmxAo
from drivers.errors import InstrumentLost, SafetyError
from drivers.sim.faults import Faults
from lab import watchdog
from lab.config import BENCHES, BenchError, bench_from_toml, load_bench
from lab.rig import Rig
from lab.runfile import read_samples, summarise
from protocols.load import library_protocol, protocol_from_toml
from protocols.plan import compile_plan
from tests.support import runs
from tests.support.runs import HOLD, RAMP, At

DAQ_BENCH = BENCHES / "simulated_daq.toml"


def shipped(name: str) -> str:
    return library_protocol(name).read_text()


def daq_bench(**faults):
    """The DAQ-source bench with the laser polled over its serial link and the monitors on demand
    (the software-timed path; tests/lab/test_clocked.py runs the shipped bench's DAQ clock)."""
    return dataclasses.replace(load_bench(DAQ_BENCH), faults=Faults(**faults), acquisition=None,
                               monitors={"kind": "simulated"})


def line_level(rig: Rig) -> float:
    """The source volts on the DAQ line now, from the simulator's truth."""
    sim = rig.sim
    return sim.source_voltage(sim.clock.now())


def execute(tmp_path, text=HOLD, cfg=None, **kw):
    """tests.support.runs.execute on the DAQ bench: it asserts the simulator ended safe (DAQ line
    at 0 V, amplifier at 0 V, the bench's generator never switched on)."""
    return runs.execute(tmp_path, text, cfg=cfg or daq_bench(), **kw)


def test_normal_end_and_the_levels_it_drove(tmp_path):
    res, path = execute(tmp_path)
    assert res.status == "completed" and res.reason == "protocol finished"
    s = read_samples(h5py.File(path, "r"))
    held = s["voltage_command"] == 2000.0
    assert np.median(s["voltage_monitor"][held][-5:]) == pytest.approx(2000.0, rel=0.01)  # the DAQ drove it


def test_staircase_to_breakdown(tmp_path):
    res, path = execute(tmp_path, RAMP, cfg=daq_bench(breakdown_voltage=3200.0))
    assert res.status == "completed" and "breakdown" in res.reason


def test_continuous_ramp_is_one_clocked_waveform_ending_at_0_v(tmp_path):
    res, path = execute(tmp_path, shipped("bending_ramp_continuous"))
    assert res.status == "completed"
    s = read_samples(h5py.File(path, "r"))
    assert s["voltage_monitor"].max() > 4000.0


def test_sinusoid_drives_the_crawler(tmp_path):
    cfg = load_bench(BENCHES / "crawler.toml")
    src = {"kind": "daq", "channel": "ao0", "range": [-10.0, 10.0], "load": "INF"}
    cfg = dataclasses.replace(cfg, source=src)
    res, path = execute(tmp_path, shipped("crawler_0_6kV"), cfg=cfg)
    assert res.status == "completed"
    s = read_samples(h5py.File(path, "r"))
    plan = compile_plan(protocol_from_toml(shipped("crawler_0_6kV")))
    speeds = crawl_speeds(s["time"], s["displacement"], s["segment"],
                          {i: seg.freq for i, seg in enumerate(plan) if seg.kind == "sine"})
    # the scene's physics (fitted to the paper's 15, 22.5, 26.3 mm/s), reached through the DAQ's waveform
    expected = [crawl(cfg.actuator, Viscoelastic(), DEFAULT_FEET, f).speed for f in (10.0, 15.0, 20.0)]
    assert [c.speed for c in speeds] == pytest.approx(expected, rel=2e-3)
    assert [c.speed for c in speeds] == pytest.approx([15e-3, 22.5e-3, 26.3e-3], rel=0.03)
    assert s["voltage_monitor"].max() == pytest.approx(6000.0, rel=0.02)


def test_exception_inside_a_driver(tmp_path):
    res, path = execute(tmp_path, patch=runs.fail_on_call(lambda rig: rig.laser, "read"))
    assert res.status == "failed" and "RuntimeError: driver bug" in res.reason


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_signals(tmp_path, sig):
    res, path = execute(tmp_path, subscribers=(At(25, lambda: os.kill(os.getpid(), sig)),))
    assert res.status == "aborted" and signal.Signals(sig).name in res.reason


def test_lost_laser(tmp_path):
    res, path = execute(tmp_path, cfg=daq_bench(laser_disconnect_at=1.5))
    assert res.status == "failed" and "instrument lost" in res.reason


def test_lost_daq_is_reported_as_not_safe(tmp_path):
    """The worst case: the device vanishes holding 1 kV. Nothing can zero it from here; the run
    says so (failed, SAFE STATE NOT CONFIRMED), and on hardware the watchdog retries."""
    seen = {}
    res, path = execute(tmp_path, cfg=daq_bench(daq_disconnect_at=1.5), safe=False,
                        patch=lambda rig: seen.update(rig=rig))
    assert res.status == "failed" and "SAFE STATE NOT CONFIRMED" in res.reason
    assert "device gone" in res.reason and res.safe_state_failures
    assert line_level(seen["rig"]) == pytest.approx(1.0)  # still 1 kV's worth: the truth, not hidden
    assert summarise(path).status == "failed"


def test_the_daq_source_refuses_what_the_bench_does_not_allow():
    cfg = daq_bench()
    rig = Rig(cfg)
    try:
        with pytest.raises(SafetyError, match="not armed"):
            rig.set_level(1000.0)
        rig.arm(confirmed=True)
        with pytest.raises(SafetyError, match="outside"):
            rig.set_level(cfg.limit_voltage + 1.0)
        src = rig.source.line
        with pytest.raises(SafetyError, match="outside the source range"):
            src.set_dc(-0.5)
        with pytest.raises(SafetyError, match="start and end at 0 V"):
            src.play(np.linspace(0.0, 5.0, 100), 1000.0)
        with pytest.raises(SafetyError, match="sample rate"):
            src.play(np.zeros(10), 1e9)
        assert line_level(rig) == 0.0
    finally:
        rig.safe_state()
        rig.close()


# ---------- NI-DAQmx backend, against a recording fake of nidaqmx's Task ----------

def test_nidaqmx_source_levels_waveforms_and_safe_state(fake_nidaqmx):
    src = DaqSource(NidaqmxAo("Dev1", "ao0", (-10.0, 10.0)), (-10.0, 10.0))
    src.prepare(0.0, 6.5)
    assert fake_nidaqmx.level == 0.0
    src.set_dc(2.0)
    src.set_dc(3.0)  # the same on-demand task, not a new one per level
    assert fake_nidaqmx.level == 3.0 and len(fake_nidaqmx.tasks) == 1
    wave = np.concatenate([np.linspace(0.0, 5.0, 3000), np.linspace(5.0, 0.0, 2001)])
    src.play(wave, 1000.0)  # the level's task is closed first, or the line would be reserved
    assert ("timing", 1000.0, AcquisitionType.FINITE, wave.size) in fake_nidaqmx.log
    assert fake_nidaqmx.level == 0.0  # played whole: rests at its last sample
    seg = compile_plan(protocol_from_toml(
        "[protocol]\nkind='sinusoid'\nname='s'\n[drive]\nlow_voltage=2000.0\nhigh_voltage=6000.0\n"
        "frequencies=[20.0]\ncycles=3\nsettle_time=0.0\n"))[0]
    src.play(seg.render(4000.0) / 1000.0, 4000.0)  # a raised-low sine: ramps back to 0 V inside the waveform
    assert fake_nidaqmx.level == 0.0
    with pytest.raises(SafetyError, match="start and end at 0 V"):
        src.play(np.full(100, 2.0), 1000.0)  # a waveform resting at a raised level is refused
    src.set_dc(4.0)
    assert src.safe_state() == []
    assert fake_nidaqmx.level == 0.0 and all(t.closed for t in fake_nidaqmx.tasks)


def test_nidaqmx_source_lost_device_is_typed_and_reported(fake_nidaqmx):
    src = DaqSource(NidaqmxAo("Dev1", "ao0", (-10.0, 10.0)), (-10.0, 10.0))
    src.prepare(0.0, 6.5)
    src.set_dc(2.0)
    fake_nidaqmx.fail = True
    with pytest.raises(InstrumentLost, match="Dev1/ao0"):
        src.set_dc(3.0)
    failures = src.safe_state()
    assert failures and "0 V" in failures[-1]


def test_watchdog_zeroes_the_daq_line_when_the_run_dies(fake_nidaqmx, monkeypatch, tmp_path):
    """In-process, against the recording fake: EOF on the pipe trips, ``done`` stands down.
    (run_pid -1 is nobody's parent: nothing is killed.) The real-process tests are in test_crash."""
    spec = json.dumps({"source": {"kind": "daq", "device": "Dev1", "channel": "ao0"}, "run_pid": -1,
                       "timeout": 0.4, "window": 2.0, "log": str(tmp_path / "wd.log")})
    fake_nidaqmx.level = 4.0
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(b"")))  # the pipe closed without "done"
    assert watchdog.main([spec]) == 0
    assert fake_nidaqmx.level == 0.0
    assert "TRIP" in (tmp_path / "wd.log").read_text() and "safe state confirmed" in (tmp_path / "wd.log").read_text()
    fake_nidaqmx.level = 4.0
    monkeypatch.setattr(sys, "stdin", io.TextIOWrapper(io.BytesIO(b"beat\ndone\n")))  # a clean end: stand down
    assert watchdog.main([spec]) == 0
    assert fake_nidaqmx.level == 4.0


# ---------- the bench file ----------

def test_daq_bench_file_errors():
    base = DAQ_BENCH.read_text()
    cfg = bench_from_toml(base)
    assert cfg.source == {"kind": "daq", "device": None, "channel": "ao0", "range": [-10.0, 10.0],
                          "hardware_watchdog": None, "chassis": None}
    for change, words in ((('channel = "ao0"', "channel = 1"), "analog output line"),
                          (("range = [-10.0, 10.0]", "range = [0.0, 5.0]"), "does not hold the source range"),
                          (("range = [-10.0, 10.0]", "range = [1.0, -1.0]"), "low < high"),
                          (('channel = "ao0"', 'channel = "ao0"\nload = "50"'), "no load setting"),
                          (('kind = "simulated"', 'kind = "hardware"'), "source.device")):
        with pytest.raises(BenchError, match=words):
            bench_from_toml(base.replace(*change, 1))


# ---------- the amplifier's monitors on NI-DAQmx analog inputs ----------

NI_MONITORS = {"kind": "nidaqmx", "device": "Dev1", "voltage_channel": "ai0", "current_channel": "ai1",
               "range": [-10.0, 10.0]}


def wired_to_the_simulator(fake_nidaqmx):
    """The fake's analog inputs read the simulated amplifier's monitor outputs."""
    def patch(rig):
        fake_nidaqmx.ai_source = rig.sim.monitors
    return patch


def test_ni_monitors_feed_the_breakdown_stop(tmp_path, fake_nidaqmx):
    cfg = dataclasses.replace(load_bench(), monitors=NI_MONITORS, faults=Faults(breakdown_voltage=3200.0))
    res, path = execute(tmp_path, RAMP, cfg=cfg, patch=wired_to_the_simulator(fake_nidaqmx))
    assert res.status == "completed" and "breakdown" in res.reason
    assert ("ai_chan", "Dev1/ai0", {"min_val": -10.0, "max_val": 10.0}) in fake_nidaqmx.log
    assert ("ai_chan", "Dev1/ai1", {"min_val": -10.0, "max_val": 10.0}) in fake_nidaqmx.log
    s = read_samples(h5py.File(path, "r"))
    reads = fake_nidaqmx.log.count(("read",))  # one on-demand read per sample, and the interlock's own ticks
    assert reads >= len(s["time"]) and reads >= 20 * s["time"][-1] * 0.9  # interlocks at >= 20 Hz
    held = s["voltage_command"] == 3000.0
    assert np.median(s["voltage_monitor"][held]) == pytest.approx(3000.0, rel=0.01)


def test_ni_monitors_lost_mid_run_end_safe(tmp_path, fake_nidaqmx):
    patch_sim = wired_to_the_simulator(fake_nidaqmx)

    def patch(rig):
        patch_sim(rig)
        calls = {"n": 0}
        real = fake_nidaqmx.ai_source

        def failing():
            calls["n"] += 1
            if calls["n"] == 30:
                fake_nidaqmx.fail = True
            return real()
        fake_nidaqmx.ai_source = failing
    cfg = dataclasses.replace(load_bench(), monitors=NI_MONITORS)
    res, path = execute(tmp_path, cfg=cfg, patch=patch)
    assert res.status == "failed" and "instrument lost: DAQ monitors" in res.reason


def test_ni_monitor_bench_keys():
    base = load_bench().text.replace('[monitors]\nkind = "simulated"',
                                     '[monitors]\nkind = "nidaqmx"\ndevice = "Dev1"')
    assert bench_from_toml(base).monitors == NI_MONITORS
    with pytest.raises(BenchError, match="monitors.device"):
        bench_from_toml(base.replace('device = "Dev1"', ""))
    with pytest.raises(BenchError, match="monitors.range"):
        bench_from_toml(base.replace('device = "Dev1"', 'device = "Dev1"\nrange = [5.0, 5.0]'))
    with pytest.raises(BenchError, match="monitors.kind"):
        bench_from_toml(base.replace('kind = "nidaqmx"', 'kind = "scope"'))
