"""A stand-in for nidaqmx's Task objects that records every call and models what the hardware does
with them, as the nidaqmx documentation states it.

Modelled: a FINITE analog-output task generates exactly ``samps_per_chan`` samples (default 1000)
from its buffer, regenerating the buffer when it is shorter, and the output then rests at the last
sample generated; an on-demand write (no timing) sets the output at once; the line keeps its value
when a task closes; a line held by an open task cannot be added to another (DAQmx's "resource
reserved", error -50103). Enough to check what the backends ask of the hardware, not a DAQ
simulator.
"""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np
from nidaqmx.constants import AcquisitionType
from nidaqmx.errors import DaqError


class FakeDevice:
    """One AO line's resting level and the log of every task call."""

    def __init__(self):
        self.level = 0.0
        self.log: list[tuple] = []
        self.tasks: list["FakeTask"] = []
        self.holders: dict[str, "FakeTask"] = {}
        self.fail = False  # the device is gone: every call raises
        self.ai_source = lambda: ()  # what the analog inputs read (one value per channel)
        self.do: dict[str, bool] = {}  # digital output lines' levels (True: high)


class FakeTask:
    def __init__(self, dev: FakeDevice):
        self.dev = dev
        dev.tasks.append(self)
        self.mode = None
        self.samps_per_chan = None
        self.buffer = None
        self.closed = False
        log = dev.log
        self.ai_channels = SimpleNamespace(add_ai_voltage_chan=lambda ch, **kw: log.append(("ai_chan", ch, kw)))
        self.ao_channels = SimpleNamespace(add_ao_voltage_chan=self._add_ao)
        self.do_channels = SimpleNamespace(add_do_chan=self._add_do)
        self.do_lines: list[str] = []
        self.timing = SimpleNamespace(cfg_samp_clk_timing=self._timing)
        self.triggers = SimpleNamespace(start_trigger=SimpleNamespace(
            cfg_dig_edge_start_trig=lambda src: log.append(("start_trigger", src))))
        self.in_stream = SimpleNamespace(input_buf_size=0, avail_samp_per_chan=0)  # an AI task's buffer

    def _check(self):
        if self.dev.fail:
            raise DaqError("Device not present (fake)", -201003)

    def _add_ao(self, ch, **kw):
        self._check()
        self.dev.log.append(("ao_chan", ch, kw))
        holder = self.dev.holders.get(ch)
        if holder is not None and not holder.closed:
            raise DaqError(f"Resource reserved: {ch} (fake)", -50103)
        self.dev.holders[ch] = self

    def _add_do(self, ch, **kw):
        self._check()
        self.dev.log.append(("do_chan", ch))
        holder = self.dev.holders.get(ch)
        if holder is not None and not holder.closed:
            raise DaqError(f"Resource reserved: {ch} (fake)", -50103)
        self.dev.holders[ch] = self
        self.do_lines.append(ch)

    def _timing(self, rate, source="", active_edge=None, sample_mode=AcquisitionType.FINITE, samps_per_chan=1000):
        self.dev.log.append(("timing", rate, sample_mode, samps_per_chan))
        self.mode, self.samps_per_chan = sample_mode, samps_per_chan

    def write(self, data, auto_start=False):
        self._check()
        wd = getattr(self.dev, "watchdog", None)
        if wd is not None and not wd.closed:
            wd.check()
        self.dev.log.append(("write", np.size(data), auto_start))
        if self.do_lines:  # a digital line: on demand
            for ch in self.do_lines:
                self.dev.do[ch] = bool(data)
            return
        if self.mode is None:  # on-demand: the output follows at once
            self.dev.level = float(np.ravel(data)[-1])
        else:
            self.buffer = np.asarray(data, float).ravel()

    def start(self):
        self._check()
        self.dev.log.append(("start",))
        if self.mode is AcquisitionType.FINITE and self.buffer is not None:
            played = np.resize(self.buffer, self.samps_per_chan)  # regenerates a shorter buffer
            self.dev.level = float(played[-1])

    def read(self, number_of_samples_per_channel=None, timeout=10.0):
        """On demand (no timing): one sample per channel, a list for several channels."""
        self._check()
        self.dev.log.append(("read",))
        return list(self.dev.ai_source())

    def stop(self):
        self.dev.log.append(("stop",))

    def close(self):
        self.closed = True
        self.dev.log.append(("close",))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class FakeWatchdogTask:
    """nidaqmx.system.WatchdogTask as NI's source and tests show it: made on the chassis (NI's
    test_watchdog.py uses the cDAQ-9189, with expiration states on the NI 9263 module's lines),
    started, reset by reset_timer(). It expires by elapsed time: ``timeout`` s after the start or
    the last reset, the AO lines go to their states and every write to them fails with -200678
    (WRITE_FAILED_BECAUSE_WATCHDOG_EXPIRED) until clear_expiration(). ``expire()`` forces it."""

    def __init__(self, dev: FakeDevice, device_name: str, timeout: float = 10):
        chassis = getattr(dev, "chassis", None)
        if chassis is not None and device_name != chassis:  # a module has no watchdog timer of its own
            raise DaqError(f"{device_name}: watchdog timer tasks belong to the chassis {chassis} (fake)", -200220)
        self.dev, self.timeout = dev, timeout
        self.states: list = []
        self.do_states: list = []
        self.resets = 0
        self.started = self.closed = self.expired = False
        self._since = 0.0
        dev.log.append(("watchdog", device_name, timeout))
        dev.watchdog = self

    def cfg_watchdog_ao_expir_states(self, states):
        if getattr(self.dev, "watchdog_do_only", False):
            raise DaqError("AO expiration states are not supported by this device (fake)", -201168)
        self.states = list(states)

    def cfg_watchdog_do_expir_states(self, states):
        self.do_states = list(states)

    def start(self):
        self.started = True
        self._since = time.monotonic()

    def reset_timer(self):
        self.check()
        self.resets += 1
        self._since = time.monotonic()

    def check(self):
        """Expire if the timer has run out; a line locked by an expiry refuses writes."""
        if self.started and not self.expired and time.monotonic() - self._since > self.timeout:
            self.expire()
        if self.expired:
            raise DaqError("Write failed because the watchdog timer expired (fake)", -200678)

    def expire(self):
        self.expired = True
        for s in self.states:
            self.dev.level = float(s.expiration_state)
        from nidaqmx.constants import Level

        for s in self.do_states:
            self.dev.do[s.physical_channel] = s.expiration_state == Level.HIGH

    def clear_expiration(self):
        self.expired = False
        self._since = time.monotonic()

    def close(self):
        self.closed = True
