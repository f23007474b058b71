"""Hardware-clocked acquisition: what the host can sustain, side by side in one run.

1. The recorder's block appends (lab.recorder.Recorder.append_block, flushed every 0.5 s) against
   one bulk h5py write of the same samples: the recorder must never limit the DAQ (target >= 50 %).
2. The clocked engine (lab.acquisition.run_clocked: conversion, interlocks on every sample, the
   recorder) on an instant DAQ: its ceiling in samples per second.
3. The simulated DAQ bench on the virtual clock at 10 kS/s x 3 channels: device seconds simulated
   per wall second, for the whole run and for the simulator alone (its reads) beside the engine's
   share: the headroom the rehearsal has on one core.
4. The simulated DAQ bench on the real clock (the physics, then the engine) at each rate asked
   for: samples the device acquired against samples in the file, the lag of the reads behind the
   device's clock, and whether the device's buffer overflowed.
5. Hold duration error, planned against recorded, on the DAQ clock (virtual clock: exact by design).

Writes its section of docs/benchmarks.md.

    python bench/daq_acquisition.py [--rates 1000,10000] [--seconds 20] [--samples 2000000]
"""

from __future__ import annotations

import argparse
import dataclasses
import platform
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from lab.config import BENCHES, load_bench  # noqa: E402
from lab.engine import run  # noqa: E402
from lab.preflight import validate  # noqa: E402
from lab.recorder import Recorder  # noqa: E402
from lab.rig import Rig  # noqa: E402
from lab.schema import SAMPLES  # noqa: E402
from recorder_rate import bulk_rate  # noqa: E402  (bench/, on the path as the script's folder)
from report import write_section  # noqa: E402
from protocols.load import protocol_from_toml  # noqa: E402

HOLD = """
[protocol]
kind = "step_hold"
name = "sustained"
[hold]
voltages = [2000.0]
hold = {hold}
rest = 0.5
sample_rate = 20.0
"""


def block_rate(d: Path, n: int, block: int = 10_000) -> float:
    rec = Recorder(d / "blocks.h5", {}, "virtual", flush_interval=0.5)
    blk = {f.name: np.zeros(block, dtype=f.dtype) for f in SAMPLES}
    t = time.perf_counter()
    for k in range(n // block):
        blk["time"] = (np.arange(block) + k * block) * 1e-4
        rec.append_block(**blk)
    rec.close("completed", "bench")
    return n / (time.perf_counter() - t)


class InstantDaq:
    """A DAQ whose blocks are ready the moment they are asked for (the engine's own ceiling)."""

    identity = "instant"
    acquired = 0

    def __init__(self, real):
        self.real = real  # the simulated DAQ, for its AO checks and safe state

    def configure(self, *a, **k):
        self.real.configure(*a, **k)

    def write_ao(self, v):
        self.real.write_ao(v)
        self._cmd = v

    def start(self):
        self.acquired, self._k = 0, 0

    def read_ai(self, n, timeout):
        v = self._cmd[self._k:self._k + n]  # the monitor follows the command (gain = monitor scale)
        self._k += n
        self.acquired += n
        return np.vstack([v, np.full(n, 1e-4), np.full(n, 1.0)])

    def stop(self):
        pass

    def safe_state(self):
        return self.real.safe_state()

    def close(self):
        pass


def daq_hold(rate: float, seconds: float, clock: str = "virtual"):
    """(bench, protocol, plan, rig): a hold on the simulated DAQ bench at ``rate`` S/s per channel."""
    cfg = load_bench(BENCHES / "simulated_daq.toml")
    cfg = dataclasses.replace(cfg, clock=clock, acquisition={**cfg.acquisition, "rate": rate})
    proto = protocol_from_toml(HOLD.format(hold=seconds))
    plan, _ = validate(proto, cfg.limits)
    return cfg, proto, plan, Rig(cfg)


def run_on(rig, proto, plan, path: Path, clock_kind: str):
    """(how the run ended, its wall time in s): ``plan`` on ``rig``, recorded to ``path``."""
    rec = Recorder(path, {}, clock_kind)
    t = time.perf_counter()
    try:
        res = run(proto, plan, rig, rec, armed=True)
    finally:
        rig.close()
    return res, time.perf_counter() - t


def engine_ceiling(d: Path, seconds: float, rate: float) -> float:
    cfg, proto, plan, rig = daq_hold(rate, seconds)
    rig.acquisition.backend = InstantDaq(rig.acquisition.backend)
    rec = Recorder(d / "engine.h5", {}, "virtual")
    t = time.perf_counter()
    try:
        res = run(proto, plan, rig, rec, armed=True)
    finally:
        rig.close()
    assert res.status == "completed", res.reason
    return res.samples / (time.perf_counter() - t)


def headroom(d: Path, rate: float, seconds: float) -> dict:
    """The simulated DAQ bench on the virtual clock: wall time of the run and of the simulator's reads."""
    cfg, proto, plan, rig = daq_hold(rate, seconds)
    daq = rig.acquisition.backend
    spent = [0.0]
    real_read = daq.read_ai

    def timed(n, timeout):
        t = time.perf_counter()
        try:
            return real_read(n, timeout)
        finally:
            spent[0] += time.perf_counter() - t
    daq.read_ai = timed
    res, wall = run_on(rig, proto, plan, d / f"headroom_{rate:g}.h5", "virtual")
    device = cfg.samples(plan) / rate
    return dict(status=res.status, device=device, whole=device / wall, sim=device / spent[0],
                engine=device / (wall - spent[0]))


def sustained(d: Path, rate: float, seconds: float) -> dict:
    """The simulated DAQ bench on the real clock at ``rate``."""
    cfg, proto, plan, rig = daq_hold(rate, seconds, clock="real")
    daq = rig.acquisition.backend
    lags = []
    real_read = daq.read_ai

    def timed(n, timeout):
        out = real_read(n, timeout)
        lags.append(rig.clock.now() - (daq._t0 + daq._read / daq.rate))  # how far the reads trail the device
        return out
    daq.read_ai = timed
    res, wall = run_on(rig, proto, plan, d / f"sustained_{rate:g}.h5", "real")
    with h5py.File(d / f"sustained_{rate:g}.h5", "r") as f:
        in_file = f["samples/time"].size
        held = int(np.count_nonzero(f["samples/voltage_command"][:] == 2000.0))
    half = len(lags) // 2
    return dict(rate=rate, status=res.status, reason=res.reason, wall=wall, planned=cfg.samples(plan),
                in_file=in_file, lag_max=max(lags) if lags else float("nan"),
                lag_growth=(np.mean(lags[half:]) - np.mean(lags[:half])) / (seconds / 2) if half else float("nan"),
                hold_error=held / rate - seconds)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rates", default="1000,10000", help="S/s per channel for the real-clock runs")
    ap.add_argument("--seconds", type=float, default=20.0, help="hold length of each real-clock run")
    ap.add_argument("--samples", type=int, default=2_000_000)
    args = ap.parse_args()
    lines = []

    def say(line: str) -> None:
        print(line)
        lines.append(f"- {line}")
    print(f"machine: {platform.node()} {platform.machine()} {platform.processor() or ''} python "
          f"{platform.python_version()}, h5py {h5py.__version__}")
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        bulk, blocks = bulk_rate(d, args.samples), block_rate(d, args.samples)
        say(f"recorder, blocks of 10k: {blocks / 1e6:.2f} M samples/s; one bulk h5py write: {bulk / 1e6:.2f} M/s "
            f"({blocks / bulk:.0%} of bulk); 3 channels at 10 kS/s need 0.01 M/s")
        say(f"clocked engine ceiling (instant DAQ, interlocks on every sample, recorder): "
            f"{engine_ceiling(d, 20.0, 10_000.0) / 1e3:.0f} k samples/s")
        h = headroom(d, 10_000.0, args.seconds)
        say(f"simulated DAQ bench, virtual clock, 10 kS/s x 3 channels, {h['device']:.1f} s of device time "
            f"({h['status']}): the whole run at {h['whole']:.1f}x real time on one core; the simulator alone "
            f"{h['sim']:.1f}x, the engine alone {h['engine']:.1f}x")
        for rate in (float(r) for r in args.rates.split(",")):
            r = sustained(d, rate, args.seconds)
            keeps_up = r["lag_growth"] < 0.01 and r["lag_max"] < 1.0
            say(f"real clock {r['rate']:g} S/s x 3 channels, {args.seconds:g} s hold: {r['status']} "
                f"({r['reason']}); wall {r['wall']:.1f} s; {r['in_file']} of {r['planned']} planned samples in the "
                f"file; reads trail the device by at most {r['lag_max'] * 1e3:.1f} ms, growing "
                f"{r['lag_growth'] * 1e3:.1f} ms/s ({'keeps up' if keeps_up else 'falls behind: the 10 s buffer would overflow'}); "
                f"hold error {r['hold_error'] * 1e3:+.3f} ms")
    write_section("daq_acquisition", "Hardware-clocked acquisition", "python bench/daq_acquisition.py", lines)


if __name__ == "__main__":
    main()
