"""Every exit path of a run ends at 0 V with the output off, asserted on the simulator's own state."""

from __future__ import annotations

import dataclasses
import os
import shutil
import signal
import time
import tracemalloc

import h5py
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lab.recorder import Recorder
from lab.runfile import read_samples, summarise
from protocols.load import ProtocolError, protocol_from_toml
from lab.preflight import validate
from tests.support.runs import HOLD, RAMP, At, GoneDisplay, bench, execute, fail_on_call

def test_normal_end(tmp_path):
    res, path = execute(tmp_path)
    assert res.status == "completed" and res.reason == "protocol finished"
    s = summarise(path)
    assert s.status == "completed" and s.samples == res.samples == 20 + 2 * 20 + 2 * 10


def test_exception_inside_a_driver(tmp_path):
    res, path = execute(tmp_path, patch=fail_on_call(lambda rig: rig.laser, "read"))
    assert res.status == "failed" and "RuntimeError: driver bug" in res.reason
    assert summarise(path).status == "failed"


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, *([signal.SIGTSTP] if hasattr(signal, "SIGTSTP") else [])])
def test_signals(tmp_path, sig):
    """Ctrl-Z (SIGTSTP) too: stopping a run would leave its level on, so it ends safe and stamped."""
    res, path = execute(tmp_path, subscribers=(At(25, lambda: os.kill(os.getpid(), sig)),))
    assert res.status == "aborted" and signal.Signals(sig).name in res.reason
    assert summarise(path).status == "aborted"
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handlers restored


def test_breakdown_ends_the_ramp_as_asked(tmp_path):
    res, path = execute(tmp_path, RAMP, cfg=bench(breakdown_voltage=3200.0))
    assert res.status == "completed" and "breakdown" in res.reason
    s = read_samples(h5py.File(path, "r"))
    assert s["voltage_command"][-1] == pytest.approx(3500.0)


def test_a_film_shorted_before_its_first_level_fails_the_run_not_completes_it(tmp_path):
    """A breakdown is only a breakdown after the output has followed a command: a film already shorted
    (broken in an earlier run) draws the current limit at 0 V from its first level on."""
    res, path = execute(tmp_path, RAMP, cfg=bench(breakdown_voltage=150.0))  # gives way on the first rise
    assert res.status == "failed" and "never rose" in res.reason
    assert summarise(path).status == "failed"
    from lab.runfile import ending, open_run
    with open_run(path) as f:
        assert ending(f, path).stop_kind == "shorted"


def test_current_trip_interlock(tmp_path):
    text = HOLD + "\n[stop]\ncurrent_trip = 15e-6\n"
    leaky = dataclasses.replace(bench(), sim={**bench().sim, "leak_resistance": 1e8})  # 10 µA per kV
    res, path = execute(tmp_path, text, cfg=leaky)
    assert res.status == "aborted" and res.reason.startswith("interlock: current trip")
    s = read_samples(h5py.File(path, "r"))
    assert s["voltage_command"][-1] == 2000.0  # 1 kV (10 µA) held; 2 kV (20 µA) tripped


def test_overcurrent_on_the_amplifier(tmp_path):
    res, _ = execute(tmp_path, cfg=bench(overcurrent_at=1.5))
    assert res.status == "aborted" and "amplifier output lost" in res.reason  # a trip is not a breakdown


def test_monitor_departing_from_the_command(tmp_path):
    def patch(rig):
        real = rig.sim.monitors
        rig.sim.monitors = lambda: (real()[0] * 0.8, real()[1])
    res, _ = execute(tmp_path, patch=patch)
    assert res.status == "aborted" and "departs from the command" in res.reason


def test_laser_invalid_streak(tmp_path):
    res, _ = execute(tmp_path, cfg=bench(laser_invalid=[(1.2, 100.0)]))
    assert "laser lost" in res.reason and res.status == "completed"


def test_lost_laser(tmp_path):
    res, path = execute(tmp_path, cfg=bench(laser_disconnect_at=1.5))
    assert res.status == "failed" and "instrument lost" in res.reason
    assert summarise(path).samples > 0


def test_generator_error_queue_and_dropped_link(tmp_path):
    res, _ = execute(tmp_path, cfg=bench(visa_error_at=1.2))
    assert res.status == "failed" and "Queue overflow" in res.reason
    res, _ = execute(tmp_path, cfg=bench(generator_disconnect_at=1.2), name="drop.h5")
    assert res.status == "failed" and res.safe_state_failures == []  # made safe on a fresh connection


def test_garbled_serial_bytes_do_not_end_the_run(tmp_path):
    res, path = execute(tmp_path, cfg=bench(serial_garble_rate=0.05))
    assert res.status == "completed"
    s = read_samples(h5py.File(path, "r"))
    assert np.all(s["laser_state"][np.isnan(s["displacement"])] == 1)


def test_laser_moves_are_recorded(tmp_path):
    res, path = execute(tmp_path, RAMP)
    with h5py.File(path, "r") as f:
        s = read_samples(f)
        events = [m.decode() if isinstance(m, bytes) else m for m in f["events"]["message"][:]]
    assert set(np.unique(s["laser_distance"])) == {0.045, 0.025}
    assert any("move the laser spot to 25 mm" in e for e in events)
    assert s["laser_distance"][s["voltage_command"] >= 3000].min() == 0.025


def test_every_dataset_has_units_and_the_file_explains_itself(tmp_path):
    _, path = execute(tmp_path)
    with h5py.File(path, "r") as f:
        for name, d in f["samples"].items():
            assert "units" in d.attrs, name
        for key in ("protocol", "bench", "actuator", "instruments", "software_version", "start_time"):
            assert key in f.attrs, key
        assert f["status/state"][()] == b"completed" and f["status/end_time"][()]
        for name, d in f["status"].items():
            assert "units" in d.attrs, name
        assert all(d.fletcher32 for d in f["samples"].values())  # checksummed sample chunks


def test_an_existing_file_is_never_overwritten(tmp_path):
    (tmp_path / "run.h5").write_bytes(b"precious")
    with pytest.raises(FileExistsError, match="never overwritten"):
        Recorder(tmp_path / "run.h5", {}, "virtual")
    assert (tmp_path / "run.h5").read_bytes() == b"precious"


def test_soak_one_simulated_hour_no_sample_lost_flat_memory(tmp_path):
    text = """
[protocol]
kind = "step_hold"
name = "soak"
[hold]
voltages = [3000.0]
hold = 3600.0
rest = 1.0
sample_rate = 10.0
"""
    # traced from the 20000th sample (tracing slows every allocation several-fold): what was allocated
    # after it and is still held at the 26000th is the growth, 6000 samples' worth (a leak of 67 bytes a
    # sample, 2.4 MB an hour at 10 S/s, fails it)
    mem = []
    sub = At(20000, lambda: (tracemalloc.start(), mem.append(tracemalloc.get_traced_memory()[0])))
    sub2 = At(26000, lambda: (mem.append(tracemalloc.get_traced_memory()[0]), tracemalloc.stop()))

    class Both:
        def on_sample(self, s):
            sub.on_sample(s)
            sub2.on_sample(s)

        def on_event(self, t, m):
            pass
    res, path = execute(tmp_path, text, subscribers=(Both(),))
    tracemalloc.stop()
    assert res.status == "completed", res.reason
    s = read_samples(h5py.File(path, "r"))
    assert s["time"].size == 20 + 36000 + 10
    assert np.all(np.diff(s["time"]) > 0)
    assert len(mem) == 2 and mem[1] - mem[0] < 6000 * 67, \
        f"memory grew by {(mem[1] - mem[0]) / 1e6:.2f} MB over 6000 samples"


# ---------- limits ----------

levels = st.lists(st.floats(1.0, 6500.0), min_size=1, max_size=4)


@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(levels, st.floats(0.2, 1.0), st.sampled_from(["hold", "ramp", "sine"]))
def test_no_command_exceeds_the_limit(tmp_path_factory, volts, dur, kind):
    tmp = tmp_path_factory.mktemp("lim")
    peak = max(volts)
    if kind == "hold":
        text = f'[protocol]\nkind="step_hold"\nname="p"\n[hold]\nvoltages={volts}\nhold={dur}\nrest=0.1\nsample_rate=10.0\n'
    elif kind == "ramp":
        text = (f'[protocol]\nkind="bending_ramp"\nname="p"\n[ramp]\nmode="staircase"\nstart_voltage=0.0\n'
                f'stop_voltage={max(peak, 1.0)}\nstep={max(peak, 1.0) / 3}\ndwell={dur}\nsamples_per_step=3\n'
                f'[[laser_positions]]\nfrom_voltage=0.0\ndistance=0.02\n')
    else:
        text = (f'[protocol]\nkind="sinusoid"\nname="p"\n[drive]\nlow_voltage=0.0\nhigh_voltage={max(peak, 1.0)}\n'
                f'frequencies=[10.0]\ncycles=3\nsettle_time=0.1\nrest_time=0.1\nsample_rate=100.0\n'
                f'[stop]\nlaser_invalid_streak=100000\n')
    cfg = bench(breakdown_voltage=1e9)
    seen = {}
    res, path = execute(tmp, text, cfg=cfg, patch=lambda rig: seen.setdefault("sim", rig.sim))
    assert res.status == "completed", res.reason
    sim = seen["sim"]
    top = cfg.limit_voltage / cfg.amplifier.gain
    levels_sent = []
    for cmd in sim.generator.log:  # every level the generator was told, from its own log
        head, _, arg = cmd.partition(" ")
        assert "APPL" not in head  # APPLy switches the output on: never used
        if head.endswith(("VOLT:OFFS", "VOLT:HIGH", "VOLT:LIM:HIGH")):
            levels_sent.append(float(arg))
    assert levels_sent and max(levels_sent) <= top * (1 + 1e-9)
    assert sim.peak_output <= cfg.limit_voltage * (1 + 1e-9)  # the amplifier's own output, the truth
    with h5py.File(path, "r") as f:
        s = read_samples(f)
    assert np.max(s["voltage_command"]) <= cfg.limit_voltage


def test_a_protocol_beyond_the_limit_is_refused_before_arming():
    cfg = bench()
    text = HOLD.replace("[1000.0, 2000.0]", "[1000.0, 7000.0]")
    with pytest.raises(ProtocolError, match="hold.voltages: 7000 V exceeds the amplifier limit 6500 V"):
        validate(protocol_from_toml(text), cfg.limits)


def test_no_command_ever_leaves_a_continuous_waveform_on_an_open_output(tmp_path):
    """Replay every command the generator received, one at a time, on a fresh simulator: after
    none of them may the output be on with a sine or arbitrary waveform playing continuously (a
    new function plays at once on an open output; a burst switched off plays continuously)."""
    from drivers.sim.generator_sim import GeneratorSimulator

    text = """
[protocol]
kind = "sinusoid"
name = "two frequencies with rests"
[drive]
low_voltage = 0.0
high_voltage = 5000.0
frequencies = [10.0, 20.0]
cycles = 4
settle_time = 0.1
rest_time = 0.3
sample_rate = 200.0
[stop]
laser_invalid_streak = 100000
"""
    seen = {}
    res, _ = execute(tmp_path, text, cfg=bench(breakdown_voltage=1e9), patch=lambda rig: seen.setdefault("sim", rig.sim))
    assert res.status == "completed", res.reason
    log = list(seen["sim"].generator.log)
    assert any("FUNC SIN" in c for c in log) and any("FUNC DC" in c for c in log)
    replay = GeneratorSimulator(clock=lambda: 0.0)
    try:
        for cmd in log:
            replay.handle(cmd)
            c = replay.ch[1]
            assert not (c.output and c.func in ("SIN", "ARB") and not c.burst), f"continuous waveform after {cmd!r}"
    finally:
        replay.close()


def test_a_display_that_fails_loses_neither_the_run_nor_its_ending(tmp_path):
    """26.6: a closed terminal made the finally's first note raise (EIO) before the file was stamped."""
    res, path = execute(tmp_path, subscribers=(GoneDisplay(fail_safe_note=True), At(25, lambda: os.kill(os.getpid(), signal.SIGTERM))))
    s = summarise(path)
    assert res.status == s.status == "aborted" and "SIGTERM" in s.reason  # not `interrupted`: stamped
    assert any("dropped" in str(m) for m in h5py.File(path, "r")["events/message"][:])


def test_a_changed_metadata_text_is_caught_by_verify_and_refused_by_the_readers(tmp_path):
    """26.7: flips in bench_resolved, the bench, the protocol or the plan changed what lab fit and lab
    report read, and --verify called the file intact (HDF5 checksums samples, not attributes)."""
    from lab import api
    from lab.runfile import RunFileError, bench_resolved, verify

    path = Path(api.run("gripper_holds", out=tmp_path / "runs").path)
    assert verify(path) == []
    for name in ("bench_resolved", "protocol", "bench", "plan/segments"):
        bad = tmp_path / f"{name.replace('/', '_')}.h5"
        bad.write_bytes(path.read_bytes())
        with h5py.File(bad, "r+") as f:
            if name == "plan/segments":
                d = f[name]
                row = d[0]
                row["duration"] = row["duration"] + 1.0  # one segment a second longer
                d[0] = row
            else:
                f.attrs[name] = str(f.attrs[name]).replace("0", "1", 1)
        assert any(p.startswith(name) for p in verify(bad)), name
        if name == "bench_resolved":
            with h5py.File(bad, "r") as f, pytest.raises(RunFileError, match="not trusted"):
                bench_resolved(f, bad)


def test_an_output_folder_deleted_mid_run_is_a_write_error_at_0_V(tmp_path):
    """26.6: `--out` deleted mid-run lost the whole run, and the command said bad input (exit 2)."""
    out = tmp_path / "out"
    out.mkdir()
    gone = At(15, lambda: (shutil.rmtree(out), time.sleep(0.6)))  # past the recorder's 0.5 s flush interval
    res, path = execute(tmp_path, name="out/run.h5", subscribers=(gone,), safe=True)
    assert res.status == "failed" and res.stop_kind == "write_error" and "deleted or moved" in res.reason
