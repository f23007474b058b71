"""Interlocks and stop criteria: the reasons a run ends early.

:meth:`InterlockMonitor.check` runs on every sample (laser and monitors);
:meth:`InterlockMonitor.check_monitors` also runs between samples, at the engine's interlock rate
(≥ 20 Hz), during holds, waits and operator prompts, wherever the bench has monitors.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from protocols.model import StopCriteria
from protocols.plan import Segment

from .reading import Reading

ENERGISED = 200.0  # V: below this command a collapse of the monitor means nothing
# s the output and its monitor may trail a waveform's command: the amplifier slews into the film's
# capacitance at its current limit, and the monitor has a bandwidth of its own, which no source found
# states for the 10/40A (an assumption, like the monitor scales: a commissioning check to add)
MONITOR_LAG = 2e-3
MIN_APART = 1e-4  # s: two readings closer than this are one observation


class Interlock(Exception):
    """A run must stop. ``expected``: the protocol asked to end there (breakdown on a ramp).
    ``failure``: the measurement chain failed (the run ends ``failed``, not ``aborted``)."""

    def __init__(self, kind: str, message: str, expected: bool = False, failure: bool = False):
        super().__init__(message)
        self.kind = kind
        self.expected = expected
        self.failure = failure


@dataclass
class InterlockMonitor:
    stop: StopCriteria
    invalid_streak: int = 0  # consecutive no-target / over-range readings
    link_streak: int = 0  # consecutive readings lost on the link (timeouts, garbled or dropped replies)
    valid: int = 0
    readings: int = 0
    recent: deque = field(default_factory=deque)  # (time in segment, monitor) over the last cycle
    confirmed: bool = False  # the voltage monitor has followed an energised command in this run
    collapse_seen: int = 0  # consecutive monitor readings with the output collapsed
    _collapse_at: float = -math.inf  # time in the segment of the last collapsed reading counted

    def check(self, seg: Segment, command: float, r: Reading, since_change: float,
              earlier: float | None = None) -> None:
        """One sample. ``since_change``: seconds since the level (or waveform) last changed;
        ``earlier``: the command MONITOR_LAG before (a waveform's monitor may trail it: between the two
        is followed)."""
        s = self.stop
        self.readings += 1
        if r.laser_link_error:
            self.link_streak += 1
            if self.link_streak >= s.laser_link_streak:
                raise Interlock("laser_link", f"laser link failing: {self.link_streak} consecutive readings lost "
                                "(timeouts, garbled or dropped replies)", failure=True)
        else:
            self.link_streak = 0
        if r.laser.ok:
            self.valid += 1
            self.invalid_streak = 0
        elif not r.laser_link_error:
            self.invalid_streak += 1
            if self.invalid_streak >= s.laser_invalid_streak:
                raise Interlock("laser_lost", f"laser lost: {self.invalid_streak} consecutive readings "
                                f"{r.laser.state.value} at {command / 1e3:.4g} kV", expected=True)
        self.check_monitors(seg, command, r.voltage_monitor, r.current_monitor, since_change, earlier)

    def valid_fraction_problem(self, stopped_on_laser: bool) -> str | None:
        """Why the run's laser data fall short of the protocol's ``min_valid_fraction``, or None.

        A run stopped by the invalid streak (the spot walked off the actuator) is judged on the
        readings before that streak."""
        n = self.readings - (self.invalid_streak if stopped_on_laser else 0)
        if n <= 0 or self.valid >= self.stop.min_valid_fraction * n:
            return None
        return (f"only {self.valid} of {n} laser readings valid ({self.valid / n:.0%}; the protocol's "
                f"stop.min_valid_fraction is {self.stop.min_valid_fraction:g})")

    def check_monitors(self, seg: Segment, command: float, vm: float, im: float, since_change: float,
                       earlier: float | None = None) -> None:
        """Breakdown, amplifier trip, current trip and monitor departure from one monitor reading
        (``earlier``: as in :meth:`check`)."""
        s = self.stop
        if math.isnan(vm) or math.isnan(im):
            return
        collapsed = command > ENERGISED and since_change > s.settle_time and vm < 0.5 * command
        if seg.kind == "sine":  # compare the monitor's peak over the last cycle, not instants
            self.recent.append((since_change, vm))
            while self.recent and self.recent[0][0] < since_change - 1.0 / seg.freq:
                self.recent.popleft()
            span = self.recent[-1][0] - self.recent[0][0]
            full_cycle = (seg.ramp + 1.5 / seg.freq + s.settle_time < since_change
                          < seg.ramp + seg.cycles / seg.freq
                          and len(self.recent) >= 8 and span >= 0.75 / seg.freq)  # a cycle seen, not a stall
            collapsed = full_cycle and max(v for _, v in self.recent) < 0.5 * seg.high
            self.confirmed = self.confirmed or (full_cycle and not collapsed and seg.high > ENERGISED)
        collapsed = collapsed or (abs(im) > s.current_trip and command > ENERGISED and vm < 0.5 * command)
        if not collapsed:
            self.collapse_seen = 0
        elif self.collapse_seen == 0 or since_change > self._collapse_at + MIN_APART:
            self.collapse_seen += 1  # a reading at the same instant as the last one tells nothing new
            self._collapse_at = since_change
        # one reading cannot tell a breakdown from an amplifier trip (both spike): the next one can. A
        # shorted film keeps drawing the current limit while commanded; a tripped amplifier draws none.
        if self.collapse_seen >= 2:
            if abs(im) >= 0.1 * s.current_trip and not self.confirmed:
                raise Interlock("shorted", f"the output never rose in this run: the voltage monitor reads "
                                f"{vm / 1e3:.3g} kV at a command of {command / 1e3:.4g} kV, current {im * 1e3:.3g} mA: "
                                "a film shorted before the run (broken in an earlier one?) or at its first step, or a "
                                "wiring fault",
                                failure=True)
            if abs(im) >= 0.1 * s.current_trip:
                raise Interlock("breakdown", f"breakdown: the voltage monitor collapsed to {vm / 1e3:.3g} kV at a "
                                f"command of {command / 1e3:.4g} kV, current {im * 1e3:.3g} mA",
                                expected=s.on_breakdown)
            raise Interlock("output_lost", f"amplifier output lost: the voltage monitor reads {vm / 1e3:.3g} kV at "
                            f"a command of {command / 1e3:.4g} kV with no current (tripped or disabled)")
        if collapsed:
            return
        # an arbitrary waveform's steep stretch within MONITOR_LAG (a sine's drive current is judged whole)
        moving = seg.kind == "waveform" and earlier is not None and abs(command - earlier) > 50.0
        if abs(im) > s.current_trip and not moving and (seg.kind == "sine" or since_change > s.settle_time):
            # a level step charges the film at up to the amplifier's 1 ms peak rating (pre-flight checks
            # that step), and so does a waveform's steep stretch: a reading in that transient (the
            # plan's, not a fault) is not a current trip
            raise Interlock("current_trip", f"current trip: {abs(im) * 1e3:.3g} mA > {s.current_trip * 1e3:.3g} mA "
                            f"at {command / 1e3:.4g} kV")
        if seg.kind != "sine" and since_change > s.settle_time:
            lo, hi = sorted((command, command if earlier is None else earlier))  # what the monitor may show
            if not lo - s.monitor_tolerance * abs(lo) - 50.0 <= vm <= hi + s.monitor_tolerance * abs(hi) + 50.0:
                raise Interlock("monitor", f"voltage monitor {vm / 1e3:.4g} kV departs from the command "
                                f"{command / 1e3:.4g} kV by more than {s.monitor_tolerance:.0%} + 50 V")
            self.confirmed = self.confirmed or command > ENERGISED

    def new_segment(self) -> None:
        self.recent.clear()
        self.collapse_seen = 0
