"""What a protocol says, as typed values (SI): the bending ramp, the sinusoidal drive, step and hold.

The file's typed model is protocols.files; loading and cross-key checks live in protocols.load; compilation to a timed plan in protocols.plan.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .files import Stop as StopCriteria  # [stop]: typed, validated, with its defaults in one place


@dataclass(frozen=True)
class LaserMove:
    """From this voltage on (V), the spot is at ``distance`` (m) from the clamp."""

    from_voltage: float
    distance: float
    distance_sigma: float = 0.2e-3  # m, 1σ of where the spot really is (a fit's prior)


@dataclass(frozen=True)
class BendingRamp:
    name: str
    start_voltage: float  # V
    stop_voltage: float  # V
    mode: str  # "staircase" or "continuous"
    step: float = 0.0  # V (staircase)
    dwell: float = 0.0  # s at each level (staircase)
    samples_per_step: int = 0  # (staircase)
    rate: float = 0.0  # V/s (continuous)
    sample_rate: float = 0.0  # Hz (continuous; staircase derives it)
    baseline: float = 1.0  # s of 0 V readings first: the laser's zero
    laser_positions: tuple[LaserMove, ...] = ()
    stop: StopCriteria = field(default_factory=StopCriteria)
    kind: str = "bending_ramp"

    def levels(self) -> list[float]:
        """The staircase's levels from start to stop (stop included)."""
        out, v = [], self.start_voltage
        while v < self.stop_voltage - 1e-9 * max(1.0, self.stop_voltage):
            out.append(v)
            v = self.start_voltage + len(out) * self.step
        out.append(self.stop_voltage)
        return out


@dataclass(frozen=True)
class SinusoidDrive:
    name: str
    low_voltage: float  # V
    high_voltage: float  # V
    frequencies: tuple[float, ...]  # Hz
    cycles: int | None = None  # per frequency (or duration)
    duration: float | None = None  # s per frequency
    settle_time: float = 1.0  # s of drive before recording at each frequency
    rest_time: float = 1.0  # s at 0 V between frequencies
    sample_rate: float = 200.0  # Hz
    stop: StopCriteria = field(default_factory=StopCriteria)
    kind: str = "sinusoid"

    def cycles_at(self, f: float) -> int:
        return self.cycles if self.cycles is not None else max(1, round(self.duration * f))


@dataclass(frozen=True)
class StepHold:
    name: str
    voltages: tuple[float, ...]  # V
    hold: float  # s at each voltage
    rest: float = 2.0  # s at 0 V after each
    sample_rate: float = 50.0  # Hz
    stop: StopCriteria = field(default_factory=StopCriteria)
    kind: str = "step_hold"


Protocol = BendingRamp | SinusoidDrive | StepHold
