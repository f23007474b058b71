"""The amplifier's high-voltage enable, driven by a DAQ digital output under the device's hardware watchdog.

A dead, frozen or unpowered host cannot zero a level it set, and the dead-man's switch process dies
with the host. An enable line does not need the host: the line is high only while the run pets the
DAQ's own watchdog timer, and when the timer expires the device drives the line to its expiration
state, low, which (wired to the amplifier's HV enable input) switches the high voltage off.

What NI documents: a watchdog timer task with digital-output expiration states
(``WatchdogTask.cfg_watchdog_do_expir_states`` with ``DOExpirationState(line, Level.LOW)``, in
nidaqmx-python's ``system/watchdog.py``); after an expiry the line is locked in that state and
writes fail until ``clear_expiration()``; on a CompactDAQ the timer belongs to the chassis.
What no document found here confirms: which Trek 10/40A input disables its output, with which
polarity and logic level, and how fast; that is wired and checked on the rig (docs/rig.md).
"""

from __future__ import annotations

import time
from typing import Callable, Protocol

from .daq import device_identity, import_nidaqmx
from .errors import InstrumentLost

EXPIRED_CODES = (-200678, -201434)  # writes refused after an expiry: the line is at its state, low


class EnableLine(Protocol):
    """The HV enable. ``disable`` is part of the safe state: it never raises, it reports."""

    identity: str

    def arm(self) -> None:
        """Start the hardware watchdog's timer, then drive the line high (HV enabled)."""

    def pet(self) -> None:
        """Reset the timer (rate-limited); raises InstrumentLost if the line is gone or expired."""

    def disable(self) -> list[str]:
        """Drive the line low (HV disabled); what failed, never an exception."""

    def close(self) -> None: ...


class NidaqmxEnable:
    """One NI-DAQmx digital output line (``port0/line0``) as the enable, low at open and at close."""

    PET_PERIOD = 0.05  # s: at most this often (and at most a tenth of the timeout)

    def __init__(self, device: str, line: str, hardware_watchdog: float, chassis: str | None = None):
        self._nd = import_nidaqmx(device)
        self.line = f"{device}/{line}"
        self.chassis = chassis or device
        self.timeout = float(hardware_watchdog)
        self._pet_period = min(self.PET_PERIOD, self.timeout / 10)
        self._last_pet = 0.0
        self._started = False
        self._wd = self._call("arming its hardware watchdog", self._make_watchdog)  # before other tasks
        try:
            self._task = self._call("opening the line", self._open_line)
            self._call("driving the line low", lambda: self._task.write(False, auto_start=True))
        except BaseException:
            self._wd.close()
            raise
        self.identity = f"{device_identity(self._nd, device)}, HV enable {self.line}"

    def _make_watchdog(self):
        from nidaqmx.constants import Level
        from nidaqmx.system.watchdog import DOExpirationState

        wd = self._nd.system.WatchdogTask(self.chassis, timeout=self.timeout)
        try:
            wd.cfg_watchdog_do_expir_states([DOExpirationState(self.line, Level.LOW)])
        except BaseException:
            wd.close()
            raise
        return wd

    def _open_line(self):
        t = self._nd.Task()
        try:
            t.do_channels.add_do_chan(self.line)
        except BaseException:
            t.close()
            raise
        return t

    def _call(self, what: str, fn: Callable):
        try:
            return fn()
        except self._nd.errors.DaqError as exc:
            raise InstrumentLost(f"DAQ {self.line} (HV enable): {what}: {exc}") from exc

    def arm(self) -> None:
        if not self._started:
            def go():
                self._wd.start()
                self._wd.reset_timer()
            self._call("starting the hardware watchdog", go)
            self._started = True
            self._last_pet = time.monotonic()
        self._call("driving the line high", lambda: self._task.write(True, auto_start=True))

    def pet(self) -> None:
        now = time.monotonic()
        if self._started and now - self._last_pet >= self._pet_period:
            self._last_pet = now
            self._call("resetting the hardware watchdog", self._wd.reset_timer)

    def disable(self) -> list[str]:
        try:
            self._task.write(False, auto_start=True)
            return []
        except self._nd.errors.DaqError as exc:
            return [] if exc.error_code in EXPIRED_CODES else [f"HV enable {self.line} low: {exc}"]
        except Exception as exc:  # noqa: BLE001 - the safe state reports, it does not raise
            return [f"HV enable {self.line} low: {exc}"]

    def close(self) -> None:
        self.disable()
        for t in (self._task, self._wd):
            try:
                t.close()
            except Exception:  # noqa: BLE001
                pass

    @staticmethod
    def fresh_disable(device: str, line: str) -> list[str]:
        """The line low on a fresh task (the watchdog process's safe state; the dead run's task died with it)."""
        try:
            nd = import_nidaqmx(device)
            with nd.Task() as t:
                t.do_channels.add_do_chan(f"{device}/{line}")
                t.write(False, auto_start=True)
            return []
        except Exception as exc:  # noqa: BLE001
            if getattr(exc, "error_code", None) in EXPIRED_CODES:
                return []
            return [f"HV enable {device}/{line} low: {exc}"]
