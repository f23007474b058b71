"""The dead-man's switch's parts in-process: locks, repair of crash-flagged files, sines that end
at 0 V, validation, a watched run, free space, the NI hardware watchdog, prompts and holds."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from drivers.errors import InstrumentLost, SafetyError
from lab.config import BENCHES, bench_from_toml, load_bench
from lab.engine import run
from lab.locks import RigBusy, RigLock
from lab.operator import Operator
from lab.recorder import Recorder
from lab.rig import Rig
from lab.runfile import open_run, read_samples, summarise
from protocols.load import ProtocolError, protocol_from_toml
from protocols.plan import compile_plan
from lab.preflight import validate
from tests.support.served import lab_command

ROOT = Path(__file__).resolve().parents[2]

SINE = """
[protocol]
kind = "sinusoid"
name = "raised"
[drive]
low_voltage = 3000.0
high_voltage = 4000.0
frequencies = [10.0]
cycles = {cycles}
settle_time = 0.0
rest_time = 0.5
sample_rate = {rate}
[stop]
laser_invalid_streak = 1000000
min_valid_fraction = 0.0
"""


def test_a_second_lock_names_the_holder_and_a_released_one_is_taken(tmp_path):
    a = RigLock(["TCPIP0::1.2.3.4::5025::SOCKET", "/dev/null"], lock_dir=tmp_path)
    with pytest.raises(RigBusy, match=f"pid {os.getpid()}.*one run per rig"):
        RigLock(["tcpip0::1.2.3.4::5025::socket"], lock_dir=tmp_path)  # one spelling per instrument
    a.release()
    b = RigLock(["TCPIP0::1.2.3.4::5025::SOCKET"], lock_dir=tmp_path)  # a stale file is taken over
    b.release()


def test_a_dead_holders_lock_is_free(tmp_path):
    code = (f"import sys; sys.path.insert(0, {str(ROOT)!r}); from lab.locks import RigLock; "
            f"RigLock(['GEN'], lock_dir={str(tmp_path)!r}); import os; os._exit(0)")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
    assert json.loads(next(tmp_path.glob("*.lock")).read_text())["pid"] != os.getpid()  # its record stays...
    RigLock(["GEN"], lock_dir=tmp_path).release()  # ... but the kernel released its lock


def test_a_file_left_flagged_by_a_writer_that_died_is_read_from_a_repaired_copy(tmp_path):
    path = tmp_path / "flagged.h5"
    code = (f"import sys, os; sys.path.insert(0, {str(ROOT)!r})\nimport h5py, numpy as np\n"
            f"f = h5py.File({str(path)!r}, 'w', libver='latest')\nf.attrs['schema_version'] = '2.0'\n"
            "f.create_dataset('samples/time', data=np.arange(5.0))\nf.flush()\nos._exit(1)\n")
    subprocess.run([sys.executable, "-c", code], timeout=60)
    before = path.read_bytes()
    with pytest.raises(OSError):
        h5py.File(path, "r")  # HDF5 refuses: the consistency flags are set
    with open_run(path) as f:
        assert np.array_equal(f["samples/time"][:], np.arange(5.0))
    assert path.read_bytes() == before  # the original is never modified


def test_a_raised_sine_ramps_from_and_to_0_V_and_rests_there():
    seg = compile_plan(protocol_from_toml(SINE.format(cycles=5, rate=200.0)))[0]
    assert seg.ramp > 0 and seg.duration == pytest.approx(5 / 10 + 2 * seg.ramp)
    t = np.linspace(0, seg.duration + 1, 2001)
    v = seg.command(t)
    assert v[0] == 0.0 and np.all(v[t >= seg.duration] == 0.0) and v.max() == pytest.approx(4000.0, rel=1e-3)
    assert np.max(np.abs(np.diff(v))) < 100.0  # no step: the ramps are gradual
    w = seg.render(2000.0)
    assert w[0] == 0.0 and w[-1] == 0.0
    low = compile_plan(protocol_from_toml(SINE.format(cycles=5, rate=200.0).replace("3000.0", "0.0")))[0]
    assert low.ramp == 0.0 and low.command(np.array([low.duration + 1]))[0] == 0.0


def test_a_raised_sine_too_long_for_the_generator_is_refused_but_a_daq_plays_it():
    p = protocol_from_toml(SINE.format(cycles=2000, rate=200.0))
    with pytest.raises(ProtocolError, match="arbitrary waveform that ramps to 0 V"):
        validate(p, load_bench().limits)
    validate(p, load_bench(BENCHES / "simulated_daq.toml").limits)


def test_the_laser_rate_is_checked_for_sine_drives_too():
    cfg = load_bench()
    slow = dataclasses.replace(cfg, laser={**cfg.laser, "baud": 9600})
    with pytest.raises(ProtocolError, match="exceeds what the laser link sustains"):
        validate(protocol_from_toml(SINE.format(cycles=5, rate=400.0)), slow.limits)


def _execute(tmp_path, text, cfg=None, operator=None):
    cfg = cfg or load_bench()
    proto = protocol_from_toml(text)
    plan, _ = validate(proto, cfg.limits)
    rig = Rig(cfg, operator=operator)
    rec = Recorder(tmp_path / "run.h5", {"protocol_kind": proto.kind}, clock_kind="virtual")
    try:
        return run(proto, plan, rig, rec, armed=True), rig
    finally:
        rig.close()


def test_a_hold_without_samples_still_sees_a_breakdown_at_once(tmp_path):
    text = ('[protocol]\nkind="step_hold"\nname="h"\n[hold]\nvoltages=[1000.0, 2000.0]\nhold=600.0\nrest=0.0\n'
            'sample_rate=0.001\n')  # the film confirmed at 1 kV, so a collapse at 2 kV is its breakdown
    cfg = load_bench()
    cfg = dataclasses.replace(cfg, faults=dataclasses.replace(cfg.faults, breakdown_voltage=1500.0))
    res, rig = _execute(tmp_path, text, cfg)
    assert res.status == "completed" and "breakdown" in res.reason
    with open_run(tmp_path / "run.h5") as f:
        s = read_samples(f)
    assert s["time"][-1] < 601.2  # seen within a tick of the level (1 s baseline, 600 s at 1 kV), not after 600 s
    assert s["voltage_command"][-1] == 2000.0  # the reading that stopped the run is recorded


class Silent:
    """An operator who never answers."""

    def __init__(self, rig_box):
        self.box = rig_box
        self.outputs = []

    def ask(self, distance):
        pass

    def answered(self):
        sim = self.box["rig"].sim
        sim.advance()
        self.outputs.append(sim.output)
        return False


def test_the_prompt_is_at_0_V_monitored_and_times_out(tmp_path):
    text = (ROOT / "protocols" / "library" / "bending_ramp_2_6kV.toml").read_text().replace(
        "[stop]", "[stop]\nprompt_timeout = 5.0")
    box: dict = {}
    op = Silent(box)
    cfg = load_bench()
    first = {"done": False}

    class FirstThenSilent(Operator):
        def ask(self, d):
            pass

        def answered(self):
            if not first["done"]:
                first["done"] = True
                return True
            return op.answered()
    proto = protocol_from_toml(text)
    plan, _ = validate(proto, cfg.limits)
    rig = Rig(cfg, operator=FirstThenSilent())
    box["rig"] = rig
    rec = Recorder(tmp_path / "run.h5", {"protocol_kind": proto.kind}, clock_kind="virtual")
    try:
        res = run(proto, plan, rig, rec, armed=True)
    finally:
        rig.close()
    assert res.status == "aborted" and "prompt_timeout" in res.reason
    assert op.outputs and max(op.outputs[2:]) < 1.0  # 0 V while the operator is asked
    assert len(op.outputs) >= 5 / 0.05 * 0.9  # asked (and the interlocks run) at 20 Hz for 5 s


def test_a_run_watched_by_an_swmr_reader_ends_completed(tmp_path):
    """A reader holding the file open (the documented way to watch a run) used to make the final
    stamp fail: exit 2, status left `running`."""
    out = tmp_path / "runs"
    bench = tmp_path / "real.toml"
    bench.write_text((BENCHES / "simulated.toml").read_text().replace('clock = "virtual"', 'clock = "real"'))
    proto = tmp_path / "hold.toml"
    proto.write_text('[protocol]\nkind="step_hold"\nname="watched"\n[hold]\nvoltages=[1000.0]\nhold=1.5\n'
                     'rest=0.2\nsample_rate=20.0\n')
    code = (f"import sys, time, glob, h5py\n"
            f"while not glob.glob({str(out)!r} + '/*.h5'): time.sleep(0.005)\n"
            "time.sleep(0.2)\n"
            f"f = h5py.File(glob.glob({str(out)!r} + '/*.h5')[0], 'r', swmr=True)\n"
            "print(f['status/state'][()].decode(), flush=True)\nsys.stdin.read()\n")
    reader = subprocess.Popen([sys.executable, "-c", code], stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    try:
        p = subprocess.run([*lab_command(), "run", str(proto), "--bench", str(bench), "--out", str(out), "--quiet"],
                           capture_output=True, text=True, timeout=300)
    finally:
        seen, _ = reader.communicate(b"", timeout=30)
    assert seen.decode().strip() == "running"  # the reader had the file open while the run went on
    assert p.returncode == 0, p.stderr
    assert summarise(next(out.glob("*.h5"))).status == "completed"


def test_a_run_that_cannot_fit_on_the_disk_is_refused_before_arming(tmp_path, monkeypatch):
    from lab import api
    from lab.cli import main

    monkeypatch.setattr(api.shutil, "disk_usage", lambda p: type("U", (), {"free": 1000})())
    assert main(["run", "gripper_holds", "--out", str(tmp_path), "--quiet"]) == 2
    assert not list(tmp_path.glob("*.h5"))


def test_the_daq_hardware_watchdog_is_armed_petted_and_expires_to_0_V(fake_nidaqmx, monkeypatch):
    """The fake expires by elapsed time (as the chassis does): made at open, it must not run until the
    arming step, however long the run file and the watchdog process take to start."""
    import time

    import nidaqmx

    from drivers.daq_source import DaqSource, NidaqmxAo
    from tests.support.fakes.nidaqmx_tasks import FakeWatchdogTask

    monkeypatch.setattr(nidaqmx.system, "WatchdogTask", lambda dev, timeout=10: FakeWatchdogTask(fake_nidaqmx, dev, timeout),
                        raising=False)
    ao = NidaqmxAo("Dev1", "ao0", (-10.0, 10.0), hardware_watchdog=0.5)
    wd = fake_nidaqmx.watchdog
    assert wd.timeout == 0.5 and wd.states[0].physical_channel == "Dev1/ao0" and wd.states[0].expiration_state == 0.0
    assert fake_nidaqmx.log[0][0] == "watchdog"  # made before any other task on the device
    assert not wd.started
    time.sleep(0.7)  # the run file, the watchdog process: longer than the timeout
    src = DaqSource(ao, (-10.0, 10.0))
    src.prepare(0.0, 6.5)  # the arming step starts it, with a reset
    assert wd.started and wd.resets == 1
    src.set_dc(4.0)
    for _ in range(10):  # a healthy run's heartbeats
        time.sleep(0.1)
        src.pet()
    src.set_dc(4.0)
    assert fake_nidaqmx.level == 4.0 and not wd.expired
    time.sleep(0.7)  # the host stops petting: the hardware takes the line to 0 V and locks it
    with pytest.raises(InstrumentLost, match="-200678|watchdog timer expired"):
        src.set_dc(4.0)
    assert fake_nidaqmx.level == 0.0
    ao.close()
    assert wd.closed
    fake_nidaqmx.watchdog_do_only = True  # a device whose watchdog covers digital outputs only
    with pytest.raises(Exception, match="not supported"):
        NidaqmxAo("Dev1", "ao0", (-10.0, 10.0), hardware_watchdog=0.5)


def test_on_a_compactdaq_the_watchdog_is_the_chassis_and_the_line_the_modules(fake_nidaqmx, monkeypatch):
    import nidaqmx

    from drivers.daq_source import NidaqmxAo
    from tests.support.fakes.nidaqmx_tasks import FakeWatchdogTask

    monkeypatch.setattr(nidaqmx.system, "WatchdogTask", lambda dev, timeout=10: FakeWatchdogTask(fake_nidaqmx, dev, timeout),
                        raising=False)
    fake_nidaqmx.chassis = "cDAQ1"
    with pytest.raises(InstrumentLost, match="belong to the chassis"):
        NidaqmxAo("cDAQ1Mod1", "ao0", (-10.0, 10.0), hardware_watchdog=0.5)
    ao = NidaqmxAo("cDAQ1Mod1", "ao0", (-10.0, 10.0), hardware_watchdog=0.5, chassis="cDAQ1")
    assert fake_nidaqmx.watchdog.states[0].physical_channel == "cDAQ1Mod1/ao0"
    ao.close()


def test_the_hardware_watchdog_key_is_checked():
    text = (BENCHES / "simulated_daq.toml").read_text().replace('channel = "ao0"', 'channel = "ao0"\nhardware_watchdog = 0.5')
    assert bench_from_toml(text).source["hardware_watchdog"] == 0.5
    for bad in ("500.0", "0.2"):  # 0.2 s: a healthy run's heartbeats may be that far apart
        with pytest.raises(ValueError, match="hardware_watchdog"):
            bench_from_toml(text.replace("hardware_watchdog = 0.5", f"hardware_watchdog = {bad}"))
    with pytest.raises(ValueError, match="source.chassis"):
        bench_from_toml(text.replace("hardware_watchdog = 0.5", 'chassis = "cDAQ1"'))


def test_a_watchdog_that_cannot_reach_the_generator_refuses_the_arming(tmp_path):
    from lab.guard import Guard

    with pytest.raises(SafetyError, match="watchdog could not start.*refusing to arm"):
        Guard({"kind": "generator", "address": "TCPIP0::127.0.0.1::9::SOCKET", "channel": 1}, tmp_path / "wd.log")
    assert "not started" in (tmp_path / "wd.log").read_text()


@pytest.mark.parametrize("fault, words", [("visa_error_at", "Queue overflow"), ("generator_disconnect_at", "generator")])
def test_a_continuous_ramp_polls_the_generator_while_it_plays(tmp_path, fault, words):
    """Finding 9: a hardware-timed ramp never read the error queue; a queued SCPI error or a dropped
    link mid-ramp went unnoticed. (Virtual clock: the fault at 10 s, inside the 50 s ramp.)"""
    text = (ROOT / "protocols" / "library" / "bending_ramp_continuous.toml").read_text()
    cfg = load_bench()
    cfg = dataclasses.replace(cfg, faults=dataclasses.replace(cfg.faults, breakdown_voltage=1e9, **{fault: 10.0}))
    res, rig = _execute(tmp_path, text, cfg)
    assert res.status == "failed" and words in res.reason, res.reason
    assert res.safe_state_failures == []
    with open_run(tmp_path / "run.h5") as f:
        t = read_samples(f)["time"]
    assert 9.9 < t[-1] < 11.5  # noticed within the 1 s polling period


def test_a_hold_ends_on_the_clock_even_when_sampling_falls_behind(tmp_path):
    """Finding of issue #11: a 60 s hold at 500 Hz lasted 64.7 s, because every planned sample was
    taken however late. Now a segment ends on the clock; late samples say so (time_planned), and
    samples due after the end are skipped with an event. End to end: lab run, real clock."""
    bench = tmp_path / "real.toml"
    bench.write_text((BENCHES / "simulated.toml").read_text().replace('clock = "virtual"', 'clock = "real"'))
    proto = tmp_path / "fast.toml"
    proto.write_text('[protocol]\nkind="step_hold"\nname="fast"\n[hold]\nvoltages=[1000.0]\nhold=2.0\nrest=0.0\n'
                     'sample_rate=600.0\n')
    p = subprocess.run([*lab_command(), "run", str(proto), "--bench", str(bench), "--out", str(tmp_path / "runs"),
                        "--quiet"], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    with open_run(next((tmp_path / "runs").glob("*.h5"))) as f:
        s = read_samples(f)
        events = [m.decode() if isinstance(m, bytes) else m for m in f["events/message"][:]]
    hold = s["segment"] == 1
    t, planned = s["time"][hold], s["time_planned"][hold]
    start = planned[0] - 1 / 600.0
    assert t[-1] - start < 2.0 + 0.05  # the hold lasted its planned 2 s, not longer
    assert np.all(t >= planned - 1e-9)  # never early
    if hold.sum() < 1200:
        assert any("skipped" in e and "ended on the clock" in e for e in events)
