"""Real processes, real signals: `lab run` killed with SIGKILL or stopped with SIGTERM.

The test process hosts the generator and laser simulators; the run process sees them as hardware
(a bench file with their address and pty), so it runs with --arm on the real clock, with the
watchdog a hardware run starts. What is asserted is the simulators' own state and the file.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from drivers.sim.generator_sim import GeneratorSimulator
from drivers.sim.keyence_sim import KeyenceSimulator
from lab.runfile import read_samples, open_run, summarise
from tests.support.hardware import simulators_as_hardware

HOLD = """
[protocol]
kind = "step_hold"
name = "long hold"
[hold]
voltages = [2000.0]
hold = 120.0
rest = 1.0
sample_rate = 20.0
"""


@pytest.fixture
def hardware(tmp_path):
    gen = GeneratorSimulator()
    laser = KeyenceSimulator(lambda: (1e-3, 1e-3))
    bench = tmp_path / "bench.toml"
    bench.write_text(simulators_as_hardware(gen, laser))
    proto = tmp_path / "hold.toml"
    proto.write_text(HOLD)
    yield gen, bench, proto, tmp_path / "out"
    laser.close()
    gen.close()


def start(bench: Path, proto: Path, out: Path, *extra: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "lab.cli", "run", str(proto), "--bench", str(bench), "--out",
                             str(out), "--quiet", *extra], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            stdin=subprocess.DEVNULL, cwd=Path(__file__).resolve().parents[2])


def wait_for_samples(out: Path, n: int, timeout: float = 30.0) -> Path:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        files = list(out.glob("*.h5")) if out.exists() else []
        if files:
            try:
                with open_run(files[0]) as f:
                    if read_samples(f)["time"].size >= n:
                        return files[0]
            except (ValueError, OSError, KeyError):
                pass
        time.sleep(0.1)
    raise AssertionError("the run wrote no samples in time")


def wait_until(cond, timeout: float = 10.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if cond():
            return True
        time.sleep(0.05)
    return False


def test_hardware_is_not_energised_without_arming(hardware):
    gen, bench, proto, out = hardware
    p = start(bench, proto, out, "--unmonitored")
    _, err = p.communicate(timeout=60)
    assert p.returncode == 2 and "--arm" in err.decode() and "Traceback" not in err.decode()
    assert not gen.ch[1].output and not any("APPL" in c or "OUTP1 ON" in c for c in gen.log)
    assert not out.exists() or not list(out.glob("*.h5"))


def test_kill_9_loses_at_most_one_flush_and_the_watchdog_makes_it_safe(hardware):
    gen, bench, proto, out = hardware
    p = start(bench, proto, out, "--arm", "--unmonitored", "--uncommissioned")
    path = wait_for_samples(out, 60)  # 1 s of baseline and 2 kV
    assert wait_until(lambda: gen.ch[1].output and gen.ch[1].offset == pytest.approx(2.0))
    time.sleep(1.3)
    with open_run(path) as f:
        started = f["status/time_zero"][()].decode()
        flush = float(f.attrs["flush_interval"])
    t_kill = time.time()
    os.kill(p.pid, signal.SIGKILL)
    p.wait(timeout=10)
    # the dead-man's switch: a separate process sees the pipe close and zeroes the generator
    assert wait_until(lambda: not gen.ch[1].output and gen.ch[1].offset == 0.0, timeout=15)
    s = summarise(path)
    assert s.status == "interrupted" and "last flush" in s.reason
    from datetime import datetime
    run_age = t_kill - datetime.fromisoformat(started).timestamp()
    lost = run_age - s.duration
    assert s.samples > 60
    assert lost < flush + 0.6, f"lost {lost:.2f} s of samples with a {flush} s flush interval"


def test_sigterm_ends_aborted_and_safe(hardware):
    gen, bench, proto, out = hardware
    p = start(bench, proto, out, "--arm", "--unmonitored", "--uncommissioned")
    path = wait_for_samples(out, 40)
    assert wait_until(lambda: gen.ch[1].output)
    p.send_signal(signal.SIGTERM)
    _, err = p.communicate(timeout=30)
    assert p.returncode == 1 and "aborted" in err.decode()
    assert not gen.ch[1].output and gen.ch[1].offset == 0.0
    s = summarise(path)
    assert s.status == "aborted" and "SIGTERM" in s.reason
