"""SCPI function generator driving the amplifier input (Keysight 33500B first).

Talks to a pyvisa resource it is given (``write``, ``query``, ``timeout``), so it runs on a real
instrument (VXI-11 or the 5025 socket) and on the simulator alike.

Safety, before any level: output off, ``*RST`` (a previous user's sum, modulation or inverted
polarity would change the real output behind the levels' back: each dialect reads them back off),
voltage limits off, output load set to high impedance and read back (the 50 Ω default doubles the
real voltage into the Trek's input; at 1000 V/V, "5 V" becomes 10 kV), DC at 0 V, limits set to
the bench's source range and switched on, error queue drained. Every
level the driver sends is also checked in software against that range. :meth:`safe_state` works
from any state and never raises.

Dialects (syntax from the Keysight 33500 guide as used by PyMeasure and QCoDeS; the 33210A/33220A
and Rigol DG1000Z entries are from their programming guides and unconfirmed on hardware):
- 33500B: two channels (``SOUR1:``, ``OUTP1``), ``VOLT:LIM``, arbitrary waveforms ``DATA:ARB``.
- 33210A/33220A: one channel (no channel suffix), no voltage limits (software clamp only), arbitrary
  waveforms through ``DATA VOLATILE``/``FUNC:USER`` (not implemented here: use DC steps or a DAQ).
- Rigol DG1000Z: ``:OUTP1:LOAD INF`` (reads back 9.9E37); no limits command used.

Levels as finite pieces (:meth:`FunctionGenerator.hold_piece`, used where the bench sets
``source.max_unattended``) rest on two behaviours no guide found here states for a triggered burst
of an arbitrary waveform, so a commissioning check must confirm them on the unit: that ``VOLT:HIGH``
changes the waveform while it plays, and that the output rests at the waveform's first point (0 V)
before the trigger and after the burst. The re-arm never relies on what a trigger inside a burst does.

No ``APPLy``: on these instruments it also switches the output on (and the trigger to immediate),
so a sine set with it would play continuously, starting at mid-level, before a burst is armed.
Levels use ``FUNC DC`` + ``VOLT:OFFS``; waveforms are configured with the output off and switched
on only once armed, resting at their start level.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np

from .errors import DeviceError, GarbledReply, InstrumentError, InstrumentTimeout, SafetyError
from .visa import visa_call

RESYNC_TIMEOUT_MS = 50  # after a timeout, a late reply still in flight is read and dropped within this

PIECE_POINTS = 4000  # points of a level's piece (its arbitrary waveform)
PIECE_EDGE = 0.02  # s a piece takes to rise from 0 V to its level, and to fall back


@functools.lru_cache(maxsize=8)
def piece_shape(seconds: float) -> np.ndarray:
    """A piece's waveform over its level: 0, a linear rise over PIECE_EDGE, 1, the fall, 0 (steps of
    ``seconds / PIECE_POINTS``). The edges keep a film's charging current far below the step's."""
    r = int(min(PIECE_POINTS // 8, max(1, round(PIECE_EDGE / (seconds / PIECE_POINTS)))))
    w = np.ones(PIECE_POINTS)
    w[1:r + 1] = np.arange(1, r + 1) / r
    w[-r - 1:-1] = np.arange(r, 0, -1) / r
    w[0] = w[-1] = 0.0
    return w


def piece_fraction(tau: float, seconds: float) -> float:
    """The fraction of its level a piece commands ``tau`` seconds after its trigger (0 once it ended)."""
    k = int(tau * PIECE_POINTS / seconds)
    return float(piece_shape(seconds)[k]) if 0 <= k < PIECE_POINTS else 0.0


@dataclass(frozen=True)
class Dialect:
    name: str
    channels: int
    limits: bool
    arb: bool
    colon: str = ""  # Rigol prefers a leading ':'
    # queries (``{s}``: source prefix, ``{o}``: output) whose answer must start with the given text after
    # ``*RST``: a previous user's modulation, sum or inverted polarity would change the real output
    # while every level the driver reads back looks right
    reset_checks: tuple[tuple[str, str], ...] = ()
    # the dialect can say where a triggered burst rests (Rigol BURSt:IDLE, DG2000/DG800 Programming
    # Guides; the DG1000Z's own default is not documented in the pages found): set to the burst's low
    # or high end, so the output waits for the trigger at 0 V, whatever the model's default
    burst_idle: bool = False

    def src(self, ch: int) -> str:
        return f"{self.colon}SOUR{ch}:" if self.channels > 1 else f"{self.colon}SOUR:"

    def outp(self, ch: int) -> str:
        return f"{self.colon}OUTP{ch}" if self.channels > 1 else f"{self.colon}OUTP"


DIALECTS = {
    "33500": Dialect("Keysight 33500B", 2, limits=True, arb=True,
                     reset_checks=(("{o}:POL?", "NORM"), ("{s}SUM:STAT?", "0"), ("{s}AM:STAT?", "0"),
                                   ("{s}FM:STAT?", "0"), ("{s}PM:STAT?", "0"))),
    "33210": Dialect("Keysight 33210A/33220A", 1, limits=False, arb=False, reset_checks=(("{o}:POL?", "NORM"),)),
    "DG1000Z": Dialect("Rigol DG1000Z", 2, limits=False, arb=False, colon=":",
                       reset_checks=(("{o}:POL?", "NORM"),), burst_idle=True),
}


def detect_dialect(idn: str) -> Dialect:
    """The dialect a model speaks. The 33120A (no OUTPut ON/OFF, `BM:` bursts) and the DG1022 without
    a Z (another command set) are refused: their output could not be switched off as this driver does."""
    model = idn.split(",")[1].strip().upper() if idn.count(",") >= 1 else ""
    if model.startswith(("335", "336")):
        return DIALECTS["33500"]
    if model.startswith(("3321", "3322")):
        return DIALECTS["33210"]
    if model.startswith("DG10") and model.endswith("Z"):
        return DIALECTS["DG1000Z"]
    raise InstrumentError(f"function generator {idn!r}: no known SCPI dialect (33500B, 33210A/33220A, DG1000Z)")


class FunctionGenerator:
    """One channel of a SCPI function generator, on a given pyvisa resource."""

    def __init__(self, resource, channel: int = 1, dialect: Dialect | None = None):
        self.res = resource
        self._stale = False
        self.channel = channel
        self.idn = self.query("*IDN?")
        self.dialect = dialect or detect_dialect(self.idn)
        if not 1 <= channel <= self.dialect.channels:
            raise InstrumentError(f"{self.dialect.name} has no channel {channel}")
        self.v_low: float | None = None
        self.v_high: float | None = None
        self._function = "?"
        self.output_is_on: bool | None = None  # unknown until we set it

    # ---- transport ----
    def _call(self, fn, cmd: str):
        if self._stale:
            self._resync()
        try:
            return visa_call("generator", fn, cmd)
        except InstrumentTimeout:
            self._stale = True  # its reply may still come, and would answer the next query
            raise

    def _resync(self) -> None:
        """Discard a late reply to a query that timed out, so it cannot answer the next one."""
        self._stale = False
        was = self.res.timeout
        try:
            self.res.timeout = RESYNC_TIMEOUT_MS
            for _ in range(64):
                self.res.read()
        except Exception:  # noqa: BLE001 - nothing (more) to read is the expected way out
            pass
        finally:
            self.res.timeout = was

    def write(self, cmd: str) -> None:
        self._call(self.res.write, cmd)

    def query(self, cmd: str) -> str:
        return str(self._call(self.res.query, cmd)).strip()

    def query_float(self, cmd: str) -> float:
        text = self.query(cmd)
        try:
            return float(text)
        except ValueError:
            raise GarbledReply(f"generator: {cmd!r} answered {text!r}, not a number") from None

    def errors(self, limit: int = 32) -> list[str]:
        """Drain the error queue (bounded: a broken instrument cannot hang us)."""
        out = []
        for _ in range(limit):
            e = self.query(f"{self.dialect.colon}SYST:ERR?")
            if e.startswith(("+0", "0,", "0")) and "no error" in e.lower():
                return out
            out.append(e)
        return out

    def check_errors(self, context: str) -> None:
        errs = self.errors()
        if errs:
            raise DeviceError(f"generator after {context}: {'; '.join(errs)}", errs[0].split(",")[0])

    # ---- configuration ----
    def prepare(self, v_low: float, v_high: float) -> None:
        """Output off, high-impedance load verified, limits [v_low, v_high] on. Required before levels."""
        if not (math.isfinite(v_low) and math.isfinite(v_high) and v_low <= 0.0 <= v_high):
            raise SafetyError(f"source range [{v_low}, {v_high}] V must be finite and contain 0 V")
        d, ch = self.dialect, self.channel
        self.v_low = self.v_high = None
        self.write(f"{d.outp(ch)} OFF")
        self.write("*RST")  # a previous user's settings (sum, modulation, polarity, ...) gone; output off
        self.write("*CLS")
        self._check_reset()
        if d.limits:
            self.write(f"{d.src(ch)}VOLT:LIM:STAT OFF")
        self.write(f"{d.outp(ch)}:LOAD INF")
        load = self.query_float(f"{d.outp(ch)}:LOAD?")
        if load < 1e37:
            raise SafetyError(f"generator output load reads back {load:g} Ω, not high impedance: at that setting "
                              "the real voltage into the amplifier would be (R+50)/R times the programmed one; "
                              "refusing to arm")
        self.write(f"{d.src(ch)}BURS:STAT OFF")  # burst mode would refuse FUNC DC
        self.write(f"{d.src(ch)}FUNC DC")  # at 0 V before the limits: the power-on sine straddles 0 V
        self.write(f"{d.src(ch)}VOLT:OFFS 0")
        if d.limits:
            self.write(f"{d.src(ch)}VOLT:LIM:HIGH {v_high:.17g}")
            self.write(f"{d.src(ch)}VOLT:LIM:LOW {v_low:.17g}")
            self.write(f"{d.src(ch)}VOLT:LIM:STAT ON")
        self.check_errors("prepare")
        self.v_low, self.v_high = v_low, v_high
        self._function = "DC"
        self.output_is_on = False

    def _check_reset(self) -> None:
        """After ``*RST``: every setting that would change the output behind the levels' back is off."""
        s, o = self.dialect.src(self.channel), self.dialect.outp(self.channel)
        for q, want in self.dialect.reset_checks:
            cmd = q.format(s=s, o=o)
            got = self.query(cmd)
            if not got.upper().startswith(want):
                raise SafetyError(f"generator: {cmd} answers {got!r} after *RST, not {want!r}: the output would "
                                  "not be the programmed waveform; refusing to arm")

    def _check_level(self, *volts: float) -> None:
        if self.v_low is None or self.v_high is None:
            raise SafetyError("generator: prepare() (high-impedance load verified, limits set) must come first")
        for v in volts:
            if not math.isfinite(v) or v < self.v_low - 1e-12 or v > self.v_high + 1e-12:
                raise SafetyError(f"generator: {v!r} V is outside the source range [{self.v_low}, {self.v_high}] V")

    def set_dc(self, volts: float) -> None:
        """A DC level set from software: it stays on if the host dies (prefer :meth:`upload_arb`)."""
        self._check_level(volts)
        s = self.dialect.src(self.channel)
        if self._function != "DC":
            # leaving a burst on an open output would play the waveform continuously: output off first
            self.output(False)
            self.write(f"{s}BURS:STAT OFF")
            self.write(f"{s}FUNC DC")
            self._function = "DC"
        self.write(f"{s}VOLT:OFFS {volts:.17g}")
        self.check_errors("DC level")

    def sine(self, freq: float, v_low: float, v_high: float) -> None:
        """A sine between v_low and v_high (e.g. 0-6 V for a 0-6 kV drive), set up with the output
        off; it plays continuously once the output is on, unless :meth:`burst` arms a burst first."""
        self._check_level(v_low, v_high)
        if not (math.isfinite(freq) and freq > 0):
            raise SafetyError(f"generator: frequency {freq!r} Hz must be finite and > 0")
        s = self.dialect.src(self.channel)
        self.output(False)
        self.write(f"{s}FUNC SIN")
        self._function = "SIN"
        self.write(f"{s}FREQ {freq:.9g}")
        self._set_low_high(v_low, v_high)
        self.check_errors("sine")

    def _set_low_high(self, v_low: float, v_high: float) -> None:
        """From a level at 0 V, move the edge away from 0 V last: a positive range sets LOW first (HIGH
        first would pass below a 0 V lower limit), a negative (inverting) range sets HIGH first."""
        s = self.dialect.src(self.channel)
        order = [("LOW", v_low), ("HIGH", v_high)] if self.v_low is None or self.v_low >= 0 or self.v_high > 0 else \
            [("HIGH", v_high), ("LOW", v_low)]
        for edge, v in order:
            self.write(f"{s}VOLT:{edge} {v:.17g}")

    def burst(self, ncycles: int, phase_deg: float = 0.0) -> None:
        """Arm a bus-triggered burst of ncycles of the present waveform; it rests at its start level
        (phase -90° makes a sine start and rest at its low level)."""
        if not 1 <= int(ncycles) <= 100_000_000:
            raise SafetyError(f"generator: burst count {ncycles!r} out of range")
        s = self.dialect.src(self.channel)
        self.write(f"{s}BURS:MODE TRIG")
        self.write(f"{s}BURS:NCYC {int(ncycles)}")
        self.write(f"{s}BURS:PHAS {phase_deg:.6g}")
        if self.dialect.burst_idle:  # -90°: a sine that starts at its low level rests there (+90°: its high)
            self.write(f"{s}BURS:IDLE {'BOTTOM' if phase_deg < 0 else 'TOP' if phase_deg > 0 else 'FPT'}")
        self.write(f"{self.dialect.colon}TRIG{self.channel if self.dialect.channels > 1 else ''}:SOUR BUS")
        self.write(f"{s}BURS:STAT ON")
        self.check_errors("burst")  # also waits until the burst is armed

    def upload_arb(self, name: str, volts: np.ndarray, sample_rate: float) -> None:
        """Load a waveform (in source volts) that starts and ends at 0 V, played as one burst.

        A hardware-timed waveform ending at 0 V leaves the amplifier at 0 V even if the host dies.
        """
        if not self.dialect.arb:
            raise InstrumentError(f"{self.dialect.name}: arbitrary waveforms not supported by this driver")
        v = np.asarray(volts, dtype=float)
        if not 8 <= v.size <= 65536:
            raise SafetyError(f"generator: an arbitrary waveform needs 8-65536 points, got {v.size}")
        if abs(v[0]) > 1e-9 or abs(v[-1]) > 1e-9:
            raise SafetyError("generator: the waveform must start and end at 0 V")
        self._check_level(float(v.min()), float(v.max()))
        hi, lo = float(v.max()), float(v.min())  # 0 V is inside: the waveform starts and ends there
        if hi - lo < 1e-3:  # a flat waveform: give the amplitude a floor on the side the source range allows
            hi, lo = (lo + 1e-3, lo) if lo + 1e-3 <= self.v_high + 1e-12 else (hi, hi - 1e-3)
        norm = (2 * v - (hi + lo)) / (hi - lo)
        s = self.dialect.src(self.channel)
        self.output(False)  # a new function plays at once on an open output
        self.write(f"{s}DATA:VOL:CLE")
        self.write(f"{s}DATA:ARB {name}," + ",".join(f"{x:.6f}" for x in norm))
        self.write(f"{s}FUNC ARB")
        self._function = "ARB"
        self.write(f"{s}FUNC:ARB {name}")
        self.write(f"{s}FUNC:ARB:SRAT {sample_rate:.9g}")
        self.write(f"{s}FUNC:ARB:FILT STEP")
        self._set_low_high(lo, hi)
        self.burst(1)
        self.check_errors("upload_arb")

    def hold_piece(self, volts: float, seconds: float) -> None:
        """Load a level as a finite piece: an arbitrary waveform that rises from 0 V to ``volts`` over
        :data:`PIECE_EDGE`, holds it and falls back to 0 V by ``seconds``, armed as one bus-triggered
        burst (the output off; :meth:`retrigger` plays it). Nobody triggering it again, it ends at
        0 V by itself: a dead host costs one piece."""
        if not seconds > 0:
            raise SafetyError(f"generator: a piece of {seconds!r} s")
        self.upload_arb("PIECE", float(volts) * piece_shape(seconds), PIECE_POINTS / seconds)

    def set_piece_level(self, volts: float) -> None:
        """Move a loaded piece's level (its 0 V ends stay): the high (or, inverting, low) edge alone."""
        self._check_level(volts)
        if self._function != "ARB":
            raise SafetyError("generator: no piece is loaded")
        s = self.dialect.src(self.channel)
        self.write(f"{s}VOLT:{'HIGH' if volts >= 0 else 'LOW'} {volts:.17g}")

    def trigger(self) -> None:
        """Play the armed burst (again, for a piece that has ended). Synchronised by the error query,
        which returns once the trigger has executed; never by ``*OPC?``, which waits for the whole
        burst (33120A guide; PyMeasure's 33500 driver polls it for the burst's end), and would hold
        every later command, the safe state's among them, until the burst ends."""
        self.write("*TRG")
        self.check_errors("trigger")

    retrigger = trigger

    def output(self, on: bool) -> None:
        """Switch the output relay. Turning it on is refused until prepare() has verified the load."""
        if on and self.v_low is None:
            raise SafetyError("generator: prepare() must come before the output is switched on")
        self.write(f"{self.dialect.outp(self.channel)} {'ON' if on else 'OFF'}")
        self.check_errors(f"output {'on' if on else 'off'}")
        self.output_is_on = on

    def safe_state(self) -> list[str]:
        """Output off and 0 V, from any state; never raises. Returns what could not be done."""
        failed = []
        s, o = self.dialect.src(self.channel), self.dialect.outp(self.channel)
        self._function = "DC"
        self.output_is_on = False
        for cmd in (f"{o} OFF", f"{s}BURS:STAT OFF", f"{s}FUNC DC", f"{s}VOLT:OFFS 0", f"{o} OFF",
                    f"{self.dialect.colon}SYST:ERR?"):  # the query: the commands have executed (not *OPC?)
            try:
                if cmd.endswith("?"):
                    self.query(cmd)
                else:
                    self.write(cmd)
            except Exception as exc:  # noqa: BLE001 - the safe state must try every step
                failed.append(f"{cmd}: {exc}")
        return failed
