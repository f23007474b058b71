"""Plain-language summaries of run files (the end of `lab run`, and `lab report`)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from analysis.actuator import ActuatorError, actuator_from_mapping
from analysis.curve import analyse
from analysis.geometry import Spot, angles_from_run

from .runfile import RunFileError, bench_resolved, ending, metadata_problems, open_run, read_samples


def run_angles(path: str | Path):
    """(samples, AngleSeries, actuator) of a bending run, with the spot as the run file records it."""
    with open_run(path) as f:
        s = read_samples(f)
        bench = bench_resolved(f, path)
    try:
        actuator = actuator_from_mapping(bench["actuator"])
        surface = bench["laser"]["surface"]
    except (KeyError, TypeError, ActuatorError) as exc:
        raise RunFileError(f"{path}: bench_resolved lacks a usable actuator or laser surface ({exc})") from None
    spec = bench.get("specimen") or {}
    length = spec.get("active_length") or analyse(actuator).length  # measured, where the bench gives it
    series = angles_from_run(s["displacement"], s["laser_distance"], s["voltage_command"], length,
                             actuator.spring_outer_radius, Spot(surface))
    return s, series, actuator


def run_summary_lines(path: str | Path) -> list[str]:
    with open_run(path) as f:
        a = f.attrs
        kind = str(a.get("protocol_kind", ""))
        e = ending(f, path)
        status, reason = e.status, e.reason
        s = read_samples(f)
        changed = metadata_problems(f)
    n = s["time"].size
    lines = [f"run file:  {path}", f"status:    {status} ({reason})", f"samples:   {n}"]
    lines += [f"WARNING:   {p}" for p in changed]
    invalid = int(np.count_nonzero(s["laser_state"])) if n else 0
    if invalid:
        lines.append(f"warning:   {invalid} of {n} laser readings invalid or over range ({invalid / n:.0%}): "
                     "they are NaN in displacement")
    if n:
        lines.append(f"peak command: {np.max(np.abs(s['voltage_command'])) / 1e3:.4g} kV")
    if e.stop_kind == "breakdown" and n:
        lines.append(f"failure:   breakdown at {s['voltage_command'][-1] / 1e3:.4g} kV command")
    if kind == "bending_ramp" and n:
        try:
            _, series, _ = run_angles(path)
            off = int(np.count_nonzero(series.off_actuator))
            if off:
                lines.append(f"note:      {off} reading(s) not of the facing arc (the end face, the far side or past "
                             "the tip): left out of the angles")
            if np.any(series.valid):
                i = int(np.nanargmax(series.angle))
                lines.append(f"max angle: {math.degrees(series.angle[i]):.1f}° ± {math.degrees(series.sigma[i]):.1f}° "
                             f"at {s['voltage_command'][i] / 1e3:.4g} kV")
        except ValueError as exc:
            lines.append(f"angle:     not computed ({exc})")
    return lines
