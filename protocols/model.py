"""What a protocol says, as typed values (SI): the bending ramp, the sinusoidal drive, step and hold.

Loading and validation live in protocols.load; compilation to a timed plan in protocols.plan.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class LaserMove:
    """From this voltage on (V), the spot is at ``distance`` (m) from the clamp."""

    from_voltage: float
    distance: float


@dataclass(frozen=True)
class StopCriteria:
    on_breakdown: bool = True  # the monitored voltage collapses with a current spike: end the run
    current_trip: float = 35e-3  # A: stop when the current monitor exceeds this
    laser_invalid_streak: int = 25  # stop after this many consecutive invalid/over-range readings
    monitor_tolerance: float = 0.05  # fraction of the command (plus 50 V) the monitor may depart
    settle_time: float = 0.02  # s after a level change before the monitor is compared
    laser_link_streak: int = 10  # fail after this many consecutive readings lost on the link
    min_valid_fraction: float = 0.5  # fail if fewer laser readings than this are valid (0: no minimum)
    prompt_timeout: float = 600.0  # s an operator prompt may wait (at 0 V) before the run is aborted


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
