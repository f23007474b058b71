"""Hardware-clocked acquisition (lab/acquisition.py) on the simulated DAQ: holds exact to the
sample clock, the crawler at >= 100 samples a cycle, and every exit path at 0 V on the simulator's
own state, with the reason in the file."""

from __future__ import annotations

from tests.support import inproc

import dataclasses
import json
import os
import signal
import subprocess

import h5py
import numpy as np
import pytest

from analysis.crawler import crawl_speeds
from drivers.errors import InstrumentError
from drivers.sim.faults import Faults
from lab.config import BENCHES, BenchError, bench_from_toml, load_bench
from lab.preflight import validate
from lab.runfile import read_samples, summarise
from protocols.load import ProtocolError, library_protocol, protocol_from_toml
from protocols.plan import compile_plan
from tests.support import runs
from tests.support.runs import HOLD, RAMP, At
from tests.support.served import lab_command

DAQ_BENCH = BENCHES / "simulated_daq.toml"
CRAWLER_DAQ = BENCHES / "crawler_daq.toml"


GENERATOR_DAQ = (BENCHES / "simulated.toml").read_text().replace(  # a generator source, the DAQ acquiring
    '[monitors]\nkind = "simulated"\n', '[acquisition]\nkind = "daq"\nrate = 1000.0\nlaser_scale = 4e-3\n')


def clocked(path=DAQ_BENCH, **faults):
    cfg = bench_from_toml(GENERATOR_DAQ, "generator_daq.toml") if path == "generator" else load_bench(path)
    return dataclasses.replace(cfg, faults=Faults(**faults))


SOURCES = pytest.mark.parametrize("src", [DAQ_BENCH, "generator"], ids=["daq-source", "generator-source"])


def execute(tmp_path, text=HOLD, cfg=None, **kw):
    return runs.execute(tmp_path, text, cfg=cfg or clocked(), **kw)


def shipped(name: str) -> str:
    return library_protocol(name).read_text()


# ---------- timing: the DAQ's clock, not the host's ----------

def test_holds_last_exactly_their_samples_on_the_daq_clock(tmp_path):
    cfg = clocked()
    res, path = execute(tmp_path, shipped("gripper_holds"), cfg=cfg)
    assert res.status == "completed"
    rate = cfg.acquisition["rate"]
    with h5py.File(path, "r") as f:
        s = read_samples(f)
    t, cmd = s["time"], s["voltage_command"]
    assert np.array_equal(t, s["time_planned"])  # one clock: achieved is planned
    assert np.allclose(np.diff(t), 1.0 / rate, rtol=0, atol=1e-9)  # a constant interval, no gaps
    proto = protocol_from_toml(shipped("gripper_holds"))
    for v in proto.voltages:
        held = np.count_nonzero(cmd == v)
        assert held == round(proto.hold * rate)  # the hold's duration to one sample period
        k = np.nonzero(cmd == v)[0]
        assert np.all(np.diff(k) == 1)  # one unbroken stretch
    plan, _ = validate(proto, cfg.limits)
    assert res.samples == cfg.samples(plan) == t.size


@SOURCES
def test_held_stretches_taken_at_once_match_the_edge_by_edge_physics(src, tmp_path, monkeypatch):
    """The simulated DAQ takes a held, settled output's clock edges in one go (the film's lag in closed
    form): the samples are those of stepping edge by edge, to rounding."""
    from drivers.sim.bench import SimulatedBench

    text = shipped("bending_ramp_2_6kV").replace("dwell = 2.0", "dwell = 0.4").replace("stop_voltage = 6000.0",
                                                                                       "stop_voltage = 3000.0")
    (tmp_path / "fast").mkdir(), (tmp_path / "slow").mkdir()
    _, fast = execute(tmp_path / "fast", text, cfg=clocked(src, laser_invalid=[(0.7, 0.015)]))
    monkeypatch.setattr(SimulatedBench, "_held_edges", lambda self, *a: False)
    _, slow = execute(tmp_path / "slow", text, cfg=clocked(src, laser_invalid=[(0.7, 0.015)]))
    with h5py.File(fast, "r") as f, h5py.File(slow, "r") as g:
        a, b = read_samples(f), read_samples(g)
    assert a["time"].size == b["time"].size > 1000
    for name in ("voltage_monitor", "current_monitor", "displacement"):
        assert np.allclose(a[name], b[name], rtol=1e-9, atol=1e-12, equal_nan=True), name
    assert np.array_equal(np.isnan(a["displacement"]), np.isnan(b["displacement"]))
    assert np.isnan(a["displacement"]).sum() > 10  # the fault's edges read no target, both ways


def test_the_file_says_it_was_acquired_on_the_daq_clock(tmp_path):
    out = tmp_path / "runs"
    r = inproc.lab("run", "gripper_holds", "--bench", str(DAQ_BENCH), "--out", str(out), "--quiet")
    assert r.returncode == 0, r.stderr
    (path,) = out.glob("*.h5")
    with h5py.File(path, "r") as f:
        acq = json.loads(f.attrs["acquisition"])
        bench = json.loads(f.attrs["bench_resolved"])
    assert acq["clock"] == "daq" and acq["rate"] == 1000.0 and acq["protocol_rate"] == 20.0
    r = inproc.lab("inspect", str(path))
    assert "timed by daq at 1000 S/s" in r.stdout and "× serial" in r.stdout
    assert bench["acquisition"]["laser_scale"] == 4e-3 and bench["units"]["acquisition.laser_scale"] == "m/V"


def test_crawler_is_sampled_at_least_100_times_a_cycle(tmp_path):
    cfg = clocked(CRAWLER_DAQ)
    res, path = execute(tmp_path, shipped("crawler_0_6kV"), cfg=cfg)
    assert res.status == "completed", res.reason
    with h5py.File(path, "r") as f:
        s = read_samples(f)
    plan = compile_plan(protocol_from_toml(shipped("crawler_0_6kV")))
    sines = {i: seg.freq for i, seg in enumerate(plan) if seg.kind == "sine"}
    for i, f_hz in sines.items():
        n = np.count_nonzero(s["segment"] == i)
        assert n / (plan[i].duration * f_hz) >= 100  # samples per drive cycle
    speeds = crawl_speeds(s["time"], s["displacement"], s["segment"], sines)
    assert len(speeds) == 3 and all(sp.speed > 0 for sp in speeds)


@SOURCES
def test_staircase_with_a_laser_move_is_two_stretches_and_the_prompt_is_at_0_v(src, tmp_path):
    seen = []

    def patch(rig):
        move = rig.sim.move_laser

        def hand(distance):
            seen.append(rig.sim.source_voltage(rig.sim.clock.now()))
            move(distance)
        rig.operator.fn = hand
    res, path = execute(tmp_path, RAMP, cfg=clocked(src), patch=patch)
    assert res.status == "completed"
    assert seen == [0.0, 0.0]  # before the first stretch, and between the two: the source at 0 V
    with h5py.File(path, "r") as f:
        events = [m.decode() for m in f["events/message"][:]]
    assert sum("samples at 1000 S/s on the DAQ clock" in e for e in events) == 2


# ---------- every exit path at 0 V, on the simulator's truth ----------

@SOURCES
def test_normal_end(src, tmp_path):
    res, path = execute(tmp_path, cfg=clocked(src))
    assert res.status == "completed" and summarise(path).status == "completed"


@SOURCES
def test_breakdown_ends_the_ramp_within_a_block(src, tmp_path):
    cfg = clocked(src, breakdown_voltage=3200.0)
    res, path = execute(tmp_path, RAMP, cfg=cfg)
    assert res.status == "completed" and res.stop_kind == "breakdown"
    with h5py.File(path, "r") as f:
        s = read_samples(f)
        ev = {m.decode(): t for t, m in zip(f["events/time"][:], f["events/message"][:])}
    collapsed = np.nonzero((s["voltage_command"] > 3000) & (s["voltage_monitor"] < 1000))[0][0]
    t_safe = ev["safe state: confirmed"]
    block = cfg.acquisition["block"]
    assert t_safe - s["time"][collapsed] <= block + 3 / cfg.acquisition["rate"] + 1e-9  # within one block


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
@SOURCES
def test_signals(src, tmp_path, sig):
    res, path = execute(tmp_path, cfg=clocked(src), subscribers=(At(300, lambda: os.kill(os.getpid(), sig)),))
    assert res.status == "aborted" and signal.Signals(sig).name in res.reason
    assert summarise(path).status == "aborted"


@SOURCES
def test_exception_inside_the_daq_read(src, tmp_path):
    patch = runs.fail_on_call(lambda rig: rig.acquisition.backend, "read_ai")
    res, path = execute(tmp_path, cfg=clocked(src), patch=patch)
    assert res.status == "failed" and "RuntimeError: driver bug" in res.reason


@SOURCES
def test_buffer_overflow_ends_the_run_safely_with_the_reason(src, tmp_path):
    res, path = execute(tmp_path, cfg=clocked(src, daq_overflow_at=1.5))
    assert res.status == "failed" and res.stop_kind == "instrument_error"
    assert "buffer overflowed" in res.reason
    s = summarise(path)
    assert s.status == "failed" and "overflowed" in s.reason


def test_lost_daq_acquiring_for_a_generator_still_ends_safe(tmp_path):
    """Only the acquisition is gone: the generator is still there to be switched off, so the run
    fails on the lost device and its safe state is confirmed."""
    res, path = execute(tmp_path, cfg=clocked("generator", daq_disconnect_at=1.5))
    assert res.status == "failed" and res.stop_kind == "instrument_lost" and not res.safe_state_failures


def test_generator_commands_are_timed_by_the_device_and_seen_on_the_monitor(tmp_path):
    res, path = execute(tmp_path, cfg=clocked("generator"))
    assert res.status == "completed"
    with h5py.File(path, "r") as f:
        s = read_samples(f)
        events = [m.decode() for m in f["events/message"][:]]
    commanded = [e for e in events if " commanded within DAQ samples " in e]
    seen = [e for e in events if "seen on the voltage monitor at DAQ sample" in e]
    assert len(commanded) == 5 and len(seen) == 4  # baseline, 1 kV, rest, 2 kV, rest; the baseline is no step
    for v in (1000.0, 2000.0):  # on the virtual clock a command takes no time: exact holds here too
        assert np.count_nonzero(s["voltage_command"] == v) == 1000
    assert np.allclose(np.diff(s["time"]), 1e-3, rtol=0, atol=1e-9)


def test_lost_daq_is_reported_as_not_safe(tmp_path):
    """The device vanishes holding 1 kV: nothing can zero it from here; the run says so."""
    seen = {}
    res, path = execute(tmp_path, cfg=clocked(daq_disconnect_at=1.5), safe=False,
                        patch=lambda rig: seen.update(rig=rig))
    assert res.status == "failed" and "device gone" in res.reason and "SAFE STATE NOT CONFIRMED" in res.reason
    sim = seen["rig"].sim
    assert sim.source_voltage(sim.clock.now()) == pytest.approx(1.0)  # the truth, not hidden


@SOURCES
def test_amplifier_trip_is_output_lost(src, tmp_path):
    res, path = execute(tmp_path, cfg=clocked(src, overcurrent_at=1.5))
    assert res.status == "aborted" and res.stop_kind == "output_lost"


@SOURCES
def test_a_device_count_short_of_the_samples_read_fails_the_run(src, tmp_path, monkeypatch):
    from drivers.sim.daq_sim import SimulatedDaq

    monkeypatch.setattr(SimulatedDaq, "acquired", property(lambda self: 0))
    res, path = execute(tmp_path, cfg=clocked(src))
    assert res.status == "failed" and "the device counts 0 samples" in res.reason


def test_no_sample_beyond_the_limit_reaches_the_daq():
    from drivers.errors import SafetyError
    from lab.rig import Rig

    rig = Rig(dataclasses.replace(clocked(), limit_voltage=1500.0))
    try:
        with pytest.raises(SafetyError, match="not armed"):
            rig.load_clocked(np.array([0.0, 1000.0, 0.0]))
        rig.arm(confirmed=True)
        with pytest.raises(SafetyError, match="outside"):
            rig.load_clocked(np.array([0.0, 1000.0, 1500.1, 0.0]))
        assert rig.acquisition.backend._wave is None  # nothing was loaded
        rig.load_clocked(np.array([0.0, 1500.0, 0.0]))  # at the limit is allowed
        assert rig.acquisition.backend._wave.max() == pytest.approx(1.5)
    finally:
        rig.safe_state()
        rig.close()


def test_acquisition_read_rejects_a_malformed_block():
    from lab.acquisition import ClockedAcquisition

    class Bad:
        identity = "bad"

        def read_ai(self, n, timeout):
            return np.full((3, n), np.nan)
    cfg = clocked()
    acq = ClockedAcquisition(Bad(), cfg.acquisition, "ao0", (-10.0, 10.0), lambda v: v, lambda v: v)
    with pytest.raises(InstrumentError, match="non-finite"):
        acq.read(5)


# ---------- the bench and the plan against it ----------

def test_bench_file_errors():
    base = DAQ_BENCH.read_text()
    for change, words in (
        (("[acquisition]", "[monitors]\nkind = \"simulated\"\n[acquisition]"), "give [acquisition] or [monitors]"),
        (("rate = 1000.0", "rate = -5.0"), "acquisition.rate: must be > 0"),
        (("rate = 1000.0", "rate = 200000.0"), "is above what one AO line plays"),
        (("laser_scale = 4e-3", "laser_scael = 4e-3"), "acquisition.laser_scael: unknown key"),
        (('kind = "simulated"\nclock', 'kind = "hardware"\nclock'), "acquisition.device"),
    ):
        assert change[0] in base, change
        with pytest.raises(BenchError, match=words.replace("[", r"\[").replace("]", r"\]")):
            bench_from_toml(base.replace(*change, 1), "daq.toml")


def test_a_protocol_faster_than_the_daq_is_refused():
    cfg = dataclasses.replace(clocked(), acquisition={**clocked().acquisition, "rate": 10.0})
    with pytest.raises(ProtocolError, match="exceeds the bench's acquisition.rate"):
        validate(protocol_from_toml(HOLD), cfg.limits)


def test_on_the_real_clock_holds_are_exact_and_the_run_keeps_time(tmp_path):
    """`lab run` on a copy of the DAQ bench with clock = "real": the host's timing cannot shorten or
    stretch a hold, and the run takes the plan's time (generous bound: the host is shared)."""
    import time

    bench = tmp_path / "daq_real.toml"
    bench.write_text(DAQ_BENCH.read_text().replace('clock = "virtual"', 'clock = "real"', 1))
    proto = tmp_path / "hold.toml"
    proto.write_text(HOLD)
    out = tmp_path / "runs"
    t0 = time.monotonic()
    r = subprocess.run([*lab_command(), "run", str(proto), "--bench", str(bench), "--out", str(out), "--quiet"],
                       capture_output=True, text=True, timeout=120)
    wall = time.monotonic() - t0
    assert r.returncode == 0, r.stderr
    (path,) = out.glob("*.h5")
    with h5py.File(path, "r") as f:
        s = read_samples(f)
        assert f.attrs["clock"] == "real"
    rate = 1000.0
    assert np.allclose(np.diff(s["time"]), 1 / rate, rtol=0, atol=1e-9)
    for v in (1000.0, 2000.0):
        assert np.count_nonzero(s["voltage_command"] == v) == 1000  # 1.0 s holds, to the sample
    plan_s = 1.0 + 2 * (1.0 + 0.5)
    assert plan_s <= wall < plan_s + 30.0


def test_the_serial_reading_cross_checks_the_analog_scale(tmp_path):
    """`lab inspect` compares the LK-G's slow serial readings with the analog ones: right when the
    bench's laser_scale matches the controller, and the mismatch shown when it does not."""
    from lab.runfile import summarise

    cfg = clocked()
    cfg = dataclasses.replace(cfg, acquisition={**cfg.acquisition, "serial_check": 0.05})
    good, _ = execute(tmp_path, RAMP, cfg=cfg, name="good.h5")
    c = summarise(tmp_path / "good.h5").serial_check
    assert c["compared"] >= 20 and c["slope"] == pytest.approx(1.0, abs=2e-3) and c["rms_difference"] < 5e-6
    wrong = dataclasses.replace(cfg, sim={**cfg.sim, "laser_analog_scale": 4.4e-3})  # controller set to ±44 mm
    execute(tmp_path, RAMP, cfg=wrong, name="wrong.h5")
    c = summarise(tmp_path / "wrong.h5").serial_check
    assert c["slope"] == pytest.approx(4.0 / 4.4, rel=2e-3)
    r = inproc.lab("inspect", str(tmp_path / "wrong.h5"))
    assert r.returncode == 0 and "0.909" in r.stdout and "× serial" in r.stdout


class SlowOperator:
    """Takes ``seconds`` of the bench's clock to move the spot."""

    def __init__(self, rig, seconds):
        self.rig, self.seconds, self.until = rig, seconds, None

    def ask(self, distance):
        self.until, self.distance = self.rig.clock.now() + self.seconds, distance

    def answered(self):
        if self.rig.clock.now() < self.until:
            return False
        self.rig.sim.move_laser(self.distance)
        return True


@SOURCES
def test_the_monitors_stay_watched_during_an_operator_prompt(src, tmp_path):
    """Between stretches the AI task runs alone: a current spike while the operator works stops the run."""
    def patch(rig):
        rig.operator = SlowOperator(rig, 2.0)
    res, path = execute(tmp_path, RAMP, cfg=clocked(src, overcurrent_at=1.0), patch=patch)
    assert res.status == "aborted" and res.stop_kind in ("current_trip", "breakdown", "output_lost"), res.reason
    with h5py.File(path, "r") as f:
        assert f["samples/time"].size == 0  # it happened in the first prompt, before any stretch was recorded
    quiet, _ = execute(tmp_path, RAMP, cfg=clocked(src), patch=patch, name="quiet.h5")
    assert quiet.status == "completed"  # a prompt with nothing wrong passes


def test_monitor_bandwidth_smooths_a_step_as_a_first_order_filter():
    """[sim] monitor_bandwidth: the voltage monitor rises to 1 - 1/e of a step in 1/(2 pi f)."""
    from drivers.sim.daq_sim import SimulatedDaq

    cfg = clocked()
    cfg = dataclasses.replace(cfg, sim={**cfg.sim, "monitor_bandwidth": 100.0, "monitor_noise": 0.0})
    from lab.rig import sim_settings
    from drivers.sim.bench import SimulatedBench

    with SimulatedBench(sim_settings(cfg, paced=False)) as bench:
        daq = SimulatedDaq(bench, laser_scale=4e-3)
        daq.configure("ao0", ["voltage_monitor"], 100_000.0, (-10.0, 10.0))
        daq.write_ao(np.concatenate([np.full(5000, 1.0), [0.0]]))
        daq.start()
        v = daq.read_ai(2000, timeout=10.0)[0] * 1e3  # output volts
    tau = 1.0 / (2 * np.pi * 100.0)
    k = int(np.argmax(v > (1 - np.exp(-1)) * 1000.0))
    assert k / 100_000.0 == pytest.approx(tau, rel=0.05)


@SOURCES
def test_an_unanswered_prompt_times_out_safely(src, tmp_path):
    """The operator never confirms the move: the run ends `aborted` (operator) at the prompt timeout."""
    def patch(rig):
        rig.operator = SlowOperator(rig, 1e9)
    text = RAMP + "\n[stop]\nprompt_timeout = 2.0\n"
    res, path = execute(tmp_path, text, cfg=clocked(src), patch=patch)
    assert res.status == "aborted" and res.stop_kind == "operator" and "prompt_timeout" in res.reason


def test_a_generator_error_while_it_plays_ends_the_run(tmp_path):
    """With DAQ acquisition the generator's error queue is still polled while a waveform plays."""
    res, path = execute(tmp_path, shipped("bending_ramp_continuous"), cfg=clocked("generator", visa_error_at=3.0))
    assert res.status == "failed" and res.stop_kind == "instrument_error" and "Queue overflow" in res.reason
    assert res.samples < 5500  # within a check period (1 s at 1 kS/s) of the error, not at the 51 s ramp's end


def test_a_display_that_fails_on_the_daq_clock_is_dropped_not_the_run(tmp_path):
    """26.6: on the clocked path a subscriber's error ended the run `failed`; it is dropped, as polled."""
    gone = runs.GoneDisplay()
    res, path = execute(tmp_path, subscribers=(gone,))
    assert res.status == "completed", res.reason
    assert gone.samples == 10  # dropped at its failure, never called again
    with h5py.File(path, "r") as f:
        assert any(b"GoneDisplay dropped: BrokenPipeError" in m for m in f["events/message"][:])
