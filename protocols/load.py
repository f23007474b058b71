"""Protocol files (TOML, SI units): parsing with every problem reported at once, by key.

A protocol file has ``[protocol]`` (``kind``, ``name``) and one body table: ``[ramp]`` for
``bending_ramp``, ``[drive]`` for ``sinusoid``, ``[hold]`` for ``step_hold``; optional ``[stop]``
and, for the ramp, ``[[laser_positions]]``. The typed model of each table is
protocols.files; here are the checks that span keys. Nothing here knows the bench; lab.preflight
checks a parsed protocol against one.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

from pydantic import ValidationError

from analysis.errors import InputError
from analysis.inputs import parse_toml, problem_lines, read_input

from .files import FILES, MAX_DURATION, MAX_SAMPLES, TAGS, Continuous, DriveFile, Head, HoldFile, RampFile, Staircase
from .model import BendingRamp, LaserMove, Protocol, SinusoidDrive, StepHold


class ProtocolError(InputError):
    """A malformed protocol; ``problems`` lists every one found."""

    def __init__(self, source: str, problems: list[str]):
        self.source, self.problems = source, problems
        super().__init__(f"{source}: {len(problems)} problem(s):\n  " + "\n  ".join(problems))

    def __reduce__(self):  # picklable (worker processes report it whole)
        return (type(self), (self.source, self.problems))


def _checks(f: RampFile | DriveFile | HoldFile) -> list[str]:
    """What spans keys: the compiled plan's length (whole cycles included), the spot positions."""
    out: list[str] = []
    if isinstance(f, RampFile):
        r = f.ramp
        if r.start_voltage >= r.stop_voltage:
            out.append(f"ramp.stop_voltage: must be above start_voltage ({r.start_voltage!r} V), got {r.stop_voltage!r}")
        elif isinstance(r, Staircase):
            n_steps = math.ceil((r.stop_voltage - r.start_voltage) / r.step) + 1
            if n_steps > 100_000:
                out.append(f"ramp.step: {n_steps} levels is more than 100000")
            elif n_steps * r.samples_per_step > MAX_SAMPLES:
                out.append(f"ramp.samples_per_step: {n_steps * r.samples_per_step} samples in all is more than "
                           f"{MAX_SAMPLES}")
            elif n_steps * r.dwell > MAX_DURATION:
                out.append(f"ramp.dwell: {n_steps * r.dwell:.0f} s in all is more than {MAX_DURATION:.0f} s")
        else:
            dur = (r.stop_voltage - r.start_voltage) / r.rate
            if dur > MAX_DURATION or dur * r.sample_rate > MAX_SAMPLES:
                out.append(f"ramp.rate: a {dur:.0f} s ramp at {r.sample_rate:g} Hz is too long")
        moves = f.laser_positions
        if not moves:
            out.append("laser_positions: at least one [[laser_positions]] (from_voltage = 0, distance = ...) is needed")
        elif moves[0].from_voltage != 0:
            out.append("laser_positions[0].from_voltage: the first position must start at 0 V")
        if any(b.from_voltage <= a.from_voltage for a, b in zip(moves, moves[1:])):
            out.append("laser_positions: from_voltage must increase")
        if isinstance(r, Continuous) and len(moves) > 1:
            out.append("laser_positions: moving the spot needs mode = \"staircase\" (the voltage holds while "
                       "the operator moves it)")
    elif isinstance(f, DriveFile):
        d = f.drive
        if d.low_voltage >= d.high_voltage:
            out.append(f"drive.high_voltage: must be above low_voltage ({d.low_voltage!r} V)")
        if (d.cycles is None) == (d.duration is None):
            out.append("drive: give exactly one of cycles or duration (per frequency)")
        else:  # what the compiled plan will hold: whole cycles (settle rounded up, at least one recorded)
            n_rec = [d.cycles if d.cycles is not None else max(1, round(d.duration * fr)) for fr in d.frequencies]
            total = sum((math.ceil(d.settle_time * fr) + n) / fr for fr, n in zip(d.frequencies, n_rec))
            total += len(d.frequencies) * d.rest_time
            if total > MAX_DURATION or total * d.sample_rate > MAX_SAMPLES:
                out.append(f"drive: {total:.0f} s of drive (whole cycles) at {d.sample_rate:g} Hz is too long (at "
                           f"most {MAX_DURATION:.0f} s and {MAX_SAMPLES} samples)")
    else:
        h = f.hold
        total = len(h.voltages) * (h.hold + h.rest)
        if total > MAX_DURATION or total * h.sample_rate > MAX_SAMPLES:
            out.append(f"hold: {total:.0f} s at {h.sample_rate:g} Hz is too long")
    return out


def _build(f: RampFile | DriveFile | HoldFile) -> Protocol:
    name = f.protocol.name
    if isinstance(f, RampFile):
        r = f.ramp
        kw = r.model_dump(exclude={"mode"})
        return BendingRamp(name=name, mode=r.mode, stop=f.stop, **kw,
                           laser_positions=tuple(LaserMove(m.from_voltage, m.distance, m.distance_sigma)
                                                 for m in f.laser_positions))
    if isinstance(f, DriveFile):
        return SinusoidDrive(name=name, stop=f.stop, **{**f.drive.model_dump(), "frequencies": tuple(f.drive.frequencies)})
    return StepHold(name=name, stop=f.stop, **{**f.hold.model_dump(), "voltages": tuple(f.hold.voltages)})


def protocol_from_toml(text: str, source: str = "<protocol>") -> Protocol:
    """A protocol file, checked whole: every problem at once as ``table.key: message``."""
    try:
        doc = parse_toml(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProtocolError(source, [f"not valid TOML ({exc})"]) from None
    head = doc.get("protocol")
    kind = head.get("kind") if isinstance(head, dict) else None
    model = FILES.get(kind) if isinstance(kind, str) else None
    if model is None:  # the kind picks the file's shape: report the head's problems alone
        if not isinstance(head, dict):
            problems = ["[protocol]: missing table" if head is None else "[protocol]: must be a table"]
        else:
            try:
                Head.model_validate(head)
                problems = ["protocol.kind: missing"]
            except ValidationError as exc:
                problems = problem_lines(exc, Head, "protocol")
        raise ProtocolError(source, problems)
    try:
        f = model.model_validate(doc)
    except ValidationError as exc:
        problems = problem_lines(exc, model, tags=TAGS)
        for p in problems:
            if p.startswith("[") and "unknown table" in p:
                problems[problems.index(p)] = p.replace("unknown table", f"unknown table for a {kind} protocol")
        raise ProtocolError(source, problems) from None
    problems = _checks(f)
    if problems:
        raise ProtocolError(source, problems)
    return _build(f)


def load_protocol(path: str | Path) -> tuple[Protocol, str]:
    """(protocol, its text) from a file; the text is what the run file records."""
    p = Path(path)
    try:
        text = read_input(p)
    except OSError as exc:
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
