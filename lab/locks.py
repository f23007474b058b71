"""One run per rig: an exclusive lock per instrument, keyed by what the instrument is, not its spelling.

Each key maps to a lock file in one fixed folder that every user of the PC shares (never the user's
``TMPDIR``, which another user or another shell may set differently): ``/tmp/springroll-lab-locks``
on POSIX, ``%ProgramData%\\springroll-lab\\locks`` on Windows. A file holds its holder's pid, role,
host and start time. The lock itself is an OS file lock (``flock`` on POSIX, ``msvcrt.locking`` on
Windows), which the kernel releases when the holder exits however it exits, so a stale file from a
dead run never blocks. The run passes its lock descriptors to the watchdog, which records itself as
the holder when it trips, so the rig stays locked while a dead run's source is being made safe.

Keys (:func:`normalise`): a network instrument is its resolved IP address, whatever the port or
protocol (raw socket, VXI-11, HiSLIP: one instrument answers on all of them), so ``localhost``,
``127.1``, an integer IP and ``TCPIP1::`` are the same; a USB instrument its vendor, product and
serial; a serial port its device number (symlinks and bind mounts included); pyserial's ``spy://``
and ``alt://`` wrappers are unwrapped and ``socket://``/``rfc2217://`` resolved like network
instruments; any other URL is refused. Once opened, each instrument is locked by its ``*IDN?``
identity too (:func:`identity_key`), so another address of the same unit is refused.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import socket
import stat
import time
from pathlib import Path
from urllib.parse import urlsplit

from drivers.errors import SafetyError


def lock_dir() -> Path:
    """The one folder every user's runs lock in (not TMPDIR)."""
    if os.name == "nt":  # pragma: no cover - Windows
        return Path(os.environ.get("ProgramData", r"C:\ProgramData")) / "springroll-lab" / "locks"
    return Path("/tmp/springroll-lab-locks")


LOCK_DIR = lock_dir()


class RigBusy(SafetyError):
    """Another run holds one of this rig's instruments."""


class UnlockableAddress(SafetyError):
    """An instrument address whose identity cannot be told, so one run per rig cannot be enforced."""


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


def _ip(host: str) -> str:
    """The address a host name resolves to (``localhost``, ``127.1``, ``2130706433`` all to 127.0.0.1)."""
    try:
        return socket.getaddrinfo(host.strip("[]"), None)[0][4][0]
    except (OSError, UnicodeError):
        return host.strip().lower()


def _device(path: str) -> str:
    """A serial device by its device number (a symlink or a bind mount is the same device)."""
    try:
        st = os.stat(path)
    except OSError:
        return "path:" + os.path.normcase(os.path.abspath(path))
    if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode):
        return f"dev:{os.major(st.st_rdev)}:{os.minor(st.st_rdev)}" if hasattr(os, "major") else f"dev:{st.st_rdev}"
    return "path:" + os.path.realpath(path)


VISA_TCPIP = re.compile(r"^TCPIP\d*::([^:]+|\[[^\]]+\])::", re.I)
VISA_USB = re.compile(r"^USB\d*::(0x[0-9a-f]+|\d+)::(0x[0-9a-f]+|\d+)::([^:]+)", re.I)
VISA_GPIB = re.compile(r"^GPIB(\d*)::(\d+)", re.I)
VISA_ASRL = re.compile(r"^ASRL(.+?)(::INSTR)?$", re.I)


def normalise(key: str) -> str:
    """One key per instrument, however its address is spelled (raises UnlockableAddress)."""
    k = key.strip()
    if k.lower().startswith("daq:"):
        return "daq:" + k[4:].upper()
    if m := VISA_TCPIP.match(k):
        port = re.match(r"^TCPIP\d*::[^:]+::0*(\d+)::SOCKET$", k, re.I)
        return f"host:{_ip(m.group(1))}" + (f":{int(port.group(1))}" if port else "")
    if m := VISA_USB.match(k):
        return f"usb:{int(m.group(1), 0):04x}:{int(m.group(2), 0):04x}:{m.group(3).upper()}"
    if m := VISA_GPIB.match(k):
        return f"gpib:{int(m.group(1) or 0)}:{int(m.group(2))}"
    if m := VISA_ASRL.match(k):
        port = m.group(1)
        return normalise(f"COM{port}" if port.isdigit() and os.name == "nt" else port)
    if "://" in k:
        return _url(k)
    if os.name == "nt" or re.match(r"^COM\d+$", k, re.I):
        return "port:" + k.upper().removeprefix("\\\\.\\")
    return _device(k)


def _url(url: str) -> str:
    """pyserial URLs: wrappers unwrapped, network ones resolved, the rest refused."""
    scheme = url.split("://", 1)[0].lower()
    if scheme in ("spy", "alt"):
        inner = url.split("://", 1)[1].split("?", 1)[0]
        return normalise(inner)
    if scheme in ("socket", "rfc2217"):
        u = urlsplit(url)
        return f"host:{_ip(u.hostname or '')}:{u.port}"
    raise UnlockableAddress(f"{url}: a {scheme}:// port cannot be told apart from another spelling of the same "
                            "device, so one run per rig cannot be enforced: give the device path or a socket:// URL")


def identity_key(idn: str) -> str | None:
    """An instrument by its ``*IDN?`` manufacturer, model and serial (None if it gives no serial)."""
    parts = [p.strip().upper() for p in idn.split(",")]
    if len(parts) < 3 or not parts[2] or parts[2] in ("0", "N/A"):
        return None
    return "idn:" + ",".join(parts[:3])


def claim(fd: int, role: str = "run") -> None:
    """Write who holds the lock behind ``fd`` (the holder's pid, role, host and start time)."""
    text = json.dumps({"pid": os.getpid(), "role": role, "host": socket.gethostname(),
                       "since": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}).encode()
    os.ftruncate(fd, 0)
    os.lseek(fd, 0, os.SEEK_SET)
    os.write(fd, text)


def holder(path: Path) -> dict:
    """What a lock file says of its holder ({} if nothing readable)."""
    try:
        return json.loads(path.read_text(encoding="utf-8") or "{}")
    except (OSError, ValueError):
        return {}


def holders(keys: list[str], lock_dir: Path | None = None) -> list[tuple[str, dict]]:
    """Each of ``keys`` that some process holds now, with what its lock file says of the holder. A
    free lock is probed by taking it for an instant (a run starting at that instant is refused)."""
    probe = RigLock([], lock_dir)
    held = []
    for key in sorted({normalise(k) for k in keys if k}):
        path = probe.path(key)
        if not path.exists():
            continue
        fd = os.open(path, os.O_RDWR)
        try:
            if _lock_fd(fd):
                continue  # free (closing the descriptor releases the instant's lock)
            held.append((key, holder(path)))
        finally:
            os.close(fd)
    return held


class RigLock:
    """Hold exclusive locks on ``keys`` until :meth:`release` (or the process ends)."""

    def __init__(self, keys: list[str], lock_dir: Path | None = None):
        self.dir = Path(lock_dir or LOCK_DIR)
        self._fds: list[int] = []
        self._keys: set[str] = set()
        try:
            self._make_dir()
            for key in sorted({normalise(k) for k in keys if k}):
                self.add(key)
        except BaseException:
            self.release()
            raise

    def _make_dir(self) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        if os.name == "posix":
            try:  # shared by every user of the PC: world-writable, sticky (as /tmp itself)
                os.chmod(self.dir, 0o1777)
            except OSError:
                pass  # made by another user: it already has its mode

    @property
    def fds(self) -> tuple[int, ...]:
        return tuple(self._fds)

    def path(self, key: str) -> Path:
        safe = "".join(c if c.isalnum() else "_" for c in key)[-40:]
        return self.dir / f"{safe}-{hashlib.sha1(key.encode()).hexdigest()[:12]}.lock"

    def add(self, key: str) -> None:
        """Lock one more (already normalised) key; RigBusy if another run holds it."""
        if key in self._keys:
            return
        path = self.path(key)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o666)
        if hasattr(os, "fchmod"):  # POSIX (Windows has no modes to widen)
            try:
                os.fchmod(fd, 0o666)  # another user's run must be able to open it to find it held
            except OSError:
                pass
        if not _lock_fd(fd):
            os.close(fd)
            h = holder(path)
            who = (f"{h.get('role', 'run')} pid {h.get('pid', '?')} on {h.get('host', '?')} since {h.get('since', '?')}"
                   if h else "another process")
            raise RigBusy(f"{key} is in use by another run ({who}; lock {path}): one run per rig")
        claim(fd)
        self._fds.append(fd)
        self._keys.add(key)

    def release(self) -> None:
        for fd in self._fds:
            try:
                os.close(fd)
            except OSError:
                pass
        self._fds.clear()
        self._keys.clear()
