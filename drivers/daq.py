"""DAQ: clocked analog output with synchronized analog input (amplifier monitors, laser analog out).

:class:`DaqBackend` is the seam: :class:`NidaqmxBackend` on NI hardware (optional ``nidaqmx``
package, which imports without the NI driver; a task then raises DaqNotFoundError, reported here
as a clear InstrumentLost), and ``drivers.sim.bench.SimulatedDaq`` on the simulated bench.
Synchronisation follows NI's ai_ao_sync example: both tasks on one sample clock, AO started on
``ai/StartTrigger``, AO written without auto-start, AO started before AI.
"""

from __future__ import annotations

from typing import Protocol, Sequence

import numpy as np

from .errors import InstrumentError, InstrumentLost, SafetyError


class DaqBackend(Protocol):
    def configure(self, ao_channel: str, ai_channels: Sequence[str], rate: float, ao_range: tuple[float, float],
                  ai_range: tuple[float, float] = (-10.0, 10.0)) -> None: ...
    def write_ao(self, volts: np.ndarray) -> None: ...
    def start(self) -> None: ...
    def read_ai(self, n: int, timeout: float) -> np.ndarray: ...
    def stop(self) -> None: ...
    def safe_state(self) -> list[str]: ...
    def close(self) -> None: ...
    @property
    def acquired(self) -> int: ...
    @property
    def identity(self) -> str: ...


def nidaqmx_available() -> tuple[bool, str]:
    """Whether NI-DAQmx can be used here, and why not."""
    try:
        import nidaqmx  # noqa: F401
    except ImportError:
        return False, "the optional 'nidaqmx' package is not installed (pip install '.[daq]')"
    try:
        import nidaqmx.system

        devices = list(nidaqmx.system.System.local().devices)
    except Exception as exc:  # noqa: BLE001 - DaqNotFoundError and friends
        return False, f"NI-DAQmx driver not found ({type(exc).__name__}: {exc})"
    return True, ", ".join(d.name for d in devices) or "no devices"


def import_nidaqmx(device: str):
    """The nidaqmx module, or InstrumentLost saying why NI-DAQmx cannot be used for ``device``."""
    ok, why = nidaqmx_available()
    if not ok:
        raise InstrumentLost(f"DAQ {device!r}: {why}")
    import nidaqmx

    return nidaqmx


def device_identity(nidaqmx, device: str) -> str:
    """"NI <product> <device> s/n <serial>", or just the name when the device cannot say."""
    try:
        d = nidaqmx.system.Device(device)
        return f"NI {d.product_type} {device} s/n {d.serial_num}"
    except Exception:  # noqa: BLE001
        return f"NI {device}"


OVERFLOW_CODES = (-200279, -200010)  # samples no longer available; FIFO overflow
LOST_CODES = (-88705, -88709, -201003, -50405)  # device not present, removed, or cannot be accessed


class NidaqmxBackend:
    """Clocked AO + AI on one NI device (hardware-timed, ends at 0 V by construction of the waveform)."""

    def __init__(self, device: str):
        self._nidaqmx = import_nidaqmx(device)
        self.device = device
        self.ao = self.ai = None
        self._ao_channel = ""
        self._ai_n = 0
        self._rate = 0.0
        self._ao_written = False
        self._read = 0  # samples read since the AI task started

    @property
    def identity(self) -> str:
        return device_identity(self._nidaqmx, self.device)

    def configure(self, ao_channel, ai_channels, rate, ao_range, ai_range=(-10.0, 10.0)) -> None:
        from nidaqmx.constants import AcquisitionType

        nd = self._nidaqmx
        self.ai, self.ao = nd.Task(), nd.Task()
        for ch in ai_channels:
            self.ai.ai_channels.add_ai_voltage_chan(f"{self.device}/{ch}", min_val=ai_range[0], max_val=ai_range[1])
        self._ai_n = len(ai_channels)
        self._rate = float(rate)
        self.ai.timing.cfg_samp_clk_timing(rate, sample_mode=AcquisitionType.CONTINUOUS)
        self.ai.in_stream.input_buf_size = int(max(10.0 * rate, 10_000))  # 10 s of slack before an overflow
        if ao_channel is None:  # the source is elsewhere (a generator): AI alone, started in software
            self.ao.close()
            self.ao = None
            return
        self._ao_channel = f"{self.device}/{ao_channel}"
        self.ao.ao_channels.add_ao_voltage_chan(self._ao_channel, min_val=ao_range[0], max_val=ao_range[1])
        self.ao.triggers.start_trigger.cfg_dig_edge_start_trig(f"/{self.device}/ai/StartTrigger")

    def write_ao(self, volts) -> None:
        """Load one hardware-timed waveform; it must end at 0 V, where the output then rests.

        A finite AO task plays exactly ``samps_per_chan`` samples (nidaqmx's default is 1000), so
        the count is set to the waveform's length here: with the default a longer waveform would
        stop, and rest, at its 1000th sample, and a shorter one would be replayed up to it.
        """
        from nidaqmx.constants import AcquisitionType

        v = np.asarray(volts, float)
        if v.ndim != 1 or v.size < 2:
            raise SafetyError("DAQ: the AO waveform must be a 1-D array of at least 2 samples")
        if not np.all(np.isfinite(v)) or abs(v[-1]) > 1e-9:
            raise SafetyError("DAQ: the AO waveform must be finite and end at 0 V")
        self.ao.timing.cfg_samp_clk_timing(self._rate, sample_mode=AcquisitionType.FINITE, samps_per_chan=v.size)
        self.ao.write(v, auto_start=False)
        self._ao_written = True

    def start(self) -> None:
        if self._ao_written:
            self.ao.start()  # armed on ai/StartTrigger: it begins with the first AI sample clock
        self._read = 0
        self.ai.start()

    def read_ai(self, n, timeout) -> np.ndarray:
        from nidaqmx.stream_readers import AnalogMultiChannelReader

        buf = np.zeros((self._ai_n, n))
        try:
            AnalogMultiChannelReader(self.ai.in_stream).read_many_sample(buf, n, timeout=timeout)
        except self._nidaqmx.errors.DaqError as exc:
            code = getattr(exc, "error_code", None)
            if code in OVERFLOW_CODES:
                raise InstrumentError(f"DAQ: the AI buffer overflowed: samples were lost before they were read "
                                      f"(NI-DAQmx {code})") from exc
            if code in LOST_CODES:
                raise InstrumentLost(f"DAQ {self.device}: device gone ({exc})") from exc
            raise InstrumentError(f"DAQ read: {exc}") from exc
        self._read += n
        return buf

    @property
    def acquired(self) -> int:
        """Samples per channel the device has acquired since the AI task started: those read plus those
        waiting in its buffer (NI's ``avail_samp_per_chan``, which is defined for this run of the task;
        ``total_samp_per_chan_acquired`` is not documented as restarting with the task)."""
        if self.ai is None:
            return self._read
        return self._read + int(self.ai.in_stream.avail_samp_per_chan)

    def stop(self) -> None:
        for t in (self.ao, self.ai):
            if t is not None:
                t.stop()
        self._ao_written = False
        self._read = 0  # samples read since the AI task started

    def close(self) -> None:
        for t in (self.ao, self.ai):
            try:
                if t is not None:
                    t.close()
            except Exception:  # noqa: BLE001
                pass
        self.ao = self.ai = None

    def safe_state(self) -> list[str]:
        failed = []
        for t in (self.ao, self.ai):
            try:
                if t is not None:
                    t.close()
            except Exception as exc:  # noqa: BLE001
                failed.append(f"close task: {exc}")
        self.ao = self.ai = None
        if not self._ao_channel:
            return failed  # no AO line of ours: the source's own safe state zeroes it
        try:
            with self._nidaqmx.Task() as t:
                t.ao_channels.add_ao_voltage_chan(self._ao_channel)
                t.write(0.0, auto_start=True)
        except Exception as exc:  # noqa: BLE001
            failed.append(f"AO to 0 V: {exc}")
        return failed
