"""The run's end of the dead-man's switch: start the watchdog, prove liveness, supervise it.

:class:`Guard` starts ``lab.watchdog`` in isolated mode (``python -I``) from this package's own
directory and waits until it has imported everything and tested the source's connection; a
watchdog that does not come up refuses the arming. A heartbeat thread then sends ``beat`` at
20 Hz, but only while the run's main thread has shown progress within its stated grace
(:meth:`alive`): a deadlocked main thread, a stopped process (SIGSTOP) and a dead one all stop the
beats, and the watchdog trips after its timeout (0.4 s). The watchdog answers each beat; a
watchdog that dies, exits or stops answering for 1 s, or that trips, is *lost*, and the latch is
checked before every command (:meth:`check` raises :class:`WatchdogLost`), so the run goes to the
safe state and ends ``failed``, and never re-energises.
"""

from __future__ import annotations

import json
import os
import queue
import subprocess
import sys
import threading
import time
from pathlib import Path

from drivers.errors import SafetyError

ROOT = Path(__file__).resolve().parents[1]  # the directory that holds this package (lab/, drivers/)
BOOT = ("import sys; sys.path.insert(0, sys.argv[1]); import lab.watchdog as w; "
        "sys.exit(w.main(sys.argv[2:]))")
BEAT = 0.05  # s between heartbeats
TIMEOUT = 0.4  # s without a heartbeat before the watchdog trips
ACK_TIMEOUT = 1.0  # s of beats without an answer before the run gives the watchdog up
WINDOW = 30.0  # s of fast retries of the safe state (slow ones follow until it is confirmed)
START_TIMEOUT = 30.0  # s for the watchdog to import, test the source and say ready


class WatchdogLost(SafetyError):
    """The dead-man's switch is gone or has tripped: the run must not command anything more."""


class Guard:
    def __init__(self, source: dict, log_path: str | Path | None = None, *, timeout: float = TIMEOUT,
                 window: float = WINDOW, pass_fds: tuple[int, ...] = (), ending_path: str | Path | None = None):
        spec = {"source": source, "run_pid": os.getpid(), "timeout": timeout, "window": window,
                "log": str(log_path) if log_path else None, "ending": str(ending_path) if ending_path else None,
                "lock_fds": list(pass_fds) if os.name == "posix" else []}
        self.log_path = log_path
        self.lost: str | None = None
        self._released = False
        self._alive_until = time.monotonic() + START_TIMEOUT
        self._last_ack = self._last_sent = time.monotonic()
        self._lines: queue.Queue = queue.Queue()
        kw = {"start_new_session": True} if os.name == "posix" else {}
        self.proc = subprocess.Popen([sys.executable, "-I", "-c", BOOT, str(ROOT), json.dumps(spec)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                     pass_fds=pass_fds if os.name == "posix" else (), **kw)
        threading.Thread(target=self._read, name="watchdog-reader", daemon=True).start()
        self._await_ready()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, name="watchdog-heartbeat", daemon=True)
        self._thread.start()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def _await_ready(self) -> None:
        end = time.monotonic() + START_TIMEOUT
        while time.monotonic() < end:
            try:
                line = self._lines.get(timeout=0.1)
            except queue.Empty:
                if self.proc.poll() is not None:
                    break
                continue
            if line.startswith("ready "):
                where = Path(line[6:])
                if ROOT not in where.parents:
                    self._kill()
                    raise SafetyError(f"watchdog: started from {where}, not from {ROOT}: refusing to arm")
                self._last_ack = time.monotonic()
                return
            if line.startswith("error "):
                self._kill()
                raise SafetyError(f"watchdog could not start: {line[6:]}: refusing to arm")
        err = b""
        self._kill()
        try:
            err = self.proc.stderr.read() or b""
        except (OSError, ValueError):
            pass
        tail = err.decode("utf-8", "replace").strip().splitlines()[-1:] or ["no answer"]
        raise SafetyError(f"watchdog did not come up within {START_TIMEOUT:g} s ({tail[0]}): refusing to arm")

    def _read(self) -> None:
        for raw in iter(self.proc.stdout.readline, b""):
            line = raw.decode("utf-8", "replace").strip()
            if line == "ack":
                self._last_ack = time.monotonic()
            elif line.startswith("tripped "):
                self._lose(f"the watchdog tripped ({line[8:]})")
            else:
                self._lines.put(line)
        self._lose("the watchdog's output closed (watchdog died)")

    def _lose(self, why: str) -> None:
        if not self._released and self.lost is None:
            self.lost = why

    def _beat(self) -> None:
        while not self._stop.wait(BEAT):
            now = time.monotonic()
            if self.proc.poll() is not None:
                self._lose(f"the watchdog exited (code {self.proc.returncode})")
                return
            if now < self._alive_until:
                try:
                    self.proc.stdin.write(b"beat\n")
                    self.proc.stdin.flush()
                    self._last_sent = now
                except (OSError, ValueError):
                    self._lose("the watchdog's pipe is broken (watchdog died)")
                    return
            if self._last_sent - self._last_ack > ACK_TIMEOUT:
                self._lose(f"the watchdog stopped answering ({self._last_sent - self._last_ack:.2f} s without an ack)")

    # ---- what the run calls ----
    def alive(self, grace: float) -> None:
        """The main thread is making progress; keep beating for up to ``grace`` seconds."""
        self._alive_until = time.monotonic() + grace

    def check(self) -> None:
        """Raise if the watchdog is lost or tripped (before every command)."""
        if self.lost is not None:
            raise WatchdogLost(f"watchdog lost: {self.lost}")

    def release(self) -> None:
        """The run made the bench safe itself: stand the watchdog down."""
        lost = self.lost is not None and "tripped" not in self.lost
        self._released = True
        self._stop.set()
        if lost:  # dead, stopped or not answering: nothing to stand down, only a process to end
            self._kill()
            return
        try:
            self.proc.stdin.write(b"done\n")
            self.proc.stdin.close()
            self.proc.wait(timeout=5)
        except (OSError, ValueError, subprocess.TimeoutExpired):
            self._kill()

    def _kill(self) -> None:
        try:
            self.proc.kill()
            self.proc.wait(timeout=5)
        except (OSError, subprocess.TimeoutExpired):
            pass
