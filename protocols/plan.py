"""A protocol compiled to a timed plan: segments the engine executes, and the command waveform.

Segment kinds:
- ``level``: a level set from software and held (the staircase, holds, rests). If the host died
  during one, the level would stay on (the run engine's watchdog and safe state cover this).
- ``waveform``: a hardware-timed waveform that starts and ends at 0 V (the continuous ramp).
- ``sine``: a hardware-timed burst of whole cycles. With a low level of 0 V it starts and rests at
  0 V; with a raised low level it ramps from 0 V to the low level first and back to 0 V after the
  last cycle (``ramp`` seconds each), inside the same hardware-timed waveform, so that every
  waveform ends at 0 V by itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .model import BendingRamp, Protocol, SinusoidDrive, StepHold

BASELINE_RATE = 20.0  # Hz: samples during the 0 V baseline
ARB_MAX_POINTS = 65536
SINE_RAMP = 0.1  # s from 0 V to a raised low level, and back, around a sine drive
ARB_MIN_POINTS_PER_CYCLE = 50  # a sine played as an arbitrary waveform needs at least this many


@dataclass(frozen=True)
class Segment:
    kind: str  # "level", "waveform", "sine"
    duration: float  # s
    sample_times: np.ndarray  # s from the segment's start
    label: str
    level: float = 0.0  # V (level)
    wave_rate: float = 0.0  # Hz (waveform)
    wave: np.ndarray | None = None  # V at the amplifier output (waveform)
    freq: float = 0.0  # Hz (sine)
    low: float = 0.0  # V (sine)
    high: float = 0.0  # V (sine)
    cycles: int = 0  # (sine)
    ramp: float = 0.0  # s (sine): 0 V to the low level before the cycles, and back after them
    laser_distance: float | None = None  # m, where the spot is during this segment
    laser_distance_sigma: float | None = None  # m, 1σ of that distance (the protocol's distance_sigma)
    move_laser: bool = False  # the operator moves the spot to laser_distance before this segment

    def command(self, t: np.ndarray | float) -> np.ndarray:
        """The voltage command (V at the amplifier output) at times t from the segment's start."""
        t = np.asarray(t, dtype=float)
        if self.kind == "level":
            return np.full(t.shape, self.level)
        if self.kind == "waveform":
            k = np.clip((t * self.wave_rate).astype(np.int64), 0, self.wave.size - 1)
            return self.wave[k]
        r, span = self.ramp, self.cycles / self.freq
        tt = t - r
        v = self.low + (self.high - self.low) * 0.5 * (1 - np.cos(2 * np.pi * self.freq * tt))
        if r <= 0:
            return np.where(tt < span, v, self.low)
        v = np.where(tt < 0, self.low * np.clip(t / r, 0, 1), v)
        return np.where(tt < span, v, self.low * np.clip(1 - (tt - span) / r, 0, 1))

    def render(self, rate: float) -> np.ndarray:
        """The whole segment sampled at ``rate`` (sine and waveform), from its start to its rest at 0 V."""
        if self.kind == "waveform":
            return self.wave
        n = int(round(self.duration * rate))
        v = self.command(np.arange(n + 1) / rate)
        v[-1] = 0.0 if self.ramp > 0 else self.low  # whole cycles: the last sample is the rest level exactly
        return v

    @property
    def peak(self) -> float:
        if self.kind == "level":
            return self.level
        if self.kind == "waveform":
            return float(self.wave.max())
        return self.high


def _times(duration: float, rate: float, start: float = 0.0) -> np.ndarray:
    n = int(math.floor((duration - start) * rate + 1e-9))
    return start + (np.arange(n) + 1) / rate


def _ramp(p: BendingRamp) -> list[Segment]:
    moves = list(p.laser_positions)
    segs = [Segment("level", p.baseline, _times(p.baseline, BASELINE_RATE), "baseline 0 V", 0.0,
                    laser_distance=moves[0].distance if moves else None, move_laser=bool(moves),
                    laser_distance_sigma=moves[0].distance_sigma if moves else None)]
    dist = moves[0].distance if moves else None
    dsig = moves[0].distance_sigma if moves else None
    if p.mode == "staircase":
        nxt = 1
        for v in p.levels():
            move = False
            while nxt < len(moves) and v >= moves[nxt].from_voltage - 1e-9:
                dist, dsig, move, nxt = moves[nxt].distance, moves[nxt].distance_sigma, True, nxt + 1
            segs.append(Segment("level", p.dwell, (np.arange(p.samples_per_step) + 1) * p.dwell / p.samples_per_step,
                                f"{v / 1e3:.4g} kV", v, laser_distance=dist, move_laser=move,
                                laser_distance_sigma=dsig))
        return segs
    ramp_time = (p.stop_voltage - p.start_voltage) / p.rate
    fall = max(0.01, p.stop_voltage / 1e6)  # back to 0 V at 1 kV/ms
    total = ramp_time + fall
    rate = min(10_000.0, (ARB_MAX_POINTS - 2) / total)
    t = np.arange(int(math.ceil(total * rate)) + 1) / rate
    wave = np.where(t <= ramp_time, p.start_voltage + p.rate * t,
                    p.stop_voltage * np.clip(1 - (t - ramp_time) / fall, 0, 1))
    wave[0] = wave[-1] = 0.0
    segs.append(Segment("waveform", t[-1], _times(ramp_time, p.sample_rate), "continuous ramp",
                        wave_rate=rate, wave=wave, laser_distance=dist, laser_distance_sigma=dsig))
    return segs


def _drive(p: SinusoidDrive) -> list[Segment]:
    segs = []
    for f in p.frequencies:
        settle_cycles = math.ceil(p.settle_time * f)
        n = settle_cycles + p.cycles_at(f)
        ramp = SINE_RAMP if p.low_voltage > 0 else 0.0
        dur = n / f + 2 * ramp
        segs.append(Segment("sine", dur, _times(dur, p.sample_rate), f"{f:g} Hz", freq=f, low=p.low_voltage,
                            high=p.high_voltage, cycles=n, ramp=ramp))
        if p.rest_time > 0:
            segs.append(Segment("level", p.rest_time, _times(p.rest_time, p.sample_rate), "rest 0 V", 0.0))
    return segs


def _hold(p: StepHold) -> list[Segment]:
    segs = [Segment("level", 1.0, _times(1.0, BASELINE_RATE), "baseline 0 V", 0.0)]
    for v in p.voltages:
        segs.append(Segment("level", p.hold, _times(p.hold, p.sample_rate), f"hold {v / 1e3:.4g} kV", v))
        if p.rest > 0:
            segs.append(Segment("level", p.rest, _times(p.rest, p.sample_rate), "rest 0 V", 0.0))
    return segs


def compile_plan(p: Protocol) -> list[Segment]:
    return {"bending_ramp": _ramp, "sinusoid": _drive, "step_hold": _hold}[p.kind](p)


def plan_duration(segments: list[Segment]) -> float:
    return float(sum(s.duration for s in segments))


def plan_samples(segments: list[Segment]) -> int:
    return int(sum(s.sample_times.size for s in segments))


def stretches(segments: list[Segment]) -> list[list[int]]:
    """The plan cut where the operator moves the laser: each stretch is played as one waveform."""
    out: list[list[int]] = []
    for i, s in enumerate(segments):
        if not out or s.move_laser:
            out.append([])
        out[-1].append(i)
    return out


def render_stretch(segments: list[Segment], rate: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One hardware-clocked waveform for consecutive segments at ``rate``: (command V at the
    amplifier output, the segment index of each sample, each segment's first sample). Segment k
    holds round(duration·rate) samples, so a hold is exact to half a sample period; one last
    sample at 0 V ends it, so the line rests at 0 V when the waveform is done."""
    cmds, idx, starts, n0 = [], [], [], 0
    for i, s in enumerate(segments):
        n = max(1, int(round(s.duration * rate)))
        t = np.arange(n) / rate
        cmds.append(np.full(n, s.level) if s.kind == "level" else s.command(t))
        idx.append(np.full(n, i, dtype=np.int32))
        starts.append(n0)
        n0 += n
    cmds.append(np.zeros(1))
    idx.append(np.full(1, len(segments) - 1, dtype=np.int32))
    return np.concatenate(cmds), np.concatenate(idx), np.asarray(starts, dtype=np.int64)
