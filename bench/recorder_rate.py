"""The recorder's sustained rate under its flush policy against one bulk h5py write of the same data,
and the run engine's overhead per sample, side by side in one run.

    python bench/recorder_rate.py [--samples 200000]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from drivers.clock import VirtualClock  # noqa: E402
from drivers.keyence_lkg import LaserReading, ReadingState  # noqa: E402
from lab.config import load_bench  # noqa: E402
from lab.engine import run  # noqa: E402
from lab.recorder import Recorder  # noqa: E402
from lab.rig import Reading, Rig  # noqa: E402
from lab.schema import SAMPLES  # noqa: E402
from protocols.load import protocol_from_toml  # noqa: E402
from lab.preflight import validate  # noqa: E402


def recorder_rate(d: Path, n: int) -> float:
    rec = Recorder(d / "rec.h5", {}, "virtual", flush_interval=0.5)
    t = time.perf_counter()
    for k in range(n):
        rec.append(time=k * 1e-3, time_planned=k * 1e-3, voltage_command=1000.0, voltage_monitor=1000.0, current_monitor=1e-6,
                   displacement=1e-3, laser_distance=0.03, laser_state=0, segment=1)
    rec.close("completed", "bench")
    return n / (time.perf_counter() - t)


def bulk_rate(d: Path, n: int) -> float:
    t = time.perf_counter()
    with h5py.File(d / "bulk.h5", "w") as f:
        g = f.create_group("samples")
        for fld in SAMPLES:
            g.create_dataset(fld.name, data=np.zeros(n, dtype=fld.dtype))
    return n / (time.perf_counter() - t)


class InstantRig:
    """The engine's view of a rig whose instruments answer instantly (isolates engine + recorder)."""

    def __init__(self):
        self.clock = VirtualClock()

    guard = None
    has_monitors = False

    def arm(self, confirmed, log_path=None):
        pass

    def heartbeat(self, grace=0.3):
        pass

    def check_source(self):
        pass

    def set_level(self, v):
        pass

    def start_segment(self, seg):
        pass

    def move_laser(self, d):
        pass

    def read(self):
        return Reading(LaserReading(ReadingState.VALID, 1e-3), float("nan"), float("nan"))

    def safe_state(self):
        return []


def engine_per_sample(d: Path, n: int, real_rig: bool) -> float:
    text = f"""
[protocol]
kind = "step_hold"
name = "bench"
[hold]
voltages = [1000.0]
hold = {n / 100.0}
rest = 0.0
sample_rate = 100.0
"""
    cfg = load_bench()
    proto = protocol_from_toml(text)
    plan, _ = validate(proto, cfg.limits)
    rig = Rig(cfg) if real_rig else InstantRig()
    rec = Recorder(d / f"eng{real_rig}.h5", {}, "virtual")
    t = time.perf_counter()
    res = run(proto, plan, rig, rec, armed=True)
    assert res.status == "completed", res.reason
    dt = time.perf_counter() - t
    if real_rig:
        rig.close()
    return dt / res.samples


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--samples", type=int, default=200_000)
    n = ap.parse_args().samples
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        r, b = recorder_rate(d, n), bulk_rate(d, n)
        print(f"recorder, one sample at a time, SWMR, flush every 0.5 s: {r:,.0f} samples/s")
        print(f"one bulk h5py write of the same {n:,} samples:            {b:,.0f} samples/s "
              f"(recorder at {r / b:.1%} of bulk)")
        e_inst = engine_per_sample(d, 20_000, real_rig=False)
        e_real = engine_per_sample(d, 5_000, real_rig=True)
        print(f"engine + recorder per sample (instruments answering instantly): {e_inst * 1e6:.1f} µs")
        print(f"engine per sample on the simulated bench (laser poll over a pty, monitors, physics): "
              f"{e_real * 1e6:.1f} µs")


if __name__ == "__main__":
    main()
