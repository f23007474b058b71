"""Fault injection settings shared by the simulators (set in the bench file's [sim.faults])."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, Mapping


@dataclass
class Faults:
    """What goes wrong on the simulated bench, and when (times on the bench clock, seconds)."""

    serial_garble_rate: float = 0.0  # probability a laser reply has a corrupted byte
    serial_drop_rate: float = 0.0  # probability a laser reply loses its terminator
    serial_timeout_rate: float = 0.0  # probability the controller does not answer
    laser_disconnect_at: float | None = None  # the laser's port vanishes at this time
    laser_invalid: list[tuple[float, float]] = field(default_factory=list)  # (start, duration): XXXXXXXX
    laser_over_range: list[tuple[float, float]] = field(default_factory=list)  # (start, duration): +FFFFFFF
    visa_error_at: float | None = None  # the generator queues a SCPI error at this time
    generator_disconnect_at: float | None = None  # the generator drops its connection once at this time
    daq_disconnect_at: float | None = None  # the DAQ (as the source) is gone from this time; its line holds
    daq_overflow_at: float | None = None  # the DAQ's AI buffer overflows at this time (the next read fails)
    breakdown_voltage: float | None = None  # V: breakdown here instead of near the model's failure
    overcurrent_at: float | None = None  # the amplifier trips on overcurrent at this time
    meter_slow_read: float | None = None  # the meter's n-th READ? (counted from 1) answers late ...
    meter_slow_reply: float = 1.5  # ... by this many seconds (inside its 2 s VISA timeout)
    # what commissioning must catch, each a behaviour no manual rules out (lab/commission.py):
    generator_idle_at_offset: bool = False  # an armed burst rests at its offset, not its start phase
    generator_late_off: bool = False  # OUTP OFF during a burst takes effect only at the burst's end
    meter_swapped: bool = False  # the monitors' voltage and current channels are swapped

    FLAGS = ("generator_idle_at_offset", "generator_late_off", "meter_swapped")

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any], where: str = "sim.faults") -> "Faults":
        known = {f.name for f in fields(cls)}
        for k in data:
            if k not in known:
                raise ValueError(f"{where}.{k}: unknown fault (known: {', '.join(sorted(known))})")
        out = cls()
        for k, v in data.items():
            if k in cls.FLAGS:
                if not isinstance(v, bool):
                    raise ValueError(f"{where}.{k}: true or false, got {v!r}")
            elif k.endswith("_rate"):
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0 <= v <= 1:
                    raise ValueError(f"{where}.{k}: a probability in [0, 1], got {v!r}")
                v = float(v)
            elif k in ("laser_invalid", "laser_over_range"):
                try:
                    v = [(float(a), float(b)) for a, b in v]
                except (TypeError, ValueError):
                    raise ValueError(f"{where}.{k}: a list of [start, duration] pairs in seconds") from None
                if any(b < 0 for _, b in v):
                    raise ValueError(f"{where}.{k}: durations must be >= 0")
            elif v is not None:
                if isinstance(v, bool) or not isinstance(v, (int, float)) or v < 0:
                    raise ValueError(f"{where}.{k}: a time or voltage >= 0, got {v!r}")
                v = float(v)
            setattr(out, k, v)
        return out

    @staticmethod
    def active(windows: list[tuple[float, float]], t: float) -> bool:
        return any(a <= t < a + b for a, b in windows)
