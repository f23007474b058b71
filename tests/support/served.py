"""Real processes against a served rig: `lab sim serve` in one process, `lab run --arm` in another.

The truth is the served rig's own record of the amplifier output (JSON lines), never what the run
believes. Times are ``time.monotonic()`` on both sides (one machine, one clock).
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
ENERGISED = 500.0  # V
ZERO = 1.0  # V: "at 0 V"

SIM_BENCH = """
[bench]
name = "served"
kind = "simulated"
clock = "real"
[amplifier]
limit_voltage = 6500.0
[source]
kind = "generator"
[laser]
baud = 115200
[monitors]
kind = "simulated"
[actuator]
preset = "table1"
shear_modulus = 15e3
spring_rate = 200.0
[sim]
seed = 3
[sim.faults]
"""


def lab_command() -> list[str]:
    """The installed `lab` entry point (as a user runs it), else ``python -P -m lab.cli`` (``-P``:
    the working directory is not put on sys.path)."""
    exe = Path(sys.executable).with_name("lab")
    if exe.exists():
        return [str(exe)]
    found = shutil.which("lab")
    return [found] if found else [sys.executable, "-P", "-m", "lab.cli"]


class ServedRig:
    def __init__(self, tmp: Path, faults: str = "", refuse_seconds: float = 1.0, base: str = SIM_BENCH,
                 laser: str = "pty", spot: float | None = None):
        """``base``: a simulated bench file's text ending in ``[sim.faults]``; ``faults``: its keys;
        ``spot``: the laser spot's first distance from the clamp (m; default the tip)."""
        self.tmp = Path(tmp)
        self.bench_in = self.tmp / "sim_bench.toml"
        self.bench_in.write_text(base + "\n" + faults, encoding="utf-8")
        self.bench = self.tmp / "served_bench.toml"
        self.truth_path = self.tmp / "truth.jsonl"
        self.proc = subprocess.Popen([*lab_command(), "sim", "serve", "--bench", str(self.bench_in), "--write-bench",
                                      str(self.bench), "--truth", str(self.truth_path), "--refuse-seconds",
                                      str(refuse_seconds), "--laser", laser,
                                      *(["--spot", f"{spot * 1e3:g}"] if spot is not None else [])],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, stdin=subprocess.PIPE, cwd=self.tmp)
        end = time.monotonic() + 120
        while not self.bench.exists():
            if self.proc.poll() is not None:
                raise RuntimeError(f"lab sim serve exited: {self.proc.stderr.read().decode()}")
            if time.monotonic() > end:
                raise RuntimeError("lab sim serve did not write its bench file")
            time.sleep(0.05)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()

    def move_spot(self, distance: float, timeout: float = 10.0) -> None:
        """The operator's hand: the served laser spot to ``distance`` (m) from the clamp."""
        self.proc.stdin.write(f"spot {distance * 1e3:.6g}\n".encode())
        self.proc.stdin.flush()
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            rows = self.truth()
            if rows and abs(rows[-1].get("spot", -1.0) - distance) < 1e-9:
                return
            time.sleep(0.02)
        raise AssertionError(f"the served spot did not move to {distance} m")

    def refuse_generator(self) -> None:
        os.kill(self.proc.pid, signal.SIGUSR1)

    # ---- the truth ----
    def truth(self) -> list[dict]:
        out = []
        for line in self.truth_path.read_text(encoding="utf-8").splitlines():
            try:
                out.append(json.loads(line))
            except ValueError:  # a line being written
                pass
        return out

    def output_now(self) -> float:
        rows = self.truth()
        return rows[-1]["output"] if rows else 0.0

    def wait_output(self, cond, timeout: float = 30.0, since: float = -1.0) -> float:
        """Wait until ``cond(output)`` holds in the truth (from monotonic time ``since``); returns the
        monotonic time it first held."""
        end = time.monotonic() + timeout
        seen = 0
        while time.monotonic() < end:
            rows = self.truth()
            for r in rows[seen:]:
                if r["t"] >= since and cond(r["output"]):
                    return r["t"]
            seen = len(rows)
            time.sleep(0.02)
        raise AssertionError(f"the truth never met the condition within {timeout} s (last {self.output_now():.1f} V)")

    def zero_since(self, t_from: float, hold: float = 0.0, timeout: float = 10.0) -> float:
        """Seconds from ``t_from`` (monotonic) until the output reached 0 V and stayed there (for at least
        ``hold`` s of truth afterwards); AssertionError if it did not within ``timeout``."""
        end = time.monotonic() + timeout + hold
        while time.monotonic() < end:
            rows = [r for r in self.truth() if r["t"] >= t_from]
            first = None
            for r in rows:
                if abs(r["output"]) <= ZERO:
                    first = r["t"] if first is None else first
                else:
                    first = None
            if first is not None and rows and rows[-1]["t"] - first >= hold:
                return first - t_from
            time.sleep(0.02)
        raise AssertionError(f"the output did not reach and stay at 0 V (last {self.output_now():.1f} V)")


class Run:
    """`lab run ... --arm` on the served rig, with stderr collected line by line."""

    def __init__(self, rig: ServedRig, protocol: Path, *extra: str, cwd: Path | None = None, stdin=subprocess.DEVNULL,
                 preexec=None, out: Path | None = None, commissioned: bool = False):
        """``commissioned``: the run must pass the commissioning gate (else ``--uncommissioned``)."""
        self.out = out or rig.tmp / "runs"
        gate = () if commissioned else ("--uncommissioned",)
        self.proc = subprocess.Popen([*lab_command(), "run", str(protocol), "--bench", str(rig.bench), "--out",
                                      str(self.out), "--quiet", "--arm", *gate, *extra], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, stdin=stdin, cwd=cwd or rig.tmp, preexec_fn=preexec)
        self.err: list[str] = []
        self._t = threading.Thread(target=self._collect, daemon=True)
        self._t.start()

    def _collect(self) -> None:
        for raw in iter(lambda: self.proc.stderr.read1(4096), b""):  # a prompt has no newline
            self.err.append(raw.decode("utf-8", "replace"))

    @property
    def stderr(self) -> str:
        return "".join(self.err)

    def wait_stderr(self, text: str, timeout: float = 30.0) -> None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if text in self.stderr:
                return
            if self.proc.poll() is not None:
                time.sleep(0.2)
                if text in self.stderr:
                    return
                raise AssertionError(f"lab run exited ({self.proc.returncode}) before {text!r}: {self.stderr}")
            time.sleep(0.02)
        raise AssertionError(f"no {text!r} on stderr within {timeout} s: {self.stderr}")

    def wait(self, timeout: float = 60.0) -> tuple[int, str, str]:
        out = self.proc.stdout.read().decode()
        self.proc.wait(timeout=timeout)
        self._t.join(timeout=5)
        return self.proc.returncode, out, self.stderr

    def file(self) -> Path:
        files = sorted(self.out.glob("*.h5"))
        assert files, "no run file"
        return files[-1]

    def watchdog_pid(self, timeout: float = 20.0) -> int:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            for log in self.out.glob("*.watchdog.log"):
                for line in log.read_text().splitlines():
                    if "armed for run process" in line:
                        return int(line.split("watchdog[", 1)[1].split("]", 1)[0])
            time.sleep(0.02)
        raise AssertionError("no watchdog log")

    def kill(self, sig=signal.SIGKILL) -> float:
        t = time.monotonic()
        os.kill(self.proc.pid, sig)
        return t


def protocol(tmp: Path, text: str, name: str = "proto.toml") -> Path:
    p = Path(tmp) / name
    p.write_text(text, encoding="utf-8")
    return p


HOLD = """
[protocol]
kind = "step_hold"
name = "long hold"
[hold]
voltages = [2500.0]
hold = 120.0
rest = 1.0
sample_rate = 20.0
"""
