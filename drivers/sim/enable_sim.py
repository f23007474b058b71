"""A simulated HV enable line: a DAQ digital output under the device's own watchdog timer, and the
amplifier's enable input it drives.

Modelled as NI documents the watchdog (nidaqmx-python ``system/watchdog.py``, the WatchdogTask
with ``DOExpirationState``; NI's cDAQ chassis manuals): the timer starts with the task, each
``reset_timer`` restarts it, and ``timeout`` s after the last reset the device drives the line to
its expiration state (low) by itself, with no host involved; the line then refuses writes until the
expiration is cleared. The amplifier's output follows a low enable to 0 V at its slew rate: which
Trek input this is, and how fast it acts, no document found here states (docs/rig.md: a check on
the rig), so the model is the simplest one, an output that is commanded to 0 V.
"""

from __future__ import annotations

import math
from typing import Callable

from ..errors import InstrumentLost


class SimulatedEnableLine:
    """The device side (``high_at``, ``expires_at``: the truth) and the driver side (drivers.enable_line.EnableLine)."""

    def __init__(self, clock: Callable[[], float], timeout: float, before_change: Callable[[], None] = lambda: None):
        self.clock, self.timeout, self.before_change = clock, float(timeout), before_change
        self.high = False
        self.started = False
        self._last_reset = -math.inf
        self.identity = f"simulated DAQ, HV enable (watchdog {self.timeout:g} s)"

    # ---- the device ----
    def expires_at(self) -> float:
        """When the timer runs out (inf: not started, or the line is low anyway)."""
        return self._last_reset + self.timeout if self.started and self.high else math.inf

    def high_at(self, t: float) -> bool:
        """Whether the amplifier is enabled at time ``t``."""
        return self.high and t < self.expires_at()

    def _expired(self) -> bool:
        return self.started and self.clock() >= self._last_reset + self.timeout

    def _write(self, high: bool) -> None:
        if self._expired():
            raise InstrumentLost("simulated DAQ: write failed because the watchdog timer expired")
        self.before_change()
        self.high = high

    # ---- the driver ----
    def arm(self) -> None:
        if not self.started:
            self.started, self._last_reset = True, self.clock()
        self._write(True)

    def pet(self) -> None:
        if self._expired():
            raise InstrumentLost("simulated DAQ: the HV enable's watchdog timer expired")
        self._last_reset = self.clock()

    def disable(self) -> list[str]:
        if self._expired():  # the device has put the line low itself
            self.before_change()
            self.high = False
            return []
        self._write(False)
        return []

    def close(self) -> None:
        self.disable()
