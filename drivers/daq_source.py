"""A DAQ analog output as the amplifier's source: levels on demand, waveforms hardware-timed.

:class:`DaqSource` holds the rules (levels inside the source range, waveforms that end at their
rest level, a safe state from any state) over an analog-output backend: :class:`NidaqmxAo` on NI
hardware (optional ``nidaqmx`` package), ``drivers.sim.daq_sim.SimulatedAo`` on the simulated bench.

A DAQ output has no relay: "output off" is 0 V on the line with every task closed. A finite AO
task plays exactly ``samps_per_chan`` samples and the line then rests at the last one, so a
waveform that ends at 0 V leaves the amplifier at 0 V even if the host dies; a level set on
demand stays, which is what the run's watchdog covers.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from .daq import device_identity, import_nidaqmx
from .errors import InstrumentLost, SafetyError

MAX_AO_RATE = 100e3  # S/s; below what NI multifunction devices sustain on one AO line


class AoBackend(Protocol):
    @property
    def identity(self) -> str: ...
    def level(self, volts: float) -> None: ...
    def play(self, volts: np.ndarray, rate: float) -> None: ...
    def safe_state(self) -> list[str]: ...
    def close(self) -> None: ...
    def release(self) -> None: ...


class DaqSource:
    """One AO line driving the amplifier input, in source volts."""

    def __init__(self, backend: AoBackend, ao_range: tuple[float, float]):
        self.backend = backend
        self.ao_range = (float(ao_range[0]), float(ao_range[1]))
        self.v_low: float | None = None
        self.v_high: float | None = None

    @property
    def idn(self) -> str:
        return self.backend.identity

    def prepare(self, v_low: float, v_high: float) -> None:
        """Set the source range (inside the AO range, containing 0 V) and put the line at 0 V."""
        lo, hi = self.ao_range
        if not (math.isfinite(v_low) and math.isfinite(v_high) and lo <= v_low <= 0.0 <= v_high <= hi):
            raise SafetyError(f"DAQ: source range [{v_low}, {v_high}] V must contain 0 V and lie inside the AO "
                              f"range [{lo}, {hi}] V")
        self.v_low = self.v_high = None
        self.backend.level(0.0)
        start = getattr(self.backend, "start_watchdog", None)
        if start is not None:  # armed now, not at open: the timer runs from the first heartbeat on
            start()
        self.v_low, self.v_high = float(v_low), float(v_high)

    def _check(self, volts: np.ndarray) -> None:
        if self.v_low is None or self.v_high is None:
            raise SafetyError("DAQ: prepare() (source range set, line at 0 V) must come first")
        if not np.all(np.isfinite(volts)) or volts.min() < self.v_low - 1e-12 or volts.max() > self.v_high + 1e-12:
            raise SafetyError(f"DAQ: {volts.min():g}..{volts.max():g} V is outside the source range "
                              f"[{self.v_low}, {self.v_high}] V")

    def set_dc(self, volts: float) -> None:
        """A level set from software; it stays on if the host dies (the watchdog's job)."""
        self._check(np.array([float(volts)]))
        self.backend.level(float(volts))

    def play(self, volts: np.ndarray, rate: float) -> None:
        """Play a waveform once at ``rate`` S/s; it must start and end at 0 V, where the line then rests."""
        v = np.asarray(volts, dtype=float)
        if v.ndim != 1 or v.size < 2:
            raise SafetyError("DAQ: a waveform needs at least 2 samples")
        if not (math.isfinite(rate) and 0 < rate <= MAX_AO_RATE):
            raise SafetyError(f"DAQ: sample rate {rate!r} S/s must be in (0, {MAX_AO_RATE:g}]")
        self._check(v)
        if abs(v[-1]) > 1e-9 or abs(v[0]) > 1e-9:
            raise SafetyError("DAQ: the waveform must start and end at 0 V")
        self.backend.play(v, float(rate))

    def safe_state(self) -> list[str]:
        """0 V on the line and every task closed, from any state; never raises."""
        try:
            return self.backend.safe_state()
        except Exception as exc:  # noqa: BLE001 - the safe state reports, it does not raise
            return [f"DAQ safe state: {exc}"]

    def pet(self) -> None:
        """Keep a hardware watchdog, where the backend has one, from expiring."""
        pet = getattr(self.backend, "pet", None)
        if pet is not None:
            pet()

    def close(self) -> None:
        self.backend.close()


class NidaqmxAo:
    """One NI-DAQmx AO line: an on-demand task for levels, a finite clocked task for waveforms.

    The two never hold the line at once: each closes the other first.

    ``hardware_watchdog`` (s): also arm the device's own watchdog timer task with 0 V as the AO
    line's expiration state, reset by :meth:`pet` from the run's heartbeat; if the host stops
    petting it (a crash, a hang, a lost network link), the hardware puts the line at 0 V itself.
    NI documents AO expiration states for CompactDAQ chassis (e.g. cDAQ-9185/9189 user manual:
    AO, DO and CO channels, timeout up to ~107 s, optionally on network loss); on devices whose
    watchdog covers digital outputs only (NI's X Series documentation names DO expiration states)
    arming fails, and the run refuses to start rather than run without it. After an expiration
    writes fail (-200678) until ``clear_expiration()``.

    On a CompactDAQ the watchdog task belongs to the *chassis* (``chassis``, e.g. ``cDAQ1``) while
    the line is the *module's* (``device``, e.g. ``cDAQ1Mod1``), as NI's own watchdog test makes
    it; without ``chassis`` both are ``device`` (a one-piece device). The task is made at open,
    before any other task on the device, and started (with a reset) only at :meth:`start_watchdog`,
    from the arming step: the timer never runs while the run file and its watchdog process start.
    """

    PET_PERIOD = 0.05  # s: at most this often (and at most a tenth of the timeout)

    def __init__(self, device: str, channel: str, ao_range: tuple[float, float],
                 hardware_watchdog: float | None = None, chassis: str | None = None):
        self._nd = import_nidaqmx(device)
        self.device, self.line = device, f"{device}/{channel}"
        self.chassis = chassis or device
        self.ao_range = ao_range
        self._static = None
        self._timed = None
        self._wd = None
        self._wd_started = False
        self._last_pet = 0.0
        self._pet_period = self.PET_PERIOD
        if hardware_watchdog is not None:  # before any other task: a chassis allows nothing else meanwhile
            self._pet_period = min(self.PET_PERIOD, float(hardware_watchdog) / 10)
            self._call("arming the hardware watchdog", lambda: self._make_watchdog(float(hardware_watchdog)))

    def _make_watchdog(self, timeout: float) -> None:
        from nidaqmx.constants import WatchdogAOExpirState
        from nidaqmx.system.watchdog import AOExpirationState

        wd = self._nd.system.WatchdogTask(self.chassis, timeout=timeout)
        try:
            wd.cfg_watchdog_ao_expir_states([AOExpirationState(self.line, 0.0, WatchdogAOExpirState.VOLTAGE)])
        except BaseException:
            wd.close()
            raise
        self._wd = wd

    def start_watchdog(self) -> None:
        """Start the hardware watchdog's timer and reset it at once (no-op without one, or if started)."""
        if self._wd is None or self._wd_started:
            return

        def go():
            self._wd.start()
            self._wd.reset_timer()
        self._call("starting the hardware watchdog", go)
        self._wd_started = True
        import time

        self._last_pet = time.monotonic()

    def pet(self) -> None:
        """Reset the hardware watchdog's timer (no-op without one, or before it is started)."""
        import time

        now = time.monotonic()
        if self._wd_started and now - self._last_pet >= self._pet_period:
            self._last_pet = now
            self._call("resetting the hardware watchdog", self._wd.reset_timer)

    @property
    def identity(self) -> str:
        return f"{device_identity(self._nd, self.device)}, AO {self.line}"

    def _task(self):
        t = self._nd.Task()
        t.ao_channels.add_ao_voltage_chan(self.line, min_val=self.ao_range[0], max_val=self.ao_range[1])
        return t

    def _close(self, name: str) -> None:
        t = getattr(self, name)
        setattr(self, name, None)
        if t is not None:
            t.close()

    def release(self) -> None:
        """Close this line's tasks (it rests at its last value, 0 V after prepare) so that a clocked
        AO + AI task pair (drivers.daq.NidaqmxBackend) can take the line."""
        self._call("releasing the line", lambda: (self._close("_timed"), self._close("_static")))

    def _call(self, what: str, fn):
        try:
            return fn()
        except self._nd.errors.DaqError as exc:
            raise InstrumentLost(f"DAQ {self.line}: {what}: {exc}") from exc

    def level(self, volts: float) -> None:
        def go():
            self._close("_timed")
            if self._static is None:
                self._static = self._task()
            self._static.write(float(volts), auto_start=True)
        self._call(f"level {volts:g} V", go)

    def play(self, volts: np.ndarray, rate: float) -> None:
        from nidaqmx.constants import AcquisitionType

        def go():
            self._close("_static")
            self._close("_timed")
            t = self._task()
            self._timed = t
            # a finite task plays exactly samps_per_chan samples (default 1000): the whole waveform
            t.timing.cfg_samp_clk_timing(rate, sample_mode=AcquisitionType.FINITE, samps_per_chan=volts.size)
            t.write(volts, auto_start=False)
            t.start()
        self._call(f"waveform of {volts.size} samples", go)

    def safe_state(self) -> list[str]:
        failed = []
        for name in ("_timed", "_static"):
            try:
                self._close(name)
            except Exception as exc:  # noqa: BLE001
                failed.append(f"close {name[1:]} task: {exc}")
        try:
            with self._task() as t:
                t.write(0.0, auto_start=True)
        except Exception as exc:  # noqa: BLE001
            failed.append(f"AO {self.line} to 0 V: {exc}")
        return failed

    def close(self) -> None:
        for name in ("_timed", "_static", "_wd"):
            try:
                self._close(name)
            except Exception:  # noqa: BLE001
                pass


class NidaqmxMonitors:
    """The amplifier's voltage and current monitors on two NI-DAQmx analog inputs, read on demand
    (one software-timed sample per channel per call, in monitor volts)."""

    def __init__(self, device: str, voltage_channel: str, current_channel: str, ai_range: tuple[float, float]):
        self._nd = nidaqmx = import_nidaqmx(device)
        self.channels = (f"{device}/{voltage_channel}", f"{device}/{current_channel}")
        self.identity = f"NI {self.channels[0]} (voltage monitor), {self.channels[1]} (current monitor)"
        try:
            self._task = nidaqmx.Task()
            for ch in self.channels:
                self._task.ai_channels.add_ai_voltage_chan(ch, min_val=ai_range[0], max_val=ai_range[1])
        except nidaqmx.errors.DaqError as exc:
            raise InstrumentLost(f"DAQ monitors {self.channels}: {exc}") from exc

    def read(self) -> tuple[float, float]:
        try:
            v = self._task.read()
        except self._nd.errors.DaqError as exc:
            raise InstrumentLost(f"DAQ monitors: {exc}") from exc
        try:
            vm, im = (float(x) for x in v)
        except (TypeError, ValueError):
            raise InstrumentLost(f"DAQ monitors: expected two values, got {v!r}") from None
        return vm, im

    def close(self) -> None:
        try:
            self._task.close()
        except Exception:  # noqa: BLE001
            pass
