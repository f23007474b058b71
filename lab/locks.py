"""One run per rig: an exclusive lock per instrument address and port.

Each key (a VISA address, a serial port, a DAQ line) maps to a lock file in the system's temporary
directory holding the holder's pid, host and start time. The lock itself is an OS file lock
(``flock`` on POSIX, ``msvcrt.locking`` on Windows), which the kernel releases when the holder
exits however it exits, so a stale file from a dead run never blocks: it is simply taken over.
The run passes its lock descriptors to the watchdog, so the rig stays locked while the watchdog
is still making a dead run's source safe.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import tempfile
import time
from pathlib import Path

from drivers.errors import SafetyError

LOCK_DIR = Path(tempfile.gettempdir()) / "springroll-lab-locks"


class RigBusy(SafetyError):
    """Another run holds one of this rig's instruments."""


def _lock_fd(fd: int) -> bool:
    if os.name == "nt":  # pragma: no cover - Windows
        import msvcrt

        try:
            msvcrt.locking(fd, msvcrt.LK_NBLCK, 1)
            return True
        except OSError:
            return False
    import fcntl

    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        return True
    except OSError:
        return False


def normalise(key: str) -> str:
    """One spelling per instrument: device paths resolved, VISA addresses upper-cased."""
    if key.startswith("/") and os.path.exists(key):
        return os.path.realpath(key)
    return key.strip().upper()


class RigLock:
    """Hold exclusive locks on ``keys`` until :meth:`release` (or the process ends)."""

    def __init__(self, keys: list[str], lock_dir: Path | None = None):
        self.dir = Path(lock_dir or LOCK_DIR)
        self.dir.mkdir(parents=True, exist_ok=True)
        self._fds: list[int] = []
        try:
            for key in sorted({normalise(k) for k in keys if k}):
                self._acquire(key)
        except BaseException:
            self.release()
            raise

    @property
    def fds(self) -> tuple[int, ...]:
        return tuple(self._fds)

    def _path(self, key: str) -> Path:
        safe = "".join(c if c.isalnum() else "_" for c in key)[-40:]
        return self.dir / f"{safe}-{hashlib.sha1(key.encode()).hexdigest()[:12]}.lock"

    def _acquire(self, key: str) -> None:
        path = self._path(key)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        if not _lock_fd(fd):
            try:
                holder = json.loads(os.pread(fd, 4096, 0).decode() or "{}") if hasattr(os, "pread") else {}
            except (OSError, ValueError):
                holder = {}
            os.close(fd)
            who = (f"pid {holder.get('pid', '?')} on {holder.get('host', '?')} since {holder.get('since', '?')}"
                   if holder else "another process")
            raise RigBusy(f"{key} is in use by another run ({who}; lock {path}): one run per rig")
        os.ftruncate(fd, 0)
        os.pwrite(fd, json.dumps({"pid": os.getpid(), "host": socket.gethostname(), "key": key,
                                  "since": time.strftime("%Y-%m-%dT%H:%M:%S")}).encode(), 0)
        self._fds.append(fd)

    def release(self) -> None:
        for fd in self._fds:
            try:
                os.close(fd)
            except OSError:
                pass
        self._fds.clear()
