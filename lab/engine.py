"""The run engine: arm, execute the plan, record every sample, and end safe on every exit path.

The safety guarantee lives in one place, :func:`run`'s ``finally``: whatever ends the run — the
plan's end, a stop criterion, an interlock, an exception in a driver, a lost instrument, Ctrl-C or
SIGTERM — the rig's safe state (amplifier commanded to 0 V, source output off) is applied with
signals deferred, and the file is closed with the status and the reason. Signals only set a flag
while a driver is talking, so no command is cut in half; waits are interruptible.
"""

from __future__ import annotations

import math
import signal
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Iterator, Protocol as TypingProtocol

from drivers.errors import InstrumentError, InstrumentLost, SafetyError
from drivers.keyence_lkg import ReadingState
from protocols.model import Protocol
from protocols.plan import Segment

from .interlocks import Interlock, InterlockMonitor
from .recorder import Recorder
from .rig import Rig
from .schema import LASER_STATE_CODES


class RunAborted(Exception):
    """The operator (or the system) stopped the run."""


@dataclass
class RunResult:
    status: str  # completed, aborted, failed
    reason: str
    samples: int
    peak_command: float
    safe_state_failures: list[str]


class Subscriber(TypingProtocol):
    def on_sample(self, sample: dict) -> None: ...
    def on_event(self, t: float, message: str) -> None: ...


class _Signals:
    """SIGINT/SIGTERM set a flag; inside an interruptible wait they raise at once."""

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
            for s in (signal.SIGINT, signal.SIGTERM):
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
        """For the safe state: a second Ctrl-C must not cut it short."""
        old = {}
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                old[s] = signal.signal(s, lambda *_: None)
        try:
            yield
        finally:
            for s, h in old.items():
                signal.signal(s, h)


def run(protocol: Protocol, plan: list[Segment], rig: Rig, recorder: Recorder, *, armed: bool,
        subscribers: tuple[Subscriber, ...] = ()) -> RunResult:
    """Execute ``plan`` on ``rig``; returns how the run ended. Never leaves the output energised."""
    sig = _Signals()
    sig.install()
    status, reason = "failed", "did not start"
    clock = rig.clock
    monitor = InterlockMonitor(protocol.stop)
    t0 = clock.now()

    def note(message: str) -> None:
        t = clock.now() - t0
        recorder.event(t, message)
        for s in subscribers:
            s.on_event(t, message)

    try:
        rig.arm(confirmed=armed)
        note("armed")
        t0 = clock.now()
        t_seg = 0.0  # planned start of the segment, s from the run's start
        distance = math.nan
        for i, seg in enumerate(plan):
            sig.check()
            if seg.move_laser and seg.laser_distance is not None:
                note(f"operator: move the laser spot to {seg.laser_distance * 1e3:.4g} mm from the clamp")
                with sig.interruptible():
                    rig.move_laser(seg.laser_distance)
                t_seg = max(t_seg, clock.now() - t0)  # the operator's time is not the segment's
                note(f"laser at {seg.laser_distance * 1e3:.4g} mm")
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
            for ts in seg.sample_times:
                wait = t0 + t_seg + ts - clock.now()
                if wait > 0:
                    with sig.interruptible():
                        clock.sleep(wait)
                sig.check()
                r = rig.read()
                t = clock.now() - t0
                cmd = float(seg.command(t - t_seg))
                sample = dict(time=t, voltage_command=cmd, voltage_monitor=r.voltage_monitor,
                              current_monitor=r.current_monitor,
                              displacement=r.laser.value if r.laser.state is ReadingState.VALID else math.nan,
                              laser_distance=distance, laser_state=LASER_STATE_CODES[r.laser.state.value], segment=i)
                recorder.append(**sample)
                for s in subscribers:
                    s.on_sample(sample)
                monitor.check(seg, cmd, r, t - started)
            end = t0 + t_seg + seg.duration - clock.now()
            if end > 0:
                with sig.interruptible():
                    clock.sleep(end)
            t_seg += seg.duration
        status, reason = "completed", "protocol finished"
    except Interlock as exc:
        status = "completed" if exc.expected else "aborted"
        reason = f"stopped: {exc}" if exc.expected else f"interlock: {exc}"
    except (KeyboardInterrupt, RunAborted) as exc:
        status, reason = "aborted", str(exc) if isinstance(exc, RunAborted) else "interrupted by SIGINT"
    except SafetyError as exc:
        status, reason = "failed", f"refused: {exc}"
    except InstrumentLost as exc:
        status, reason = "failed", f"instrument lost: {exc}"
    except InstrumentError as exc:
        status, reason = "failed", f"instrument error: {exc}"
    except Exception as exc:  # noqa: BLE001 - any bug still ends safe, and says what it was
        status, reason = "failed", f"{type(exc).__name__}: {exc}"
    finally:
        with sig.deferred():
            failures = rig.safe_state()
            if failures:
                status = "failed"
                reason += "; SAFE STATE NOT CONFIRMED: " + "; ".join(failures)
            try:
                note(f"safe state: {'confirmed' if not failures else 'NOT confirmed'}")
            finally:
                recorder.close(status, reason)
        sig.restore()
    return RunResult(status, reason, recorder.count, recorder.peak_command, failures)
