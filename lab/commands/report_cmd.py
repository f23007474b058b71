"""`lab report`: a run's summary and its figure (angle against voltage, crawling speed, or creep in holds)."""

from __future__ import annotations

import argparse
from pathlib import Path

from analysis.crawler import crawl_speeds

from ..report import run_angles, run_summary_lines
from ..runfile import RunFileError, open_run, read_samples, segments


def add_parser(sub) -> None:
    p = sub.add_parser("report", help="summary and figure of a run file")
    p.add_argument("file")
    p.add_argument("--figure", help="figure path (default: next to the file, .report.png)")
    p.add_argument("--json", action="store_true", help="the summary, the creep or crawling results and the "
                                                       "figure's path as JSON")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    if not args.json:
        return _report(args, {})
    import contextlib
    import io
    import json

    extra: dict = {}
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = _report(args, extra)
    print(json.dumps({"lines": buf.getvalue().splitlines(), **extra}, default=float))
    return code


def _report(args: argparse.Namespace, extra: dict) -> int:
    # imported here, not with the module: `lab model` need not load matplotlib and SciPy
    import numpy as np

    from analysis.figures import crawler_figure, fit_figure, hold_figure
    from analysis.fit import level_means

    for line in run_summary_lines(args.file):
        print(line)
    with open_run(args.file) as f:
        kind = str(f.attrs.get("protocol_kind", ""))
        table = segments(f)
        s = read_samples(f)
    fig = Path(args.figure) if args.figure else Path(args.file).with_suffix(".report.png")
    if fig.is_dir():
        fig = fig / Path(args.file).with_suffix(".report.png").name
    replaced = " (replaced the earlier one)" if fig.exists() else ""
    extra["figure"] = str(fig)
    if kind == "bending_ramp":
        s, series, actuator = run_angles(args.file)
        V, m, e = level_means(s["voltage_command"], series.angle, s["segment"])
        fit_figure(fig, V, m, e, actuator, "measured, with the model for the file's actuator (not fitted)",
                   (s["voltage_command"], series.angle), curve_label="the file's actuator, not fitted")
        print(f"figure:    {fig}{replaced}")
    elif kind == "sinusoid":
        if table is None:
            raise RunFileError(f"{args.file}: no plan/segments table (a file from before schema 2.0)")
        freq = {i: float(row["frequency"]) for i, row in enumerate(table) if row["kind"] == b"sine"}
        speeds = crawl_speeds(s["time"], s["displacement"], s["segment"], freq)
        extra["crawl"] = [dict(c.__dict__, units={"frequency": "Hz", "speed": "m/s", "stride": "m"}) for c in speeds]
        for c in speeds:
            print(f"crawling:  {c.frequency:g} Hz: {c.speed * 1e3:.3g} ± {c.speed_sigma * 1e3:.2g} mm/s, "
                  f"stride {c.stride * 1e3:.3g} mm/cycle ({c.n_points} points)")
        crawler_figure(fig, s["time"], s["displacement"], s["segment"], speeds, {f: i for i, f in freq.items()})
        print(f"figure:    {fig}{replaced}")
    elif kind == "step_hold":
        from analysis.creep import hold_creep

        if table is None:
            raise RunFileError(f"{args.file}: no plan/segments table (a file from before schema 2.0)")
        levels = {i: float(row["level"]) for i, row in enumerate(table) if row["kind"] == b"level" and row["level"] > 0}
        value, unit, scale, what = s["displacement"], "µm", 1e6, "displacement"
        if np.any(np.isfinite(s["laser_distance"])):
            _, series, _ = run_angles(args.file)
            value, unit, scale, what = series.angle, "°", 180.0 / np.pi, "angle"
        creep = hold_creep(s["time"], value, s["segment"], levels, command=s["voltage_command"])
        extra["creep"] = [dict(c.__dict__, quantity=what, units={"level": "V", "rate": ("m" if what == "displacement"
                                                                                         else "rad") + "/s"})
                          for c in creep]
        for c in creep:
            print(f"creep:     {c.level / 1e3:.4g} kV held {c.duration:.3g} s: {what} {c.start * scale:.5g} → "
                  f"{c.end * scale:.5g} {unit} ({c.rate * scale:+.3g} ± {c.rate_sigma * scale:.2g} {unit}/s)")
        hold_figure(fig, s["time"], value * scale, s["segment"], levels, f"{what} ({unit})")
        print(f"figure:    {fig}{replaced}")
    else:
        print(f"(no figure for a {kind} run)")
    return 0
