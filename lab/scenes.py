"""What a scene reads, for choosing its model tier (analysis.tiers): from a protocol's plan before a
run, or from a run's readings after it."""

from __future__ import annotations

import math

import numpy as np

from analysis.errors import InputError
from analysis.tiers import Scene

SLEW = 1e-3  # s: a level is reached this fast (the Trek 10/40A slews at > 700 V/µs; the load is the limit)


def scene_of_plan(plan, laser_noise: float, surface: str = "active", settle_fraction: float = 0.5,
                  spot: float | None = None) -> Scene:
    """Per level of a staircase or hold: its voltage, the mean time of its settled samples (their
    last ``1 − settle_fraction``), the spot's distance (the plan's, else ``spot``: a hold reads
    wherever the spot was left), and the laser's σ over √n; per sample of a continuous waveform.
    The voltage history is the plan's own (an operator's pause is not in it)."""
    if not (laser_noise > 0 and math.isfinite(laser_noise)):
        raise InputError(f"laser noise: > 0 m, got {laser_noise!r}")
    V, T, X, S = [], [], [], []
    knots_t, knots_v = [0.0], [0.0]
    t0, last = 0.0, 0.0
    for seg in plan:
        if seg.kind == "sine":
            raise InputError("a sinusoid drive's laser reads the crawler's position, not a bending angle: the tier "
                             "choice is for bending scenes (lab model BENCH --crawl for the crawler)")
        st = np.asarray(seg.sample_times, float)
        dist = seg.laser_distance if seg.laser_distance is not None else spot
        if seg.kind == "level":
            knots_t += [t0, t0 + SLEW]
            knots_v += [last, seg.level]
            last = seg.level
            keep = st[int(st.size * settle_fraction):]
            if keep.size and dist is not None:
                V.append(seg.level)
                T.append(t0 + float(keep.mean()))
                X.append(dist)
                S.append(laser_noise / math.sqrt(keep.size))
        else:  # a waveform: every sample is a reading, the command is the history
            cmd = seg.command(st)
            fine = np.linspace(0.0, seg.duration, max(int(seg.duration * 200), 2))
            knots_t += list(t0 + fine)
            knots_v += list(seg.command(fine))
            last = float(knots_v[-1])
            if dist is not None:
                V.extend(cmd)
                T.extend(t0 + st)
                X.extend([dist] * st.size)
                S.extend([laser_noise] * st.size)
        t0 += seg.duration
    if not V:
        raise InputError("the plan has no readings of the bending (no laser position: give the spot's distance)")
    t, v = np.array(knots_t), np.array(knots_v)
    keep = np.concatenate([[True], np.diff(t) > 0])
    return Scene(np.array(V), np.array(T), (t[keep], v[keep]), np.array(X), np.array(S), surface)


def scene_of_readings(data) -> Scene:
    """A run's readings (analysis.measure_fit.Readings of one run) as its scene."""
    if data.times is None or data.drive is None or data.run is not None:
        raise InputError("choosing a tier needs one run's reading times and voltage history")
    return Scene(np.asarray(data.volts, float), np.asarray(data.times, float), data.drive,
                 np.asarray(data.distances, float)[np.asarray(data.position, int)], np.asarray(data.sigma, float),
                 data.surface)
