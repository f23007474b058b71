"""The DAQ on the simulated bench: its AO line as the amplifier's source, and clocked AI.

:class:`SimulatedAo` drives the bench's amplifier input (``SimulatedBench.daq_level`` /
``daq_play``) through the same :class:`drivers.daq_source.DaqSource` rules as NI hardware.
:class:`SimulatedDaq` is the clocked AO + AI backend (drivers.daq.DaqBackend): the AO waveform
starts with the AI sample clock, and every AI sample is the physics at its clock edge: the
amplifier's monitors (with noise, and their bandwidth where ``[sim] monitor_bandwidth`` gives one:
the Trek's figure is not confirmed here, so none is assumed) and the LK-G3000's analog output (offset, scale, noise, clipped
at the AI range, quantised to 16 bits over it, at the rail when the reading is invalid or over
range). It runs on the bench's clock, virtual or real.

Faults: ``daq_disconnect_at`` (from then on every call fails with InstrumentLost and the line keeps
its last value, the worst case of a lost device); ``daq_overflow_at`` (the AI buffer overflows:
the next read fails, as NI-DAQmx's error -200279 does).
"""

from __future__ import annotations

import math

import numpy as np

from ..errors import InstrumentError, InstrumentLost, InstrumentTimeout, SafetyError

SIGNALS = ("voltage_monitor", "current_monitor", "laser_analog")
AI_BITS = 16


class SimulatedAo:
    def __init__(self, bench):
        self.bench = bench

    @property
    def identity(self) -> str:
        return "Simulated DAQ AO (ao0)"

    def _alive(self, what: str) -> None:
        t_lost = self.bench.s.faults.daq_disconnect_at
        if t_lost is not None and self.bench.clock.now() >= t_lost:
            raise InstrumentLost(f"simulated DAQ: device gone ({what})")

    def level(self, volts: float) -> None:
        self._alive(f"level {volts:g} V")
        self.bench.daq_level(float(volts))

    def play(self, volts: np.ndarray, rate: float) -> None:
        self._alive("waveform")
        self.bench.daq_play(self.bench.clock.now(), rate, volts)

    def release(self) -> None:
        """Nothing holds a simulated line."""

    def safe_state(self) -> list[str]:
        try:
            self.level(0.0)
        except InstrumentLost as exc:
            return [str(exc)]
        return []

    def close(self) -> None:
        pass


class SimulatedDaq:
    """The clocked AO + AI backend on the simulated bench (the NI-DAQmx API seam)."""

    def __init__(self, bench, signals: dict[str, str] | None = None, laser_scale: float = 4e-3,
                 laser_offset: float = 0.0, ai_range: tuple[float, float] = (-10.0, 10.0)):
        """``signals``: AI channel name -> what it is wired to (one of SIGNALS; by default the names
        are the signals); ``laser_scale``: m per V of the controller's analog output, ``laser_offset``
        the displacement at 0 V (the controller's analog-output setting)."""
        self.bench = bench
        self.signals = dict(signals or {})
        self.laser_scale, self.laser_offset = float(laser_scale), float(laser_offset)
        self.ai_range = (float(ai_range[0]), float(ai_range[1]))
        self.rate = 1000.0
        self.ai: list[str] = []
        self.ao_range = (-10.0, 10.0)
        self._wave: np.ndarray | None = None
        self._t0: float | None = None
        self._read = 0
        self.buffer_seconds = 10.0  # the AI buffer holds this much (drivers.daq sets NI's to 10 s too)

    @property
    def identity(self) -> str:
        return "Simulated DAQ (NI-DAQmx API seam): AO + clocked AI"

    def _alive(self, what: str) -> None:
        f, now = self.bench.s.faults, self.bench.clock.now()
        if f.daq_disconnect_at is not None and now >= f.daq_disconnect_at:
            raise InstrumentLost(f"simulated DAQ: device gone ({what})")

    def configure(self, ao_channel, ai_channels, rate, ao_range, ai_range=None) -> None:
        self._alive("configure")
        if ai_range is not None:
            self.ai_range = (float(ai_range[0]), float(ai_range[1]))
        sig = [self.signals.get(ch, ch) for ch in ai_channels]
        for ch, name in zip(ai_channels, sig):
            if name not in SIGNALS:
                raise ValueError(f"simulated DAQ: AI channel {ch!r} is wired to nothing (signals: {', '.join(SIGNALS)})")
        self.ai, self.rate, self.ao_range = sig, float(rate), (float(ao_range[0]), float(ao_range[1]))
        self.has_ao = ao_channel is not None  # else the amplifier's source is elsewhere (a generator)

    def write_ao(self, volts) -> None:
        self._alive("write")
        if not getattr(self, "has_ao", True):
            raise SafetyError("DAQ: configured without an AO line")
        v = np.asarray(volts, float)
        if v.ndim != 1 or v.size < 2 or not np.all(np.isfinite(v)):
            raise SafetyError("DAQ: the AO waveform must be a finite 1-D array of at least 2 samples")
        if abs(v[-1]) > 1e-9:
            raise SafetyError("DAQ: the AO waveform must end at 0 V")
        if v.min() < self.ao_range[0] - 1e-12 or v.max() > self.ao_range[1] + 1e-12:
            raise SafetyError(f"DAQ: AO waveform outside {self.ao_range} V")
        self._wave = v

    def start(self) -> None:
        self._alive("start")
        b = self.bench
        with b._lock:
            b.advance()
            self._t0 = b.clock.now()
            self._read = 0
            self._taken: list[np.ndarray] = []  # blocks of rows: output V, A, crawler m, θ rad, spot m, fault 0/1
            self._n_taken = 0
            self._rows: list[tuple[float, ...]] = []  # single edges, packed into _taken in order
            self._mon: tuple[float, float] | None = None  # the monitors' filtered state (monitor_bandwidth)
            if self._wave is not None:
                b.daq_play(self._t0, self.rate, self._wave)
            b.sampler = self

    # ---- the device's clock: the bench takes a sample at each edge as it integrates ----
    def next_edge(self) -> float | None:
        return None if self._t0 is None else self._t0 + (self._read + self._n_taken) / self.rate

    def edges_until(self, stop: float) -> np.ndarray:
        """The times of the clock edges not yet taken, up to ``stop`` (inclusive)."""
        k0 = self._read + self._n_taken
        last = int(math.floor((stop - self._t0) * self.rate + 1e-9))
        return self._t0 + np.arange(k0, max(k0, last + 1)) / self.rate

    def take(self, b) -> None:
        """The state at the next clock edge (a row; :meth:`take_held` takes many at once)."""
        f, t = b.s.faults, self.next_edge()
        bad = f.active(f.laser_invalid, t) or f.active(f.laser_over_range, t)
        v, i = b.output, b.current
        bw = getattr(b.s, "monitor_bandwidth", None)
        if bw:  # the monitors' own first-order bandwidth, sampled at the clock edge
            a = 1.0 - math.exp(-2.0 * math.pi * bw / self.rate)
            self._mon = (v, i) if self._mon is None else (self._mon[0] + a * (v - self._mon[0]),
                                                          self._mon[1] + a * (i - self._mon[1]))
            v, i = self._mon
        where = (b.position, math.nan, math.nan) if b.crawler is not None else (math.nan, b.theta, b.laser_distance)
        self._rows.append((v, i, *where, 1.0 if bad else 0.0))
        self._n_taken += 1

    def _pack_rows(self) -> None:
        if self._rows:
            self._taken.append(np.array(self._rows).T)
            self._rows = []

    def take_held(self, b, times: np.ndarray, theta: np.ndarray) -> None:
        """The state at the edges ``times``, over which output, current and spot are held and the angle
        is ``theta``; the laser's geometry is solved per block (:meth:`_displacements`)."""
        self._pack_rows()
        f, n = b.s.faults, times.size
        bad = np.array([f.active(f.laser_invalid, t) or f.active(f.laser_over_range, t) for t in times]) \
            if f.laser_invalid or f.laser_over_range else np.zeros(n, bool)
        v, i = np.full(n, b.output), np.full(n, b.current)
        bw = getattr(b.s, "monitor_bandwidth", None)
        if bw:  # the monitors' own first-order bandwidth, sampled at the clock edges
            keep = math.exp(-2.0 * math.pi * bw / self.rate)
            m0 = (b.output, b.current) if self._mon is None else self._mon
            decay = keep ** np.arange(1, n + 1) if self._mon is not None else keep ** np.arange(n)
            v, i = b.output + (m0[0] - b.output) * decay, b.current + (m0[1] - b.current) * decay
            self._mon = (float(v[-1]), float(i[-1]))
        if b.crawler is not None:
            where = (np.full(n, b.position), np.full(n, math.nan), np.full(n, math.nan))
        else:
            where = (np.full(n, math.nan), np.asarray(theta, float), np.full(n, b.laser_distance))
        self._taken.append(np.vstack([v, i, *where, bad.astype(float)]))
        self._n_taken += n

    def _displacements(self, b, position, theta, x, bad) -> np.ndarray:
        """The true displacement at each edge (NaN: no target, or a fault), all edges in one call."""
        d = position.copy()
        bent = ~np.isnan(theta)
        if bent.any():
            d[bent] = b.bending.surface_heights(theta[bent], x[bent], b.s.laser_surface)
        return np.where(bad > 0, np.nan, d)

    def read_ai(self, n: int, timeout: float) -> np.ndarray:
        """n samples per channel at the sample clock; blocks (the clock moves on) until acquired."""
        if self._t0 is None:
            raise InstrumentError("DAQ: read before start")
        b, f = self.bench, self.bench.s.faults
        t_end = self._t0 + (self._read + n - 1) / self.rate  # the block's last clock edge
        wait = t_end - b.clock.now()
        if wait > timeout:
            raise InstrumentTimeout(f"DAQ: {n} samples need {wait:.3g} s > timeout {timeout:.3g} s")
        b.clock.sleep(max(wait, 0.0))
        self._alive("read")
        behind = b.clock.now() - (self._t0 + self._read / self.rate)
        if (f.daq_overflow_at is not None and b.clock.now() >= f.daq_overflow_at) or behind > self.buffer_seconds:
            raise InstrumentError("DAQ: the AI buffer overflowed: samples were lost before they were read "
                                  "(NI-DAQmx -200279)")
        with b._lock:
            b.advance(max(t_end, b.t))
            while self._n_taken < n:  # the last edge at exactly the bench's time
                self.take(b)
            self._pack_rows()
            taken = np.hstack(self._taken)
            got, rest = taken[:, :n], taken[:, n:]
            self._taken, self._n_taken = ([rest] if rest.shape[1] else []), rest.shape[1]
        vout, cur, position, theta, x, bad = got
        disp = self._displacements(b, position, theta, x, bad)
        spec, noise = b.s.amplifier, b.s.monitor_noise
        sig = {"voltage_monitor": vout / spec.voltage_monitor + (b.np_rng.normal(0.0, noise, n) if noise else 0.0),
               "current_monitor": cur / spec.current_monitor + (b.np_rng.normal(0.0, noise, n) if noise else 0.0)}
        reading = b.s.laser_offset + disp + (b.np_rng.normal(0.0, b.s.laser_noise, n) if b.s.laser_noise else 0.0)
        laser_v = (reading - self.laser_offset) / self.laser_scale
        sig["laser_analog"] = np.where(np.isnan(laser_v), self.ai_range[1], laser_v)  # the alarm sits at the rail
        lo, hi = self.ai_range
        lsb = (hi - lo) / 2 ** AI_BITS
        out = np.empty((len(self.ai), n))
        for j, name in enumerate(self.ai):
            out[j] = np.clip(lo + np.round((sig[name] - lo) / lsb) * lsb, lo, hi)
        self._read += n
        return out

    @property
    def acquired(self) -> int:
        """Samples per channel the device has acquired since the task started, now (NI's total count)."""
        if self._t0 is None:
            return self._read
        return max(self._read, int((self.bench.clock.now() - self._t0) * self.rate + 1e-9) + 1)

    def stop(self) -> None:
        self.bench.sampler = None
        self.bench.daq_stop()
        self._t0 = None
        self._wave = None  # a finite AO task has played: the next start plays only what is written anew

    def safe_state(self) -> list[str]:
        """Tasks stopped and the line at 0 V (a lost device cannot be told: its line holds)."""
        self._wave, self._t0 = None, None
        self.bench.sampler = None
        try:
            self._alive("safe state")
        except InstrumentLost as exc:
            return [str(exc)]
        if getattr(self, "has_ao", True):
            self.bench.daq_level(0.0)
        return []

    def close(self) -> None:
        pass
