"""A SCPI function-generator simulator (Keysight 33500B behaviour) on a TCP socket.

The unchanged driver reaches it through pyvisa-py as ``TCPIP::127.0.0.1::<port>::SOCKET``. It
models what matters for safety: the output-load setting (50 Ω by default; into the amplifier's
high-impedance input the real voltage is (R + 50)/R times the programmed one, twice at 50 Ω),
voltage limits (a level beyond them is clipped and queues "Settings conflict"; the load cannot be
changed while limits are on), burst and arbitrary-waveform playback, and the level the output
rests at afterwards. Like the instruments, ``APPLy`` switches the output on and a new function
plays at once on an open output.

From the manuals (see ``../shared/notes/manuals.md`` for the pages):
- ``*OPC?`` answers when a triggered burst is complete (33120A User's Guide p.168; PyMeasure's
  33500/33220A drivers poll it for a burst's end), and the instrument executes commands in order:
  every command after it, from any connection, waits until it answers (the worst case; whether a
  second connection is held is not documented).
- ``FUNC DC`` is refused in burst mode (33500 web help, BURSt subsystem).
- a high level set below the low one (or the reverse) moves the other by 1 mV and queues an error
  (33500 guide pp.216, 324).
- the instrument keeps its state across connections; ``*RST`` restores the defaults (50 Ω, limits
  off, output off, no sum, modulation or inverted polarity: the 33600A settings dump lists them as
  instrument state). How each changes the output is not in the pages found, so it is modelled
  simply, enough that the driver's reset must undo it: ``OUTP:POL INV`` inverts the waveform about
  its offset, ``SUM:STAT ON`` adds ``SUM:AMPL`` percent of the amplitude at ``SUM:INT:FREQ``,
  ``AM:STAT ON`` modulates the amplitude fully at ``AM:INT:FREQ``; FM and PM are state only.
It leaves out: the output's own rise time and filters, sweeps, and every function but DC, SIN and
ARB; each dialect's own syntax (it parses every one, but for Rigol's ``BURS:IDLE``, which only a
Rigol identity accepts: another model queues "Undefined header").
"""

from __future__ import annotations

import math
import os
import threading
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .faults import Faults
from .scpi_server import ScpiServer

INF_LOAD = 9.9e37
LONG = {"SOURCE": "SOUR", "OUTPUT": "OUTP", "FUNCTION": "FUNC", "FREQUENCY": "FREQ", "VOLTAGE": "VOLT",
        "OFFSET": "OFFS", "LIMIT": "LIM", "BURST": "BURS", "STATE": "STAT", "NCYCLES": "NCYC",
        "TRIGGER": "TRIG", "SYSTEM": "SYST", "ERROR": "ERR", "APPLY": "APPL", "VOLATILE": "VOL",
        "CLEAR": "CLE", "SRATE": "SRAT", "FILTER": "FILT", "HIGH": "HIGH", "LOW": "LOW", "MODE": "MODE",
        "UNIT": "UNIT", "LOAD": "LOAD", "DATA": "DATA", "ARBITRARY": "ARB", "PHASE": "PHAS",
        "POLARITY": "POL", "AMPLITUDE": "AMPL", "INTERNAL": "INT"}
MODULATIONS = ("SUM", "AM", "FM", "PM")


@dataclass
class Channel:
    func: str = "SIN"
    freq: float = 1000.0
    ampl: float = 0.1  # Vpp as programmed for the load setting
    offset: float = 0.0
    output: bool = False
    load: float = 50.0
    lim_on: bool = False
    lim_high: float = 5.0
    lim_low: float = -5.0
    burst: bool = False
    ncycles: int = 1
    phase: float = 0.0  # degrees, the burst's start phase
    idle: str | None = None  # Rigol BURS:IDLE (FPT, TOP, CENTER, BOTTOM); None: the start phase (FPT)
    trig_source: str = "IMM"
    arb_name: str | None = None
    srate: float = 40e3
    triggered_at: float | None = None
    off_at: float | None = None  # (fault generator_late_off) when a deferred OUTP OFF takes effect
    changed_at: float = 0.0
    inverted: bool = False  # OUTP:POL INV
    modulation: dict[str, bool] = field(default_factory=lambda: dict.fromkeys(MODULATIONS, False))
    sum_ampl: float = 10.0  # percent of the amplitude
    mod_freq: float = 100.0  # Hz, the internal sum/AM source
    arbs: dict[str, np.ndarray] = field(default_factory=dict)
    changes: dict[str, np.ndarray] = field(default_factory=dict)  # per arb: indices where its value changes

    def burst_end(self) -> float | None:
        """When the triggered burst in progress ends (None: none plays)."""
        if not self.burst or self.triggered_at is None:
            return None
        if self.func == "SIN":
            return self.triggered_at + self.ncycles / self.freq
        if self.func == "ARB" and self.arb_name in self.arbs:
            return self.triggered_at + self.arbs[self.arb_name].size * self.ncycles / self.srate
        return None

    @property
    def factor(self) -> float:
        """Real open-circuit volts per programmed volt (2 at the 50 Ω setting)."""
        return 1.0 if self.load >= 1e37 else (self.load + 50.0) / self.load


class GeneratorSimulator(ScpiServer):
    """Serve SCPI on 127.0.0.1; ``address`` is the VISA resource string for pyvisa-py."""

    def __init__(self, clock: Callable[[], float] | None = None, idn: str | None = None,
                 faults: Faults | None = None):
        self.clock = clock or time.monotonic
        self.idn = idn or f"Agilent Technologies,33522B,SIM{os.getpid()}-{id(self) % 10_000},4.00"  # one serial a unit
        self.faults = faults or Faults()
        self.ch = {1: Channel(), 2: Channel()}
        self.errors: list[str] = []
        self.log: list[str] = []
        self._lock = threading.Lock()
        self._visa_error_done = False
        self._dropped = False
        self.before_change: Callable[[], None] | None = None  # the bench integrates up to now first
        self._parser = threading.Lock()  # one command at a time, whichever connection sent it
        self._closing = threading.Event()
        super().__init__("scpi-sim")

    def close(self) -> None:
        self._closing.set()
        super().close()

    def should_drop(self) -> bool:
        f = self.faults
        if f.generator_disconnect_at is not None and not self._dropped and self.clock() >= f.generator_disconnect_at:
            self._dropped = True  # one drop, like a network glitch: a new connection works
            return True
        return False

    # ---- physics: what the amplifier input sees ----
    def output_voltage(self, t: float, channel: int = 1) -> float:
        """The real voltage at the output connector into a high-impedance load at time t."""
        with self._lock:
            c = self.ch[channel]
            on = c.output or (c.off_at is not None and t < c.off_at)
            return self._shaped(c, t, self._level(c, t)) * c.factor if on else 0.0

    @staticmethod
    def _shaped(c: Channel, t: float, v: float) -> float:
        """The level after polarity, sum and amplitude modulation (all off after ``*RST``)."""
        if c.func == "DC":
            return v
        if c.modulation["AM"]:
            v = c.offset + (v - c.offset) * 0.5 * (1 + math.sin(2 * math.pi * c.mod_freq * t))
        if c.modulation["SUM"]:
            v += c.sum_ampl / 100 * 0.5 * c.ampl * math.sin(2 * math.pi * c.mod_freq * t)
        return 2 * c.offset - v if c.inverted else v

    def constant_until(self, t: float, channel: int = 1) -> float:
        """The time up to which the output keeps its value at ``t`` (until the next command): an
        arbitrary waveform is a staircase of points (``FUNC:ARB:FILT STEP``), so the physics can step
        from one change to the next instead of integrating a flat stretch."""
        with self._lock:
            c = self.ch[channel]
            if not c.output or c.func == "DC":
                return math.inf
            if any(c.modulation.values()):
                return t
            if c.func != "ARB" or c.arb_name not in c.arbs:
                return t
            wave = c.arbs[c.arb_name]
            if not c.burst:
                return t
            if c.triggered_at is None or t < c.triggered_at:
                return math.inf if c.triggered_at is None else c.triggered_at
            k = int((t - c.triggered_at) * c.srate)
            total = wave.size * c.ncycles
            if k >= total:
                return math.inf
            changes = c.changes[c.arb_name]
            within = k % wave.size
            i = int(np.searchsorted(changes, within, side="right"))
            nxt = int(changes[i]) if i < changes.size else wave.size
            return c.triggered_at + min(k - within + nxt, total) / c.srate

    def _level(self, c: Channel, t: float) -> float:
        if c.func == "DC":
            return c.offset
        if c.func == "SIN":
            ph = math.radians(c.phase) if c.burst else 0.0

            def sine(tau: float) -> float:
                return c.offset + 0.5 * c.ampl * math.sin(2 * math.pi * c.freq * tau + ph)
            if not c.burst:
                return sine(t - c.changed_at)
            if c.triggered_at is None or t < c.triggered_at:
                return self._idle(c, sine(0.0))
            tau = t - c.triggered_at
            return sine(tau) if tau < c.ncycles / c.freq else self._idle(c, sine(0.0))
        if c.func == "ARB" and c.arb_name in c.arbs:
            wave = c.arbs[c.arb_name]
            scale = lambda x: c.offset + 0.5 * c.ampl * x  # noqa: E731
            if c.burst:
                if c.triggered_at is None or t < c.triggered_at:
                    return scale(wave[0])
                k = int((t - c.triggered_at) * c.srate)
                return scale(wave[k]) if k < wave.size * c.ncycles else scale(wave[0])
            k = int((t - c.changed_at) * c.srate) % wave.size
            return scale(wave[k])
        return c.offset

    def _idle(self, c: Channel, first_point: float) -> float:
        """Where a triggered burst rests before its trigger and after it: ``BURS:IDLE`` on a Rigol
        (DG2000/DG800 Programming Guides), the start phase otherwise (or the offset, as the fault)."""
        idle = "CENTER" if self.faults.generator_idle_at_offset and c.idle is None else c.idle
        if idle == "TOP":
            return c.offset + 0.5 * c.ampl
        if idle == "BOTTOM":
            return c.offset - 0.5 * c.ampl
        if idle == "CENTER":
            return c.offset
        return first_point

    # ---- SCPI ----
    def handle(self, line: str) -> list[str]:
        """Execute one line (commands separated by ';'); return the replies to its queries."""
        out = []
        if self.faults.visa_error_at is not None and not self._visa_error_done and self.clock() >= self.faults.visa_error_at:
            self._visa_error_done = True
            self.errors.append('-350,"Queue overflow"')
        with self._parser:
            for cmd in filter(None, (c.strip() for c in line.split(";"))):
                if self.before_change is not None and not cmd.split(" ")[0].endswith("?"):
                    self.before_change()  # the physics so far ran on the old settings
                if cmd.upper().startswith("*OPC?"):
                    self._wait_for_bursts()
                with self._lock:
                    self.log.append(cmd)
                    try:
                        r = self._execute(cmd)
                    except (ValueError, IndexError, KeyError):
                        self.errors.append(f'-100,"Command error; {cmd[:40]}"')
                        r = None
                if r is not None:
                    out.append(r)
        return out

    def _wait_for_bursts(self) -> None:
        """``*OPC?`` answers once every triggered burst has ended; the parser (every connection) waits."""
        while not self._closing.is_set():
            with self._lock:
                ends = [e for c in self.ch.values() if (e := c.burst_end()) is not None and e > self.clock()]
            if not ends:
                return
            time.sleep(0.002)

    @staticmethod
    def _normalise(header: str) -> tuple[str, int]:
        """Long forms to short, channel digits out: 'SOURce2:VOLTage:OFFSet' -> ('SOUR:VOLT:OFFS', 2)."""
        channel = 1
        nodes = []
        for node in header.lstrip(":").upper().split(":"):
            base = node.rstrip("0123456789")
            if base != node and base in ("SOUR", "SOURCE", "OUTP", "OUTPUT", "TRIG", "TRIGGER"):
                channel = int(node[len(base):])
            nodes.append(LONG.get(base, base))
        return ":".join(nodes), channel

    def _execute(self, cmd: str) -> str | None:
        header, _, arg = cmd.partition(" ")
        query = header.endswith("?")
        path, n = self._normalise(header.rstrip("?"))
        if path.startswith("SOUR:"):
            path = path[5:]
        c = self.ch[n]
        now = self.clock()
        arg = arg.strip()
        if path == "*IDN":
            return self.idn
        if path == "*OPC":
            return "1"
        if path == "*RST":
            self.ch = {1: Channel(changed_at=now), 2: Channel(changed_at=now)}
            return None
        if path == "*CLS":
            self.errors.clear()
            return None
        if path == "SYST:ERR":
            return self.errors.pop(0) if self.errors else '+0,"No error"'
        if path == "*TRG":
            for ch in self.ch.values():
                if ch.burst and ch.trig_source == "BUS":
                    ch.triggered_at = now
            return None
        if path == "OUTP":
            if query:
                return "1" if c.output else "0"
            on = arg.upper() in ("ON", "1")
            end = c.burst_end()
            c.off_at = end if (not on and c.output and self.faults.generator_late_off and end is not None
                               and end > now) else None
            c.output = on
            return None
        if path == "OUTP:POL":
            if query:
                return "INV" if c.inverted else "NORM"
            c.inverted = arg.upper().startswith("INV")
            return None
        head = path.split(":")[0]
        if head in MODULATIONS and path.endswith(":STAT"):
            if query:
                return "1" if c.modulation[head] else "0"
            c.modulation[head] = arg.upper() in ("ON", "1")
            return None
        if path == "SUM:AMPL":
            c.sum_ampl = float(arg)
            return None
        if path in ("SUM:INT:FREQ", "AM:INT:FREQ"):
            c.mod_freq = float(arg)
            return None
        if path == "OUTP:LOAD":
            if query:
                return f"{c.load:+.1E}" if c.load >= 1e37 else f"{c.load:+.6E}"
            if c.lim_on:
                self.errors.append('-221,"Settings conflict; cannot change load with limits on"')
                return None
            c.load = INF_LOAD if arg.upper().startswith("INF") else float(arg)
            return None
        if path == "VOLT:LIM:STAT":
            if query:
                return "1" if c.lim_on else "0"
            c.lim_on = arg.upper() in ("ON", "1")
            return None
        if path in ("VOLT:LIM:HIGH", "VOLT:LIM:LOW"):
            attr = "lim_high" if path.endswith("HIGH") else "lim_low"
            if query:
                return f"{getattr(c, attr):+.6E}"
            setattr(c, attr, float(arg))
            return None
        if path == "FUNC":
            if query:
                return c.func
            func = {"SINUSOID": "SIN", "SIN": "SIN", "DC": "DC", "ARB": "ARB"}.get(arg.upper(), arg.upper())
            if func == "DC" and c.burst:
                self.errors.append('-221,"Settings conflict; DC is not allowed in burst mode"')
                return None
            c.func = func
            c.changed_at = now
            return None
        if path == "FREQ":
            if query:
                return f"{c.freq:+.9E}"
            c.freq = float(arg)
            return None
        if path == "VOLT":
            if query:
                return f"{c.ampl:+.6E}"
            self._set_levels(c, float(arg), c.offset)
            return None
        if path == "VOLT:OFFS":
            if query:
                return f"{c.offset:+.6E}"
            self._set_levels(c, c.ampl, float(arg))
            return None
        if path in ("VOLT:HIGH", "VOLT:LOW"):
            hi, lo = c.offset + c.ampl / 2, c.offset - c.ampl / 2
            if query:
                return f"{(hi if path.endswith('HIGH') else lo):+.6E}"
            hi, lo = (float(arg), lo) if path.endswith("HIGH") else (hi, float(arg))
            if hi < lo:  # the instrument moves the other level 1 mV past the new one, and says so
                hi, lo = (hi, hi - 1e-3) if path.endswith("HIGH") else (lo + 1e-3, lo)
                self.errors.append('-221,"Settings conflict; high level below low level"')
            self._set_levels(c, hi - lo, (hi + lo) / 2)
            return None
        if path == "VOLT:UNIT":
            return "VPP" if query else None
        if path.startswith("APPL:"):
            kind = path[5:]
            vals = [v.strip() for v in arg.split(",")] if arg else []
            c.func = {"SIN": "SIN", "DC": "DC"}[kind]
            c.burst, c.changed_at = False, now
            if kind == "SIN":
                c.freq = float(vals[0])
                self._set_levels(c, float(vals[1]), float(vals[2]) if len(vals) > 2 else 0.0)
            else:
                self._set_levels(c, c.ampl, float(vals[2]) if len(vals) > 2 else 0.0)
            c.trig_source = "IMM"
            c.output = True  # as on the instruments: APPLy also switches the output on
            return None
        if path == "BURS:STAT":
            c.burst = arg.upper() in ("ON", "1")
            c.triggered_at = None
            return None
        if path == "BURS:MODE":
            return None
        if path == "BURS:PHAS":
            c.phase = float(arg)
            return None
        if path == "BURS:IDLE" and "RIGOL" in self.idn.upper():  # Rigol's own command
            if arg.upper() not in ("FPT", "TOP", "CENTER", "BOTTOM"):
                self.errors.append('-224,"Illegal parameter value"')
                return None
            c.idle = arg.upper()
            return None
        if path == "BURS:NCYC":
            c.ncycles = int(float(arg))
            return None
        if path == "TRIG:SOUR":
            c.trig_source = arg.upper()[:3]
            return None
        if path == "DATA:VOL:CLE":
            c.arbs.clear()
            c.changes.clear()
            return None
        if path == "DATA:ARB":
            name, *vals = [v.strip() for v in arg.split(",")]
            wave = np.array([float(v) for v in vals])
            if not 8 <= wave.size <= 65536 or np.any(np.abs(wave) > 1.0):
                self.errors.append('-222,"Data out of range"')
                return None
            c.arbs[name.upper()] = wave
            c.changes[name.upper()] = np.flatnonzero(np.diff(wave) != 0) + 1  # the points where the value changes
            return None
        if path == "FUNC:ARB":
            if arg.upper() not in c.arbs:
                self.errors.append('-224,"Illegal parameter value; no such arb"')
                return None
            c.arb_name = arg.upper()
            return None
        if path == "FUNC:ARB:SRAT":
            c.srate = float(arg)
            return None
        if path == "FUNC:ARB:FILT":
            return None
        self.errors.append(f'-113,"Undefined header; {cmd[:40]}"')
        return None

    def _set_levels(self, c: Channel, ampl: float, offset: float) -> None:
        """Set amplitude and offset, clipped to the limits when they are on (queues an error)."""
        if c.func == "DC":  # only the offset reaches the output
            if c.lim_on and not c.lim_low - 1e-12 <= offset <= c.lim_high + 1e-12:
                self.errors.append('-221,"Settings conflict; level clipped to limits"')
                offset = min(max(offset, c.lim_low), c.lim_high)
            c.ampl, c.offset = ampl, offset
            return
        hi, lo = offset + ampl / 2, offset - ampl / 2
        if c.lim_on and (hi > c.lim_high + 1e-12 or lo < c.lim_low - 1e-12):
            self.errors.append('-221,"Settings conflict; level clipped to limits"')
            hi, lo = min(hi, c.lim_high), max(lo, c.lim_low)
            lo = min(lo, hi)
        c.ampl, c.offset = hi - lo, (hi + lo) / 2
