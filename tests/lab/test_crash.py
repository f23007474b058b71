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
    for p in STARTED:  # a test that failed half-way leaves neither its run nor a watchdog holding the rig
        if p.poll() is None:
            p.kill()
            p.wait(timeout=10)
        subprocess.run(["pkill", "-TERM", "-f", f'"run_pid": {p.pid},'], capture_output=True)
    STARTED.clear()
    laser.close()
    gen.close()


STARTED: list[subprocess.Popen] = []


def energised(gen: GeneratorSimulator, volts: float) -> bool:
    """The generator's true output at ``volts`` (a DC level or a finite piece's flat top)."""
    return gen.ch[1].output and abs(gen.output_voltage(gen.clock()) - volts) < 1e-3


def start(bench: Path, proto: Path, out: Path, *extra: str) -> subprocess.Popen:
    STARTED.append(p := _popen(bench, proto, out, *extra))
    return p


def _popen(bench: Path, proto: Path, out: Path, *extra: str) -> subprocess.Popen:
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
    assert wait_until(lambda: energised(gen, 2.0))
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


FULL_DISK_HOLD = """
[protocol]
kind = "step_hold"
name = "full disk hold"
[hold]
voltages = [1000.0, 2000.0]
hold = 20.0
rest = 0.0
sample_rate = 400.0
"""

# In a user and mount namespace of its own (no privilege needed where the kernel allows user
# namespaces): a 6 MB tmpfs as --out, filled by dd once the run's file exists, so the disk is
# genuinely full mid-run (RLIMIT_FSIZE, by contrast, lets a new file be created).
ON_A_SMALL_TMPFS = """
set -u
disk="$1"; out="$2"; shift 2
mount -t tmpfs -o size=6m tmpfs "$disk" || exit 97
( "$@" run "$out/hold.toml" --out "$disk" --quiet > "$out/run.out" 2> "$out/run.err"; echo $? > "$out/run.rc" ) &
for i in $(seq 1200); do ls "$disk"/*.h5 > /dev/null 2>&1 && break; sleep 0.1; done
sleep 1
dd if=/dev/zero of="$disk/fill" bs=64k 2> /dev/null
wait
rm -f "$disk/fill"
cp "$disk"/* "$out/"
"""


def _user_namespaces() -> bool:
    try:
        return subprocess.run(["unshare", "-Urm", "true"], capture_output=True, timeout=10).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


@pytest.mark.skipif(sys.platform != "linux" or not _user_namespaces(),
                    reason="needs unshare and user namespaces to mount a small tmpfs")
def test_a_genuinely_full_disk_records_the_ending_in_the_reserved_sidecar(tmp_path):
    """26.6: on a filled tmpfs the sidecar was created empty, so `lab inspect` called the run a crash.
    Its bytes are now reserved before arming: the ending is `failed`, a write error."""
    from tests.support.served import lab_command

    disk, out = tmp_path / "disk", tmp_path / "out"
    disk.mkdir()
    out.mkdir()
    (out / "hold.toml").write_text(FULL_DISK_HOLD)
    p = subprocess.run(["unshare", "-Urm", "bash", "-c", ON_A_SMALL_TMPFS, "-", str(disk), str(out), *lab_command()],
                       capture_output=True, text=True, timeout=240)
    assert p.returncode == 0, p.stderr
    assert (out / "run.rc").read_text().strip() == "1", (out / "run.err").read_text()
    assert "No space left on device" in (out / "run.err").read_text()
    run_file = next(out.glob("*.h5"))
    s = summarise(run_file)
    assert s.status == "failed" and "write error" in s.reason, (s.status, s.reason)
    assert s.samples > 100  # the samples up to the last good flush are kept
