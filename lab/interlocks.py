"""Interlocks and stop criteria, checked on every sample: the reasons a run ends early."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from protocols.model import StopCriteria
from protocols.plan import Segment

from .rig import Reading


class Interlock(Exception):
    """A run must stop. ``expected``: the protocol asked to end there (breakdown on a ramp)."""

    def __init__(self, kind: str, message: str, expected: bool = False):
        super().__init__(message)
        self.kind = kind
        self.expected = expected


@dataclass
class InterlockMonitor:
    stop: StopCriteria
    invalid_streak: int = 0
    recent: deque = field(default_factory=deque)  # (time in segment, monitor) over the last cycle
    collapse_seen: int = 0  # consecutive samples with the output collapsed

    def check(self, seg: Segment, command: float, r: Reading, since_change: float) -> None:
        """``since_change``: seconds since the level (or waveform) last changed."""
        s = self.stop
        vm, im = r.voltage_monitor, r.current_monitor
        measured = not (math.isnan(vm) or math.isnan(im))
        if r.laser.ok:
            self.invalid_streak = 0
        else:
            self.invalid_streak += 1
            if self.invalid_streak >= s.laser_invalid_streak:
                raise Interlock("laser_lost", f"laser lost: {self.invalid_streak} consecutive readings "
                                f"{r.laser.state.value} at {command / 1e3:.4g} kV", expected=True)
        if not measured:
            return
        collapsed = command > 200.0 and since_change > s.settle_time and vm < 0.5 * command
        if seg.kind == "sine":  # compare the monitor's peak over the last cycle, not instants
            self.recent.append((since_change, vm))
            while self.recent and self.recent[0][0] < since_change - 1.0 / seg.freq:
                self.recent.popleft()
            full_cycle = since_change > 1.5 / seg.freq + s.settle_time and since_change < seg.cycles / seg.freq
            collapsed = full_cycle and max(v for _, v in self.recent) < 0.5 * seg.high
        collapsed = collapsed or (abs(im) > s.current_trip and command > 200.0 and vm < 0.5 * command)
        self.collapse_seen = self.collapse_seen + 1 if collapsed else 0
        # one sample cannot tell a breakdown from an amplifier trip (both spike): the next one can. A
        # shorted film keeps drawing the current limit while commanded; a tripped amplifier draws none.
        if self.collapse_seen >= 2:
            if abs(im) >= 0.1 * s.current_trip:
                raise Interlock("breakdown", f"breakdown: the voltage monitor collapsed to {vm / 1e3:.3g} kV at a "
                                f"command of {command / 1e3:.4g} kV, current {im * 1e3:.3g} mA",
                                expected=s.on_breakdown)
            raise Interlock("output_lost", f"amplifier output lost: the voltage monitor reads {vm / 1e3:.3g} kV at "
                            f"a command of {command / 1e3:.4g} kV with no current (tripped or disabled)")
        if collapsed:
            return
        if abs(im) > s.current_trip:
            raise Interlock("current_trip", f"current trip: {abs(im) * 1e3:.3g} mA > {s.current_trip * 1e3:.3g} mA "
                            f"at {command / 1e3:.4g} kV")
        if seg.kind != "sine" and since_change > s.settle_time and abs(vm - command) > s.monitor_tolerance * command + 50.0:
            raise Interlock("monitor", f"voltage monitor {vm / 1e3:.4g} kV departs from the command "
                            f"{command / 1e3:.4g} kV by more than {s.monitor_tolerance:.0%} + 50 V")

    def new_segment(self) -> None:
        self.recent.clear()
