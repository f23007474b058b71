"""The dead-man's switch: a separate process that makes the source safe when the run stops answering.

Started by :class:`lab.guard.Guard` when a hardware bench is armed, in isolated mode from this
package's own directory (never from the working directory, so a user's ``lab.py`` cannot stand in
for it), with its imports done and the source's connection tested before it says ``ready``.

While the run is energised it sends ``beat`` lines on the watchdog's stdin at 20 Hz and the
watchdog answers ``ack`` (so the run can tell a dead or stopped watchdog). The watchdog trips when

- no beat arrives for ``timeout`` seconds (a run that is hung, deadlocked or stopped), or
- the pipe closes without ``done`` (the run process died, even with SIGKILL).

A trip latches: the watchdog says ``tripped <reason>`` to the run, ends the run process (SIGKILL:
a stopped or hung process still holds its instruments, and must never resume commanding them),
then applies the safe state on a fresh connection (generator: output off and 0 V; DAQ: 0 V on the
AO line) without waiting for the run's exit (it is reaped after), retrying with back-off
for ``window`` seconds and then every :data:`SLOW_RETRY` seconds until it is confirmed: it never
gives up while it holds a dead run's rig, unless a person releases it (``lab rig release``: SIGTERM
to its pid, which its log names). Everything it does goes, with times, to the log file beside the run file
(``<run>.watchdog.log``).
"""

from __future__ import annotations

import json
import os
import queue
import signal
import sys
import threading
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Callable

EOF = b""
SLOW_RETRY = 2.0  # s between attempts at the safe state once the fast retries are over


class Log:
    """Append-only log, one line per event, flushed at once (it must survive whatever follows)."""

    def __init__(self, path: str | None):
        self._f = None
        if path:
            try:
                self._f = open(path, "a", encoding="utf-8", buffering=1)
            except OSError:
                self._f = None

    def __call__(self, message: str) -> None:
        line = f"{datetime.now(timezone.utc).isoformat(timespec='milliseconds')} watchdog[{os.getpid()}]: {message}"
        if self._f is not None:
            try:
                self._f.write(line + "\n")
                return
            except OSError:
                pass
        try:
            sys.stderr.write(line + "\n")
            sys.stderr.flush()
        except (OSError, ValueError):
            pass




def make_safe(safe: Callable[[], list[str]], log: Log, window: float, first_delay: float = 0.02,
              slow: float = SLOW_RETRY, give_up: Callable[[], bool] = lambda: False) -> bool:
    """Apply the safe state on fresh connections: with back-off for ``window`` seconds, then every
    ``slow`` seconds for as long as it takes (a generator that reboots, a switch that restarts). It
    stops only once the safe state is confirmed, or when ``give_up()`` says a person released the rig."""
    t0 = time.monotonic()
    delay, attempt, patient = first_delay, 0, False
    while True:
        attempt += 1
        try:
            failed = safe()
            if not failed:
                log(f"safe state confirmed (attempt {attempt}, {time.monotonic() - t0:.3f} s after the trip)")
                return True
            log(f"attempt {attempt}: safe state incomplete: {'; '.join(failed)}")
        except Exception as exc:  # noqa: BLE001 - the last line of defence keeps trying
            log(f"attempt {attempt}: {type(exc).__name__}: {exc}")
        if give_up():
            log(f"RELEASED BY A PERSON after {attempt} attempts over {time.monotonic() - t0:.1f} s: "
                "SAFE STATE NOT CONFIRMED")
            return False
        if not patient and time.monotonic() + delay > t0 + window:
            patient = True
            log(f"still not safe after {window:g} s: retrying every {slow:g} s until it is, holding the rig "
                f"(lab rig release, or SIGTERM to pid {os.getpid()}, stops this)")
        time.sleep(slow if patient else delay)
        delay = min(2 * delay, 0.2)


def _kill_run(run_pid: int, log: Log) -> None:
    """SIGKILL the run if it is still alive (it never commands again once the signal is sent).

    The watchdog is the run's child: while ``getppid()`` is the run, the run has not exited; once it
    has, the watchdog is re-parented, so a recycled pid is never signalled.
    """
    if os.getppid() == run_pid:
        try:
            os.kill(run_pid, signal.SIGKILL if hasattr(signal, "SIGKILL") else signal.SIGTERM)
            log(f"run process {run_pid} killed")
        except OSError as exc:
            log(f"could not kill the run process {run_pid}: {exc}")


def _reap_run(run_pid: int, log: Log) -> None:
    """Wait (≤ 1 s) until the killed run has exited: after the safe state, which must not wait for it."""
    end = time.monotonic() + 1.0
    while os.name == "posix" and os.getppid() == run_pid and time.monotonic() < end:
        time.sleep(0.002)
    if os.name == "posix" and os.getppid() == run_pid:
        log(f"run process {run_pid} has not exited 1 s after SIGKILL")


def _with_enable(safe: Callable[[], list[str]], enable: dict) -> Callable[[], list[str]]:
    """The safe state with the HV enable line driven low on a fresh task before the source's. NI-DAQmx is
    checked here, at start-up: a watchdog that could not lower the line refuses to start, and so the run
    refuses to arm."""
    from drivers.daq import import_nidaqmx  # inside the isolated interpreter, after start-up
    from drivers.enable_line import NidaqmxEnable

    import_nidaqmx(enable["device"])

    def both() -> list[str]:
        return NidaqmxEnable.fresh_disable(enable["device"], enable["line"]) + safe()
    return both


def _hold_locks(fds: list[int], log: Log) -> None:
    """Say in each inherited lock file that this watchdog now holds the rig (a refused run names it)."""
    from lab.locks import claim  # inside the isolated interpreter, after start-up

    for fd in fds:
        try:
            claim(fd, role="watchdog")
        except OSError as exc:
            log(f"could not record the watchdog as the lock's holder: {exc}")


def _stamp(path: str | None, reason: str, safe: bool, log: Log) -> None:
    """Write the ending of the run it ended into the run's reserved sidecar (the run file's own status
    stays `running`: its writer is dead, and readers take the sidecar for such a file)."""
    if not path:
        return
    from lab.recorder import write_sidecar  # inside the isolated interpreter, after the safe state

    record = {"status": "interrupted", "stop_kind": "watchdog",
              "reason": f"the watchdog ended the run: {reason}; safe state "
                        + ("confirmed by the watchdog" if safe else "NOT CONFIRMED")
                        + "; samples up to the last flush are in the file",
              "end_time": datetime.now(timezone.utc).isoformat(timespec="milliseconds")}
    try:
        write_sidecar(Path(path), record)
        log(f"ending written to {path}")
    except OSError as exc:
        log(f"could not write the ending to {path}: {exc}")


def _read_lines(stream, q: queue.Queue) -> None:
    while True:
        try:
            line = stream.readline()
        except (OSError, ValueError):
            line = EOF
        q.put(line.strip() if line else EOF)
        if not line:
            return


def _say(message: str) -> None:
    try:
        sys.stdout.write(message + "\n")
        sys.stdout.flush()
    except (OSError, ValueError):
        pass


def main(argv: list[str]) -> int:
    spec = json.loads(argv[0])
    log = Log(spec.get("log"))
    timeout, window, run_pid = float(spec["timeout"]), float(spec["window"]), int(spec["run_pid"])
    try:
        from lab.sources import KINDS  # after start-up, inside the isolated interpreter

        test, safe = KINDS[spec["source"]["kind"]].fresh_safe(spec["source"])
        if (enable := spec["source"].get("enable")) is not None:  # HV disabled first, then the source
            safe = _with_enable(safe, enable)
        test()
    except Exception as exc:  # noqa: BLE001 - the run refuses to arm, and says why
        log(f"not started: {type(exc).__name__}: {exc}")  # before saying so: the run ends us on hearing it
        _say(f"error {type(exc).__name__}: {exc}")
        return 3
    q: queue.Queue = queue.Queue()
    threading.Thread(target=_read_lines, args=(sys.stdin.buffer, q), daemon=True).start()
    released = threading.Event()  # SIGTERM: a person releases the rig
    if hasattr(signal, "SIGTERM"):
        signal.signal(signal.SIGTERM, lambda *_: released.set())
    log(f"armed for run process {run_pid}: heartbeat timeout {timeout:g} s, source {spec['source']}")
    _say(f"ready {Path(__file__).resolve()}")
    last = time.monotonic()
    while True:
        try:
            msg = q.get(timeout=min(0.01, timeout / 10))
        except queue.Empty:
            msg = None
        now = time.monotonic()
        if msg == b"beat":
            last = now
            _say("ack")
            continue
        if msg == b"done":
            log("released: the run made the bench safe itself")
            return 0
        if msg == EOF:
            reason = "the run's pipe closed without a release (the run process died)"
        elif now - last > timeout:
            reason = f"no heartbeat for {now - last:.3f} s (timeout {timeout:g} s): the run is hung or stopped"
        else:
            continue
        log(f"TRIP: {reason}")
        _say(f"tripped {reason}")
        _kill_run(run_pid, log)
        _hold_locks(list(spec.get("lock_fds", [])), log)
        safe_now = make_safe(safe, log, window, give_up=released.is_set)
        _reap_run(run_pid, log)
        _stamp(spec.get("ending"), reason, safe_now, log)
        return 0 if safe_now else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
