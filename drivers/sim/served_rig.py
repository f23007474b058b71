"""The simulated rig in a process of its own, reached by the run exactly as hardware is.

``lab sim serve`` uses it: the generator simulator on TCP (127.0.0.1 only), the LK-G3000
simulator on a pty, and the amplifier's monitors served as a SCPI multichannel voltmeter. The
physics is advanced continuously on the real clock (not only when an instrument is read), and the
amplifier's true output is appended to a truth file as JSON lines,
``{"t": <time.monotonic() s>, "output": <V>, "output_on": <bool>, "spot": <m>}``, every iteration of the
physics loop (about every millisecond, at least every 2 ms on a quiet host) and on every change.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import TextIO

from drivers.clock import RealClock

from .bench import SimSettings, SimulatedBench
from .meter_sim import MeterSimulator

VOLTAGE_CHANNEL, CURRENT_CHANNEL = "101", "102"


class ServedRig:
    """A simulated bench whose instruments are served to other processes; ``close()`` stops it."""

    def __init__(self, settings: SimSettings, truth: str | Path | None = None, period: float = 1e-3):
        self.bench = SimulatedBench(settings, RealClock())
        self.meter = MeterSimulator(self._monitor_volts, faults=settings.faults)
        self.period = period
        self._truth: TextIO | None = open(truth, "a", buffering=1, encoding="utf-8") if truth else None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._physics, name="served-physics", daemon=True)
        self._thread.start()

    @property
    def generator_address(self) -> str:
        return self.bench.generator.address

    @property
    def meter_address(self) -> str:
        return self.meter.address

    @property
    def laser_port(self) -> str:
        return self.bench.laser.port

    def _monitor_volts(self) -> dict[str, float]:
        vm, im = self.bench.monitors()
        if self.bench.s.faults.meter_swapped:  # wired the wrong way round
            vm, im = im, vm
        return {VOLTAGE_CHANNEL: vm, CURRENT_CHANNEL: im}

    def _physics(self) -> None:
        while not self._stop.is_set():
            self.bench.advance()
            self.write_truth()
            time.sleep(self.period)

    def write_truth(self) -> None:
        if self._truth is None:
            return
        b = self.bench
        out, on = float(b.output), bool(b.generator.ch[1].output)
        self._truth.write(json.dumps({"t": time.monotonic(), "output": out, "output_on": on,
                                      "spot": float(b.laser_distance)}) + "\n")

    def refuse_generator(self, seconds: float) -> None:
        """The generator drops its connections and refuses new ones for ``seconds``."""
        self.bench.generator.refuse(seconds)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.meter.close()
        self.bench.close()
        if self._truth is not None:
            self.write_truth()
            self._truth.close()
            self._truth = None
