"""The run engine: arm, execute the plan, record every sample, and end safe on every exit path.

The safety guarantee lives in one place, :func:`run`'s ``finally``: whatever ends the run — the
plan's end, a stop criterion, an interlock, an exception in a driver, a lost instrument, a lost
watchdog, a write error, Ctrl-C, SIGTERM, SIGHUP or any other terminating signal — the rig's safe
state (amplifier commanded to 0 V, source output off) is applied with signals deferred, and the
file is closed with the status and the reason. Signals only set a flag while a driver is talking,
so no command is cut in half; waits are interruptible.

Between samples the engine never sleeps longer than :data:`INTERLOCK_PERIOD`: each tick tells the
watchdog the run is alive and, where the bench has monitors, checks breakdown, current and the
monitor against the command, so a hold with few samples, a wait and an operator prompt are
watched at ≥ 20 Hz. The operator is asked with the output at 0 V, and a prompt times out.
"""

from __future__ import annotations

import math
import signal
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Callable, Iterator

import numpy as np

from drivers.errors import InstrumentError, InstrumentLost, SafetyError
from protocols.model import Protocol
from protocols.plan import Segment

from .acquisition import run_clocked
from .guard import WatchdogLost
from .interlocks import MONITOR_LAG, Interlock, InterlockMonitor
from .listeners import Listeners, Subscriber
from .operator import OperatorRefused
from .recorder import Recorder, RecorderError, sidecar_path
from .rig import Rig
from .schema import LASER_STATE_CODES

INTERLOCK_PERIOD = 0.05  # s: the longest the engine sleeps between ticks (interlocks at >= 20 Hz)
SOURCE_CHECK_PERIOD = 1.0  # s between error-queue and link checks while a waveform plays
LATE = 0.25  # s behind the planned sample time that is worth an event
TERMINATING = tuple(getattr(signal, n) for n in ("SIGINT", "SIGTERM", "SIGHUP", "SIGQUIT", "SIGUSR1", "SIGUSR2",
                                                  "SIGALRM", "SIGBREAK", "SIGTSTP") if hasattr(signal, n))
# SIGTSTP (Ctrl-Z) too: a run cannot be paused with high voltage on, so it ends safe and is stamped
PROMPT = Segment("level", 0.0, np.empty(0), "operator prompt at 0 V", 0.0)


class RunAborted(Exception):
    """The operator (or the system) stopped the run."""


class PromptTimeout(RunAborted):
    """The operator did not answer a prompt within the protocol's prompt_timeout."""


@dataclass
class RunResult:
    status: str  # completed, aborted, failed
    reason: str
    samples: int
    peak_command: float
    safe_state_failures: list[str]
    stop_kind: str = ""  # lab/schema.py STOP_KINDS


class _Signals:
    """Terminating signals set a flag; inside an interruptible wait they raise at once."""

    def __init__(self) -> None:
        self.received: str | None = None
        self.waiting = False
        self._old: dict = {}

    def _handler(self, signum, frame) -> None:
        self.received = signal.Signals(signum).name
        if self.waiting:
            raise RunAborted(f"interrupted by {self.received}")

    def install(self) -> None:
        if threading.current_thread() is threading.main_thread():
            for s in TERMINATING:
                self._old[s] = signal.signal(s, self._handler)

    def restore(self) -> None:
        for s, h in self._old.items():
            signal.signal(s, h)
        self._old.clear()

    def check(self) -> None:
        if self.received:
            raise RunAborted(f"interrupted by {self.received}")

    @contextmanager
    def interruptible(self) -> Iterator[None]:
        self.check()
        self.waiting = True
        try:
            yield
        finally:
            self.waiting = False

    @contextmanager
    def deferred(self) -> Iterator[None]:
        """For the safe state: a second Ctrl-C (or a SIGHUP) must not cut it short."""
        old = {}
        if threading.current_thread() is threading.main_thread():
            for s in TERMINATING:
                old[s] = signal.signal(s, lambda *_: None)
        try:
            yield
        finally:
            for s, h in old.items():
                signal.signal(s, h)


def _ending(exc: BaseException) -> tuple[str, str, str]:
    """(status, reason, stop kind — lab/schema.py STOP_KINDS) for what ended a run early."""
    if isinstance(exc, Interlock):
        if exc.failure:
            return "failed", f"interlock: {exc}", exc.kind
        return ("completed", f"stopped: {exc}", exc.kind) if exc.expected else ("aborted", f"interlock: {exc}", exc.kind)
    if isinstance(exc, KeyboardInterrupt):
        return "aborted", "interrupted by SIGINT", "interrupted"
    if isinstance(exc, (PromptTimeout, OperatorRefused)):
        return "aborted", str(exc), "operator"
    if isinstance(exc, RunAborted):
        return "aborted", str(exc), "interrupted"
    if isinstance(exc, WatchdogLost):
        return "failed", str(exc), "watchdog"
    if isinstance(exc, SafetyError):
        return "failed", f"refused: {exc}", "refused"
    if isinstance(exc, InstrumentLost):
        return "failed", f"instrument lost: {exc}", "instrument_lost"
    if isinstance(exc, InstrumentError):
        return "failed", f"instrument error: {exc}", "instrument_error"
    if isinstance(exc, RecorderError):
        return "failed", f"write error: {exc}", "write_error"
    return "failed", f"{type(exc).__name__}: {exc}", "bug"  # any bug still ends safe, and says what it was


def run(protocol: Protocol, plan: list[Segment], rig: Rig, recorder: Recorder, *, armed: bool,
        subscribers: tuple[Subscriber, ...] = ()) -> RunResult:
    """Execute ``plan`` on ``rig``; returns how the run ended. Never leaves the output energised."""
    sig = _Signals()
    sig.install()
    status, reason, kind = "failed", "did not start", "bug"
    clock = rig.clock
    stop = protocol.stop
    monitor = InterlockMonitor(stop)
    t0 = clock.now()
    tell = Listeners(subscribers, recorder, lambda: clock.now() - t0)

    def note(message: str) -> None:
        note_at(message, None)

    def wait_until(t_end: float, seg: Segment, command: Callable[[float], float], changed: float,
                   record: Callable[[], object] | None = None) -> None:
        """Sleep until clock time ``t_end`` in ticks of at most INTERLOCK_PERIOD, watching the monitors.
        ``command(t)``: the command at run time t; ``changed``: the run time it last changed;
        ``record()``: takes and records a full sample, done when an interlock acts between samples
        (so the file holds the reading that stopped the run)."""
        while True:
            rig.heartbeat()
            now = clock.now()
            if now >= t_end:
                return
            deadline = rig.next_deadline()  # a level's piece to re-arm as soon as it has ended
            nap = min(t_end - now, INTERLOCK_PERIOD, math.inf if deadline is None else max(0.0, deadline - now))
            with sig.interruptible():
                clock.sleep(nap)
            sig.check()
            rig.heartbeat()  # a piece that has just ended is re-armed before the monitors are judged
            if rig.has_monitors:
                vm, im = rig.read_monitors()
                t = clock.now() - t0
                try:
                    monitor.check_monitors(seg, float(command(t)), vm, im, since(t, changed),
                                           float(command(t - MONITOR_LAG)))
                except Interlock:
                    if record is not None:
                        record()
                    raise

    def since(t: float, changed: float) -> float:
        """Seconds since the output last changed: by the plan, or by the source re-arming a piece."""
        return t - max(changed, rig.source_changed_at() - t0)

    def ask_operator(seg: Segment) -> None:
        """The operator moves the spot, with the output at 0 V; monitored where the bench can, timed out."""
        asked = clock.now() - t0
        note(f"operator: move the laser spot to {seg.laser_distance * 1e3:.4g} mm from the clamp")
        rig.operator.ask(seg.laser_distance)
        deadline = clock.now() + stop.prompt_timeout
        while not rig.operator.answered():
            if clock.now() >= deadline:
                raise PromptTimeout(f"the operator did not confirm the laser move within "
                                    f"{stop.prompt_timeout:g} s (stop.prompt_timeout)")
            wait_until(min(clock.now() + INTERLOCK_PERIOD, deadline), PROMPT, lambda t: 0.0, asked)
        note(f"laser at {seg.laser_distance * 1e3:.4g} mm")

    def note_at(message: str, t: float | None) -> None:
        t = clock.now() - t0 if t is None else t
        recorder.event(t, message)
        tell(lambda s: s.on_event(t, message))

    stopped_on_laser = False
    try:
        rig.arm(confirmed=armed, log_path=recorder.path.with_name(recorder.path.name + ".watchdog.log"),
                ending_path=sidecar_path(recorder.path))
        t0 = clock.now()
        recorder.mark_time_zero()
        note("armed" + (f" (watchdog pid {rig.guard.pid})" if rig.guard is not None else ""))
        if rig.acquisition is not None:  # every sample on the DAQ's clock, in blocks
            run_clocked(plan, rig, recorder, monitor, note_at, sig, tell, t0, ask_operator)
            plan = []
        t_seg = 0.0  # planned start of the segment, s from the run's start
        distance = math.nan
        for i, seg in enumerate(plan):
            sig.check()
            if seg.move_laser and seg.laser_distance is not None:
                if i > 0:
                    rig.set_level(0.0)
                    note("output to 0 V for the operator")
                ask_operator(seg)
                t_seg = max(t_seg, clock.now() - t0)  # the operator's time is not the segment's
            if seg.laser_distance is not None:
                distance = seg.laser_distance
            note(f"segment {i}: {seg.label}")
            if seg.kind == "level":
                rig.set_level(seg.level)
            else:
                rig.start_segment(seg)
            started = clock.now() - t0
            t_seg = max(t_seg, started)  # the segment runs from its trigger (an upload takes real time)
            monitor.new_segment()
            seg_start = t_seg

            def command(t: float, seg=seg, seg_start=seg_start) -> float:  # at run time t, read now
                v = float(seg.command(t - seg_start))
                return v * rig.level_fraction() if seg.kind == "level" else v  # a piece's edges
            def take(i=i, command=command, distance=distance, planned=math.nan):
                r = rig.read()
                t = clock.now() - t0
                cmd = command(t)
                sample = dict(time=t, time_planned=planned, voltage_command=cmd, voltage_monitor=r.voltage_monitor,
                              current_monitor=r.current_monitor,
                              displacement=r.laser.value if r.laser.ok else math.nan,
                              laser_distance=distance, laser_state=LASER_STATE_CODES[r.laser.state.value], segment=i)
                recorder.append(**sample)
                tell(lambda s: s.on_sample(sample))
                return t, cmd, r
            next_check = started + SOURCE_CHECK_PERIOD
            late_noted = False
            seg_end = t0 + t_seg + seg.duration
            for k, ts in enumerate(seg.sample_times):
                due = t0 + t_seg + ts
                wait_until(due, seg, command, started, take)
                sig.check()
                if clock.now() > seg_end + 1e-9 and ts < seg.duration:  # behind: the segment ends on the clock
                    note(f"segment {i}: {seg.sample_times.size - k} of {seg.sample_times.size} planned samples "
                         "skipped: sampling fell behind and the segment ended on the clock")
                    break
                if not late_noted and clock.now() - due > LATE:
                    late_noted = True
                    note(f"sampling behind the plan by {clock.now() - due:.3g} s in segment {i}")
                t, cmd, r = take(planned=t_seg + ts)
                monitor.check(seg, cmd, r, since(t, started), float(command(t - MONITOR_LAG)))
                if seg.kind != "level" and t >= next_check:
                    rig.check_source()
                    next_check = t + SOURCE_CHECK_PERIOD
            wait_until(t0 + t_seg + seg.duration, seg, command, started, take)
            if seg.kind != "level":
                rig.check_source()
            t_seg += seg.duration
        status, reason, kind = "completed", "protocol finished", "protocol_finished"
    except BaseException as exc:  # noqa: BLE001 - every ending is classified; the finally makes it safe
        status, reason, kind = _ending(exc)
        stopped_on_laser = isinstance(exc, Interlock) and exc.kind == "laser_lost"
        if not isinstance(exc, Exception) and not isinstance(exc, KeyboardInterrupt):
            raise
    finally:
        with sig.deferred():
            failures = rig.safe_state()
            if status == "completed":
                short = monitor.valid_fraction_problem(stopped_on_laser)
                if short:
                    status, reason, kind = "failed", f"{reason}; {short}", "too_few_valid"
            if failures:
                status = "failed"
                reason += "; SAFE STATE NOT CONFIRMED: " + "; ".join(failures)
            said = f"safe state: {'confirmed' if not failures else 'NOT confirmed'}"
            t_end = clock.now() - t0
            recorder.event(t_end, said)
            recorder.close(status, reason, kind)  # the ending is on disk before anyone is told
            tell(lambda s: s.on_event(t_end, said))
        sig.restore()
    return RunResult(status, reason, recorder.count, recorder.peak_command, failures, kind)
