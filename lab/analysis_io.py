"""Between run files and analysis/: the readings a fit needs, and writing results back.

analysis/ never reads files of this lab; this module reads them (lab.runfile) and hands arrays over.
Results go into an ``analysis`` group; the raw ``samples`` are never touched.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import h5py
import numpy as np

from analysis.actuator import ActuatorError, actuator_from_mapping
from analysis.curve import analyse
from analysis.errors import InputError
from analysis.geometry import Spot, angles_from_run
from analysis.held import held_value, settled

from .runfile import RunFileError, bench_resolved, ending, open_run, read_samples, segments


def levels_of(segs) -> bool:
    """Whether a plan is made of levels only (a staircase), from the run file's segments table."""
    return segs is not None and all((k.decode() if isinstance(k, bytes) else k) == "level" for k in segs["kind"])


def measurement_points(path: str | Path, settle_fraction: float = 0.5):
    """(Readings, prior actuator) of a bending run, in measurement space: per level of a staircase the
    mean raw laser reading of its settled part (its last ``1 - settle_fraction``; where a source's
    finite pieces dip to 0 V, of each stretch between the dips: :mod:`analysis.held`), with σ from the
    run's pooled within-level scatter over √n (and, on a DAQ, the analog channel's quantisation);
    per sample on a continuous ramp. Each point carries its laser position, whose nominal distance and
    1σ come from the run file's plan. Collapsed samples and the level that broke down are left out."""
    from analysis.measure_fit import Readings

    with open_run(path) as f:
        s = read_samples(f)
        bench = bench_resolved(f, path)
        stop_kind = ending(f, path).stop_kind
        kind = str(f.attrs.get("protocol_kind", ""))
        segs = segments(f)
        acq = json.loads(f.attrs["acquisition"]) if "acquisition" in f.attrs else {"clock": "software"}
        events = [] if "events" not in f else [
            (float(t), m.decode("utf-8", "replace") if isinstance(m, bytes) else str(m))
            for t, m in zip(f["events/time"][()], f["events/message"][()])]
    if kind != "bending_ramp":
        raise RunFileError(f"{path}: a {kind or 'unknown'} run; fits need a bending ramp")
    try:
        actuator = actuator_from_mapping(bench["actuator"])
        surface = bench["laser"]["surface"]
    except (KeyError, TypeError, ActuatorError) as exc:
        raise RunFileError(f"{path}: bench_resolved lacks a usable actuator or laser surface ({exc})") from None
    cmd, vm, disp, seg = s["voltage_command"], s["voltage_monitor"], s["displacement"], s["segment"]
    ok = np.isfinite(disp) & (s["laser_state"] == 0)
    # readings not of the facing arc (the end face, the far side, past the tip): left out, as lab report
    # leaves them out of the angles; the model's spot on the arc cannot describe them
    length = (bench.get("specimen") or {}).get("active_length") or analyse(actuator).length
    try:
        off = angles_from_run(disp, s["laser_distance"], cmd, length, actuator.spring_outer_radius,
                              Spot(surface)).off_actuator
    except InputError:  # no 0 V reading to zero on: the fit's own checks say so
        off = np.zeros(disp.shape, dtype=bool)
    ok &= ~off
    ok &= ~np.isfinite(vm) | (np.abs(vm - cmd) <= 0.05 * np.abs(cmd) + 50.0)
    observed = None
    if stop_kind == "breakdown" and cmd.size:
        observed = float(cmd[-1])
        ok &= seg != seg[-1]
    floor = 0.0  # quantisation of an analog channel: it does not average away below one step, so a floor
    if acq.get("clock") == "daq" and bench.get("acquisition") and levels_of(segs):
        a = bench["acquisition"]
        floor = a["laser_scale"] * (a["range"][1] - a["range"][0]) / 2**16 / math.sqrt(12.0)
    dist_of_seg = {} if segs is None else {i: (float(r["laser_distance"]), float(r["laser_distance_sigma"])
                                               if "laser_distance_sigma" in r.dtype.names else 0.2e-3)
                                           for i, r in enumerate(segs)}
    levels = levels_of(segs)
    pos_keys: list[tuple[float, float]] = []

    def pos(i: int) -> int:
        key = dist_of_seg.get(i, (float("nan"), 0.2e-3))
        if key not in pos_keys:
            pos_keys.append(key)
        return pos_keys.index(key)
    V, R, N, P, resid, T = [], [], [], [], [], []
    tim = s["time"]
    if levels:
        for k in np.unique(seg):
            idx = np.flatnonzero(seg == k)
            level = held_value(cmd[idx])
            if level is None:
                continue
            idx = settled(idx, cmd, level, settle_fraction)  # a finite piece's dips and recoveries left out
            vals = disp[idx][ok[idx]]
            if vals.size < 3:
                continue
            V.append(level)
            R.append(float(np.mean(vals)))
            N.append(vals.size)
            P.append(pos(int(k)))
            tv = tim[idx][ok[idx]]
            T.append(float(np.mean(tv)))
            # about a straight line in time, not the mean: a creeping film drifts within a level, and that
            # drift is the model's to explain, not the laser's noise
            resid.append(vals - np.polyval(np.polyfit(tv - tv.mean(), vals, 1), tv - tv.mean()))
        if not V:
            raise RunFileError(f"{path}: no level with enough valid readings")
        pooled = np.concatenate(resid)
        noise = float(np.sqrt(np.sum(pooled**2) / max(pooled.size - 2 * len(V), 1)))
        sig = np.sqrt(noise**2 / np.asarray(N) + floor**2)
    else:  # a continuous ramp: every valid sample of the rise is a point; the noise from the baseline
        first = seg == seg[0] if seg.size else seg.astype(bool)
        base = ok & (np.abs(cmd) < 1.0) & first  # the 0 V baseline before the ramp, not the fall after it
        if np.count_nonzero(base) < 5:
            raise RunFileError(f"{path}: too few 0 V baseline readings to estimate the laser's noise")
        noise = float(np.std(disp[base], ddof=1))
        peak = int(np.argmax(cmd)) if cmd.size else 0
        rising = np.arange(cmd.size) <= peak  # the return to 0 V at the end is not a quasi-static point
        idx = np.flatnonzero(ok & (rising | first))
        V, R, T = list(cmd[idx]), list(disp[idx]), list(tim[idx])
        P = [pos(int(seg[i])) for i in idx]
        sig = np.full(len(V), math.sqrt(noise**2 + floor**2))
    drive = drive_history(s["time"], cmd, seg, events, levels_of(segs))
    dists = np.array([d for d, _ in pos_keys])
    dsig = np.array([e if np.isfinite(e) else 0.2e-3 for _, e in pos_keys])
    if not np.all(np.isfinite(dists)):
        raise RunFileError(f"{path}: a level without a laser position in the plan")
    spec = bench.get("specimen") or {}
    return Readings(np.asarray(V, float), np.asarray(R, float), sig, np.asarray(P, int), dists, dsig, surface, 1.0,
                    observed, None, spec.get("active_length"), spec.get("active_length_sigma", 0.5e-3),
                    np.asarray(T, float), drive, int(np.count_nonzero(off))), actuator


def drive_history(time, cmd, seg, events: list[tuple[float, str]], levels: bool, slew: float = 1e-3):
    """The run's voltage as a piecewise-linear table (s, V), for a model with memory (tier 4).

    A staircase: each level from the time of its "segment k:" note (else its first sample), reached
    in ``slew`` s, and 0 V from each "output to 0 V for the operator" note until the next level
    (the operator's laser moves). A continuous ramp: its command samples."""
    time, cmd, seg = (np.asarray(x) for x in (time, cmd, seg))
    if not levels or time.size == 0:
        t = np.concatenate([[0.0], time])
        v = np.concatenate([[0.0], cmd])
    else:
        import re

        start = {}
        for tt, m in events:
            hit = re.match(r"segment (\d+): ", m)
            if hit and int(hit.group(1)) not in start:
                start[int(hit.group(1))] = float(tt)
        zeros = sorted(float(tt) for tt, m in events if m == "output to 0 V for the operator")
        knots = [(0.0, 0.0)]
        last = 0.0
        for k in dict.fromkeys(seg.tolist()):  # segments in the order they ran
            i0 = int(np.flatnonzero(seg == k)[0])
            t_k = start.get(int(k), float(time[i0]))
            for z in zeros:
                if knots[-1][0] <= z < t_k and last != 0.0:
                    knots += [(z, last), (z + slew, 0.0)]
                    last = 0.0
            knots += [(t_k, last), (t_k + slew, float(cmd[i0]))]
            last = float(cmd[i0])
        t = np.array([x for x, _ in knots])
        v = np.array([y for _, y in knots])
    keep = np.concatenate([[True], np.diff(t) > 0])  # strictly increasing: later duplicates give way
    return t[keep], v[keep]


def combine_readings(parts: list) -> "object":
    """Several runs' Readings as one fit's: each run keeps its own laser zero and positions."""
    from analysis.measure_fit import Readings

    V, R, S, P, D, DS, RUN = [], [], [], [], [], [], []
    off = 0
    for j, r in enumerate(parts):
        V.append(r.volts), R.append(r.reading), S.append(r.sigma), P.append(r.position + off)
        D.append(r.distances), DS.append(r.distance_sigma), RUN.append(np.full(r.volts.size, j))
        off += r.distances.size
    obs = [r.observed_failure for r in parts if r.observed_failure is not None]
    surfaces = {r.surface for r in parts}
    if len(surfaces) > 1:
        raise RunFileError("the runs have the laser on different surfaces; fit them one at a time")
    lengths = {r.length for r in parts}
    if len(lengths) > 1:
        raise RunFileError("the runs record different measured active lengths: fit them one at a time")
    return Readings(np.concatenate(V), np.concatenate(R), np.concatenate(S), np.concatenate(P), np.concatenate(D),
                    np.concatenate(DS), parts[0].surface, 1.0, min(obs) if obs else None, np.concatenate(RUN),
                    parts[0].length, parts[0].length_sigma, not_of_the_arc=sum(r.not_of_the_arc for r in parts))


def write_measurement_fit(path: str | Path, r, data, sources: list[str]) -> str:
    """Store a measurement-space fit under analysis/fit_<n> (the raw samples are never touched)."""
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
        h.attrs["space"] = "laser reading"
        units = {"shear_modulus": "Pa", "spring_rate": "N/m", "spring_bending_stiffness": "N*m^2",
                 "breakdown_field": "V/m", "film_thickness": "m"}
        for n, v, sgm, lo, hi in zip(r.names, r.values, r.sigmas, r.lower, r.upper):
            h.attrs[n] = v
            h.attrs[f"{n}_sigma"] = sgm
            h.attrs[f"{n}_lower"] = lo
            h.attrs[f"{n}_upper"] = hi
            h.attrs[f"{n}_units"] = units.get(n, "1")
        ok = np.isfinite(data.reading) & np.isfinite(data.sigma)
        for key, arr, u in (("voltage", data.volts[ok], "V"), ("reading", data.reading[ok], "m"),
                            ("reading_sigma", data.sigma[ok], "m"), ("fitted_reading", r.fitted_reading, "m"),
                            ("position", data.position[ok], "1")):
            d = h.create_dataset(key, data=np.asarray(arr))
            d.attrs["units"] = u
    return name
