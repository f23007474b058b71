"""The protocol file's typed model (pydantic 2): every table and key known, typed and in range (SI).

A file is ``[protocol]`` (``kind``, ``name``), one body table chosen by the kind (``[ramp]``,
``[drive]``, ``[hold]``), optional ``[stop]`` and, for a ramp, ``[[laser_positions]]``. The checks
that span keys (a plan's total length, increasing spot positions) are in protocols.load.
"""

from __future__ import annotations

from typing import Annotated, Literal, Union

from pydantic import Discriminator, Field, Tag

from analysis.inputs import Name, NonNegative, Positive, Table, Whole

MAX_SAMPLES = 50_000_000  # one run; beyond this a file is hostile or a typo
MAX_DURATION = 7 * 24 * 3600.0  # s
MAX_RATE = 100_000.0  # Hz

Seconds = Annotated[float, Field(gt=0, le=MAX_DURATION, allow_inf_nan=False)]
Rate = Annotated[float, Field(gt=0, le=MAX_RATE, allow_inf_nan=False)]


class Head(Table):
    kind: Literal["bending_ramp", "sinusoid", "step_hold"]
    name: Name = "unnamed"


class Stop(Table):
    """``[stop]``: when the run ends early, and how strict it is about its data."""

    on_breakdown: bool = True  # the monitored voltage collapses with a current spike: end the run
    current_trip: Annotated[float, Field(gt=0, le=1.0, allow_inf_nan=False)] = 35e-3  # A
    laser_invalid_streak: Annotated[Whole, Field(ge=1, le=1_000_000)] = 25  # readings
    # how far the voltage monitor may depart from the command, and how long after a change it may: capped,
    # so that neither can hide a wrong gain (a bench claiming 500 V/V for a 1000 V/V amplifier doubles the
    # output) or an amplifier trip for longer than the cap
    monitor_tolerance: Annotated[float, Field(gt=0, le=0.2, allow_inf_nan=False)] = 0.05  # of the command
    settle_time: Annotated[float, Field(ge=0, le=0.5, allow_inf_nan=False)] = 0.02  # s
    laser_link_streak: Annotated[Whole, Field(ge=1, le=1_000_000)] = 10  # readings
    min_valid_fraction: Annotated[float, Field(ge=0, le=1.0, allow_inf_nan=False)] = 0.5
    prompt_timeout: Annotated[float, Field(gt=0, le=86400.0, allow_inf_nan=False)] = 600.0  # s


class Staircase(Table):
    mode: Literal["staircase"] = "staircase"
    start_voltage: NonNegative  # V
    stop_voltage: Positive  # V
    step: Positive  # V
    dwell: Seconds  # s at each level
    samples_per_step: Annotated[Whole, Field(ge=1, le=MAX_SAMPLES)]
    baseline: Annotated[float, Field(gt=0, le=3600, allow_inf_nan=False)] = 1.0  # s at 0 V: the laser zero


class Continuous(Table):
    mode: Literal["continuous"]
    start_voltage: NonNegative  # V
    stop_voltage: Positive  # V
    rate: Positive  # V/s
    sample_rate: Rate  # Hz
    baseline: Annotated[float, Field(gt=0, le=3600, allow_inf_nan=False)] = 1.0  # s


def mode(v: object) -> object:
    """The ramp's tag: ``mode``, "staircase" when left out."""
    return v.get("mode", "staircase") if isinstance(v, dict) else "staircase"


Ramp = Annotated[Union[Annotated[Staircase, Tag("staircase")], Annotated[Continuous, Tag("continuous")]],
                 Discriminator(mode)]


class LaserPosition(Table):
    from_voltage: NonNegative  # V: from this level on, the spot is at ``distance``
    distance: Positive  # m from the clamp
    distance_sigma: Annotated[float, Field(gt=0, le=0.01, allow_inf_nan=False)] = 0.2e-3  # m: how well it is known


class RampFile(Table):
    protocol: Head
    ramp: Ramp
    laser_positions: list[LaserPosition] = Field(default_factory=list, max_length=100)
    stop: Stop = Stop()


class Drive(Table):
    low_voltage: NonNegative  # V
    high_voltage: Positive  # V
    frequencies: Annotated[list[Annotated[float, Field(gt=0, le=1e5, allow_inf_nan=False)]],
                           Field(min_length=1, max_length=1000)]  # Hz
    cycles: Annotated[Whole, Field(ge=1, le=MAX_SAMPLES)] | None = None  # per frequency ...
    duration: Seconds | None = None  # ... or s per frequency
    settle_time: Annotated[float, Field(ge=0, le=3600, allow_inf_nan=False)] = 1.0  # s before recording
    rest_time: Annotated[float, Field(ge=0, le=3600, allow_inf_nan=False)] = 1.0  # s at 0 V between
    sample_rate: Rate = 200.0  # Hz


class DriveFile(Table):
    protocol: Head
    drive: Drive
    stop: Stop = Stop()


class Hold(Table):
    voltages: Annotated[list[NonNegative], Field(min_length=1, max_length=1000)]  # V
    hold: Seconds  # s at each voltage
    rest: Annotated[float, Field(ge=0, le=MAX_DURATION, allow_inf_nan=False)] = 2.0  # s at 0 V after each
    sample_rate: Rate = 50.0  # Hz


class HoldFile(Table):
    protocol: Head
    hold: Hold
    stop: Stop = Stop()


FILES: dict[str, type[Table]] = {"bending_ramp": RampFile, "sinusoid": DriveFile, "step_hold": HoldFile}
TAGS = ("staircase", "continuous")  # left out of a problem's path
