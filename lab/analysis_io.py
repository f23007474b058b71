"""Between run files and analysis/: the points a fit needs, and writing results back.

analysis/ never reads files of this lab; this module reads them (lab.runfile) and hands arrays over.
Results go into an ``analysis`` group; the raw ``samples`` are never touched.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from analysis.actuator import Actuator
from analysis.fit import FitResult, level_means

from .report import run_angles
from .runfile import RunFileError, ending, open_run


@dataclass
class FitPoints:
    volts: np.ndarray
    angles: np.ndarray
    sigmas: np.ndarray
    actuator: Actuator
    observed_failure: float | None
    samples: tuple[np.ndarray, np.ndarray]


def fit_points(path: str | Path) -> FitPoints:
    s, series, actuator = run_angles(path)
    with open_run(path) as f:
        stop_kind = ending(f, path).stop_kind
        kind = str(f.attrs.get("protocol_kind", ""))
    if kind != "bending_ramp":
        raise RunFileError(f"{path}: a {kind or 'unknown'} run; fits need a bending ramp")
    cmd, vm = s["voltage_command"], s["voltage_monitor"]
    ok = series.valid.copy()
    measured = np.isfinite(vm)
    ok &= ~measured | (np.abs(vm - cmd) <= 0.05 * np.abs(cmd) + 50.0)  # drop collapsed samples
    observed = None
    if stop_kind == "breakdown" and cmd.size:
        observed = float(cmd[-1])
        ok &= s["segment"] != s["segment"][-1]  # the level that broke down is not a clean level
    angle = np.where(ok, series.angle, np.nan)
    V, m, e = level_means(cmd, angle, s["segment"])
    if V.size == 0:  # a continuous ramp: each valid sample is a point, with its propagated σ
        V, m, e = cmd[ok], series.angle[ok], series.sigma[ok]
    return FitPoints(V, m, e, actuator, observed, (cmd[ok], series.angle[ok]))


def write_fit(path: str | Path, r: FitResult, pts: FitPoints, sources: list[str]) -> str:
    """Store a fit under analysis/fit_<n>; returns the group's name."""
    try:
        f = h5py.File(path, "r+")
    except OSError as exc:
        raise RunFileError(f"{path}: cannot add the analysis ({exc}); an interrupted run file opens read-only: "
                           "use --no-write") from None
    with f:
        g = f.require_group("analysis")
        name = f"fit_{len(g)}"
        h = g.create_group(name)
        h.attrs["result"] = json.dumps(r.to_json_dict())
        h.attrs["sources"] = json.dumps(sources)
        for n, v, sgm in zip(r.names, r.values, r.sigmas):
            h.attrs[n] = v
            h.attrs[f"{n}_sigma"] = sgm
        for key, data, units in (("voltage", pts.volts, "V"), ("angle", pts.angles, "rad"),
                                 ("angle_sigma", pts.sigmas, "rad"), ("fitted_angle", r.fitted_angle, "rad")):
            d = h.create_dataset(key, data=np.asarray(data, float))
            d.attrs["units"] = units
    return name
