"""Protocol files (TOML, SI units): parsing with every problem reported at once, by key.

A protocol file has ``[protocol]`` (``kind``, ``name``) and one body table: ``[ramp]`` for
``bending_ramp``, ``[drive]`` for ``sinusoid``, ``[hold]`` for ``step_hold``; optional ``[stop]``
and, for the ramp, ``[[laser_positions]]``. Nothing here knows the bench; lab.preflight checks
a parsed protocol against one.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Any

from analysis.errors import InputError

from .model import BendingRamp, LaserMove, Protocol, SinusoidDrive, StepHold, StopCriteria

MAX_SAMPLES = 50_000_000  # one run; beyond this a file is hostile or a typo
MAX_DURATION = 7 * 24 * 3600.0  # s


class ProtocolError(InputError):
    """A malformed protocol; ``problems`` lists every one found."""

    def __init__(self, source: str, problems: list[str]):
        self.problems = problems
        super().__init__(f"{source}: {len(problems)} problem(s):\n  " + "\n  ".join(problems))


class _Reader:
    def __init__(self, problems: list[str]):
        self.problems = problems

    def table(self, doc: dict, key: str, required: bool = True) -> dict:
        v = doc.get(key)
        if v is None:
            if required:
                self.problems.append(f"[{key}]: missing table")
            return {}
        if not isinstance(v, dict):
            self.problems.append(f"[{key}]: must be a table")
            return {}
        return v

    def unknown(self, table: dict, where: str, known: set[str]) -> None:
        for k in table:
            if k not in known:
                self.problems.append(f"{where}.{k}: unknown key (known: {', '.join(sorted(known))})")

    def num(self, table: dict, where: str, key: str, *, default: Any = ..., lo: float | None = None,
            hi: float | None = None, lo_open: bool = False, integer: bool = False) -> Any:
        full = f"{where}.{key}"
        if key not in table:
            if default is ...:
                self.problems.append(f"{full}: missing")
                return math.nan
            return default
        v = table[key]
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            self.problems.append(f"{full}: expected a number, got {v!r}")
            return math.nan
        if not math.isfinite(v):
            self.problems.append(f"{full}: must be finite, got {v!r}")
            return math.nan
        if integer and v != int(v):
            self.problems.append(f"{full}: must be a whole number, got {v!r}")
            return math.nan
        if lo is not None and (v <= lo if lo_open else v < lo):
            self.problems.append(f"{full}: must be {'>' if lo_open else '>='} {lo:g}, got {v!r}")
        if hi is not None and v > hi:
            self.problems.append(f"{full}: must be <= {hi:g}, got {v!r}")
        return int(v) if integer else float(v)

    def text(self, table: dict, where: str, key: str, choices: tuple[str, ...] | None = None,
             default: str | None = None) -> str:
        v = table.get(key, default)
        if not isinstance(v, str) or not v.strip():
            self.problems.append(f"{where}.{key}: expected a string" + (f" (one of {', '.join(choices)})" if choices else ""))
            return ""
        if choices and v not in choices:
            self.problems.append(f"{where}.{key}: {v!r} is not one of {', '.join(choices)}")
        return v

    def flag(self, table: dict, where: str, key: str, default: bool) -> bool:
        v = table.get(key, default)
        if not isinstance(v, bool):
            self.problems.append(f"{where}.{key}: expected true or false, got {v!r}")
            return default
        return v

    def num_list(self, table: dict, where: str, key: str, lo: float, lo_open: bool = True,
                 max_len: int = 1000) -> tuple[float, ...]:
        v = table.get(key)
        if not isinstance(v, list) or not v:
            self.problems.append(f"{where}.{key}: expected a non-empty list of numbers")
            return ()
        if len(v) > max_len:
            self.problems.append(f"{where}.{key}: at most {max_len} entries, got {len(v)}")
            return ()
        out = []
        for i, x in enumerate(v):
            out.append(self.num({str(i): x}, f"{where}.{key}", str(i), lo=lo, lo_open=lo_open))
        return tuple(out)


def _stop(r: _Reader, doc: dict) -> StopCriteria:
    t = r.table(doc, "stop", required=False)
    r.unknown(t, "stop", {"on_breakdown", "current_trip", "laser_invalid_streak", "monitor_tolerance", "settle_time",
                          "laser_link_streak", "min_valid_fraction", "prompt_timeout"})
    d = StopCriteria()
    return StopCriteria(
        on_breakdown=r.flag(t, "stop", "on_breakdown", d.on_breakdown),
        current_trip=r.num(t, "stop", "current_trip", default=d.current_trip, lo=0, lo_open=True, hi=1.0),
        laser_invalid_streak=r.num(t, "stop", "laser_invalid_streak", default=d.laser_invalid_streak, lo=1,
                                   hi=1_000_000, integer=True),
        monitor_tolerance=r.num(t, "stop", "monitor_tolerance", default=d.monitor_tolerance, lo=0, lo_open=True, hi=1.0),
        settle_time=r.num(t, "stop", "settle_time", default=d.settle_time, lo=0, hi=60.0),
        laser_link_streak=r.num(t, "stop", "laser_link_streak", default=d.laser_link_streak, lo=1, hi=1_000_000,
                                integer=True),
        min_valid_fraction=r.num(t, "stop", "min_valid_fraction", default=d.min_valid_fraction, lo=0, hi=1.0),
        prompt_timeout=r.num(t, "stop", "prompt_timeout", default=d.prompt_timeout, lo=0, lo_open=True, hi=86400.0),
    )


def _ramp(r: _Reader, doc: dict, name: str) -> BendingRamp:
    t = r.table(doc, "ramp")
    r.unknown(t, "ramp", {"start_voltage", "stop_voltage", "mode", "step", "dwell", "samples_per_step", "rate",
                          "sample_rate", "baseline"})
    mode = r.text(t, "ramp", "mode", ("staircase", "continuous"), default="staircase")
    start = r.num(t, "ramp", "start_voltage", lo=0)
    stop_v = r.num(t, "ramp", "stop_voltage", lo=0, lo_open=True)
    if start >= stop_v:
        r.problems.append(f"ramp.stop_voltage: must be above start_voltage ({start!r} V), got {stop_v!r}")
    kw: dict[str, Any] = {}
    if mode == "staircase":
        kw["step"] = r.num(t, "ramp", "step", lo=0, lo_open=True)
        kw["dwell"] = r.num(t, "ramp", "dwell", lo=0, lo_open=True, hi=MAX_DURATION)
        kw["samples_per_step"] = r.num(t, "ramp", "samples_per_step", lo=1, hi=MAX_SAMPLES, integer=True)
        if all(math.isfinite(x) for x in (start, stop_v, kw["step"])) and kw["step"] > 0:
            n_steps = math.ceil((stop_v - start) / kw["step"]) + 1
            if n_steps > 100_000:
                r.problems.append(f"ramp.step: {n_steps} levels is more than 100000")
            elif math.isfinite(kw["samples_per_step"]) and n_steps * kw["samples_per_step"] > MAX_SAMPLES:
                r.problems.append(f"ramp.samples_per_step: {n_steps * kw['samples_per_step']} samples in all is more "
                                  f"than {MAX_SAMPLES}")
            elif math.isfinite(kw["dwell"]) and n_steps * kw["dwell"] > MAX_DURATION:
                r.problems.append(f"ramp.dwell: {n_steps * kw['dwell']:.0f} s in all is more than {MAX_DURATION:.0f} s")
    else:
        kw["rate"] = r.num(t, "ramp", "rate", lo=0, lo_open=True)
        kw["sample_rate"] = r.num(t, "ramp", "sample_rate", lo=0, lo_open=True, hi=100_000)
        if all(math.isfinite(x) for x in (start, stop_v, kw["rate"], kw["sample_rate"])) and kw["rate"] > 0:
            dur = (stop_v - start) / kw["rate"]
            if dur > MAX_DURATION or dur * kw["sample_rate"] > MAX_SAMPLES:
                r.problems.append(f"ramp.rate: a {dur:.0f} s ramp at {kw['sample_rate']:g} Hz is too long")
    baseline = r.num(t, "ramp", "baseline", default=1.0, lo=0, lo_open=True, hi=3600)
    moves = []
    raw = doc.get("laser_positions", [])
    if not isinstance(raw, list):
        r.problems.append("laser_positions: must be an array of tables [[laser_positions]]")
        raw = []
    for i, m in enumerate(raw):
        where = f"laser_positions[{i}]"
        if not isinstance(m, dict):
            r.problems.append(f"{where}: must be a table")
            continue
        r.unknown(m, where, {"from_voltage", "distance"})
        moves.append(LaserMove(r.num(m, where, "from_voltage", lo=0), r.num(m, where, "distance", lo=0, lo_open=True)))
    if not moves:
        r.problems.append("laser_positions: at least one [[laser_positions]] (from_voltage = 0, distance = ...) is needed")
    elif moves[0].from_voltage != 0:
        r.problems.append("laser_positions[0].from_voltage: the first position must start at 0 V")
    if any(b.from_voltage <= a.from_voltage for a, b in zip(moves, moves[1:])):
        r.problems.append("laser_positions: from_voltage must increase")
    if mode == "continuous" and len(moves) > 1:
        r.problems.append("laser_positions: moving the spot needs mode = \"staircase\" (the voltage holds while "
                          "the operator moves it)")
    return BendingRamp(name=name, start_voltage=start, stop_voltage=stop_v, mode=mode, baseline=baseline,
                       laser_positions=tuple(moves), stop=_stop(r, doc), **kw)


def _drive(r: _Reader, doc: dict, name: str) -> SinusoidDrive:
    t = r.table(doc, "drive")
    r.unknown(t, "drive", {"low_voltage", "high_voltage", "frequencies", "cycles", "duration", "settle_time",
                           "rest_time", "sample_rate"})
    lo_v = r.num(t, "drive", "low_voltage", lo=0)
    hi_v = r.num(t, "drive", "high_voltage", lo=0, lo_open=True)
    if lo_v >= hi_v:
        r.problems.append(f"drive.high_voltage: must be above low_voltage ({lo_v!r} V)")
    freqs = r.num_list(t, "drive", "frequencies", lo=0)
    for i, f in enumerate(freqs):
        if f > 1e5:
            r.problems.append(f"drive.frequencies.{i}: {f:g} Hz is above 100 kHz")
    cycles = r.num(t, "drive", "cycles", default=None, lo=1, hi=MAX_SAMPLES, integer=True)
    duration = r.num(t, "drive", "duration", default=None, lo=0, lo_open=True, hi=MAX_DURATION)
    if (cycles is None) == (duration is None):
        r.problems.append("drive: give exactly one of cycles or duration (per frequency)")
    sr = r.num(t, "drive", "sample_rate", default=200.0, lo=0, lo_open=True, hi=100_000)
    settle = r.num(t, "drive", "settle_time", default=1.0, lo=0, hi=3600)
    rest = r.num(t, "drive", "rest_time", default=1.0, lo=0, hi=3600)
    if freqs and all(math.isfinite(x) and x > 0 for x in freqs) and all(math.isfinite(x) for x in (sr, settle, rest)):
        # what the compiled plan will hold: whole cycles (settle rounded up, at least one recorded)
        n_rec = [(cycles if cycles and math.isfinite(cycles) else max(1, round((duration or 0.0) * f))) for f in freqs]
        per = [(math.ceil(settle * f) + n) / f for f, n in zip(freqs, n_rec)]
        total = sum(per) + len(freqs) * rest
        if math.isfinite(total) and (total > MAX_DURATION or total * sr > MAX_SAMPLES):
            r.problems.append(f"drive: {total:.0f} s of drive (whole cycles) at {sr:g} Hz is too long (at most "
                              f"{MAX_DURATION:.0f} s and {MAX_SAMPLES} samples)")
    return SinusoidDrive(name=name, low_voltage=lo_v, high_voltage=hi_v, frequencies=freqs, cycles=cycles,
                         duration=duration, settle_time=settle, rest_time=rest, sample_rate=sr, stop=_stop(r, doc))


def _hold(r: _Reader, doc: dict, name: str) -> StepHold:
    t = r.table(doc, "hold")
    r.unknown(t, "hold", {"voltages", "hold", "rest", "sample_rate"})
    volts = r.num_list(t, "hold", "voltages", lo=0)
    hold = r.num(t, "hold", "hold", lo=0, lo_open=True, hi=MAX_DURATION)
    rest = r.num(t, "hold", "rest", default=2.0, lo=0, hi=MAX_DURATION)
    sr = r.num(t, "hold", "sample_rate", default=50.0, lo=0, lo_open=True, hi=100_000)
    if volts and all(math.isfinite(x) for x in (hold, rest, sr)):
        total = len(volts) * (hold + rest)
        if total > MAX_DURATION or total * sr > MAX_SAMPLES:
            r.problems.append(f"hold: {total:.0f} s at {sr:g} Hz is too long")
    return StepHold(name=name, voltages=volts, hold=hold, rest=rest, sample_rate=sr, stop=_stop(r, doc))


KINDS = {"bending_ramp": _ramp, "sinusoid": _drive, "step_hold": _hold}


def protocol_from_toml(text: str, source: str = "<protocol>") -> Protocol:
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProtocolError(source, [f"not valid TOML ({exc})"]) from None
    problems: list[str] = []
    r = _Reader(problems)
    head = r.table(doc, "protocol")
    r.unknown(head, "protocol", {"kind", "name"})
    kind = r.text(head, "protocol", "kind", tuple(KINDS)) if head else ""
    name = r.text(head, "protocol", "name", default="unnamed") if head else "unnamed"
    bodies = {"bending_ramp": "ramp", "sinusoid": "drive", "step_hold": "hold"}
    for k in doc:
        if k not in {"protocol", "stop", "laser_positions", bodies.get(kind, "")}:
            problems.append(f"[{k}]: unknown table for a {kind or 'protocol'} protocol")
    proto = KINDS[kind](r, doc, name) if kind in KINDS else None
    if problems or proto is None:
        raise ProtocolError(source, problems or ["no protocol"])
    return proto


def load_protocol(path: str | Path) -> tuple[Protocol, str]:
    """(protocol, its text) from a file; the text is what the run file records."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ProtocolError(str(p), [f"cannot read ({exc})"]) from None
    return protocol_from_toml(text, str(p)), text


LIBRARY = Path(__file__).parent / "library"


def library_protocol(name: str) -> Path:
    """A shipped protocol by name (e.g. 'bending_ramp_2_6kV')."""
    p = LIBRARY / f"{name}.toml"
    if not p.exists():
        known = ", ".join(sorted(x.stem for x in LIBRARY.glob("*.toml")))
        raise ProtocolError(name, [f"no shipped protocol of that name (shipped: {known})"])
    return p
