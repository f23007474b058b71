"""An LK-G3000 controller simulator behind a pty or a TCP socket: the unchanged driver talks to it
over bytes.

``transport="pty"`` (POSIX): ``port`` is the slave device's path, opened with pyserial as any
serial port. ``transport="socket"`` (any OS): ``port`` is ``socket://127.0.0.1:<n>``, pyserial's
own URL for a raw TCP serial link (as a serial-to-Ethernet converter offers).

The pty is put in raw mode (a cooked pty turns CR into LF and echoes). A pty ignores the baud
rate, so with ``baud`` set the simulator paces itself: it answers no sooner than the command and the
reply would take on the wire (10 bits a byte). Values come from ``source()``: a displacement in
metres, None for "no target" (XXXXXXXX), or +inf/-inf for over range.
"""

from __future__ import annotations

import os
import random
import select
import socket
import threading
import time
from typing import Callable

from .faults import Faults

Source = Callable[[], tuple[float | None, float | None]]


def format_value(value: float | None, unit: float = 1e-3, decimals: int = 4, full_scale: float | None = None) -> str:
    """The controller's fixed-width field: sign + 7 characters with one decimal point."""
    if value is None:
        return "XXXXXXXX"
    x = value / unit
    width_int = 7 - 1 - decimals
    limit = 10**width_int - 10**-decimals
    if full_scale is not None:
        limit = min(limit, full_scale / unit)
    if x != x:
        return "XXXXXXXX"
    if x > limit:
        return "+FFFFFFF"
    if x < -limit:
        return "-FFFFFFF"
    return f"{'+' if x >= 0 else '-'}{abs(x):0{7}.{decimals}f}"


class KeyenceSimulator:
    """Serve LK-G commands on a pty until closed. ``port`` is the slave device's path."""

    def __init__(self, source: Source, *, baud: int | None = None, decimals: int = 4, unit: float = 1e-3,
                 full_scale: float = 0.04, faults: Faults | None = None, clock: Callable[[], float] | None = None,
                 latency: float = 0.0, seed: int = 0, spin: bool = False, transport: str = "pty"):
        self.source = source
        self.baud = baud
        self.decimals, self.unit, self.full_scale = decimals, unit, full_scale
        self.faults = faults or Faults()
        self.clock = clock or time.monotonic
        self.latency = latency
        self.spin = spin
        self.rng = random.Random(seed)
        self.mode = "measure"
        self.commands_served = 0
        self.transport = transport
        self._srv: socket.socket | None = None
        self._conn: socket.socket | None = None
        if transport == "socket":
            self._srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._srv.bind(("127.0.0.1", 0))
            self._srv.listen(1)
            self.port = f"socket://127.0.0.1:{self._srv.getsockname()[1]}"
            self._master = self._slave = -1
        elif transport == "pty":
            import pty  # POSIX only: imported when a pty is asked for
            import tty

            self._master, slave = pty.openpty()
            tty.setraw(self._master)
            tty.setraw(slave)
            if spin:
                os.set_blocking(self._master, False)
            self.port = os.ttyname(slave)
            self._slave = slave  # kept open so the device persists while no client is attached
        else:
            raise ValueError(f"LK-G simulator: transport {transport!r} (\"pty\" or \"socket\")")
        self._stop = threading.Event()
        self._closed = False
        self._thread = threading.Thread(target=self._serve, name="lkg-sim", daemon=True)
        self._thread.start()

    # ---- lifecycle ----
    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self._close_fds()

    def _close_fds(self) -> None:
        if not self._closed:
            self._closed = True
            for sock in (self._conn, self._srv):
                if sock is not None:
                    try:
                        sock.close()
                    except OSError:
                        pass
            for fd in (self._master, self._slave):
                if fd >= 0:
                    try:
                        os.close(fd)
                    except OSError:
                        pass

    def __enter__(self) -> "KeyenceSimulator":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ---- serving ----
    def _serve(self) -> None:
        buf = bytearray()
        while not self._stop.is_set():
            if self.faults.laser_disconnect_at is not None and self.clock() >= self.faults.laser_disconnect_at:
                self._close_fds()  # the client's next read or write fails: the device is gone
                return
            try:
                data = self._receive()
            except OSError:
                return
            if not data:
                continue
            buf += data
            while (i := buf.find(b"\r")) >= 0:
                cmd = bytes(buf[:i]).decode("ascii", "replace").strip()
                del buf[: i + 1]
                t_in = time.monotonic()
                reply = self._handle(cmd)
                if reply is None:
                    continue
                self._send(reply, len(cmd) + 1, t_in)

    def _receive(self) -> bytes:
        """Whatever the client has written, or b"" after a short wait.

        With ``spin`` the simulator busy-waits for bytes, as a controller's own UART sees them at
        once; then it must run in its own process (it holds a core, and in a thread the GIL).
        Otherwise it sleeps in select() and wakes tens of µs late, which paced mode charges to
        the wire.
        """
        if self._srv is not None:
            return self._receive_socket()
        if self.spin:
            end = time.monotonic() + 0.02
            while time.monotonic() < end:
                try:
                    return os.read(self._master, 4096)
                except BlockingIOError:
                    pass
            return b""
        r, _, _ = select.select([self._master], [], [], 0.02)
        return os.read(self._master, 4096) if r else b""

    def _receive_socket(self) -> bytes:
        """One client at a time, as on a serial link; a new connection replaces a closed one."""
        if self._conn is None:
            r, _, _ = select.select([self._srv], [], [], 0.02)
            if not r:
                return b""
            self._conn, _ = self._srv.accept()
            self._conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        r, _, _ = select.select([self._conn], [], [], 0.02)
        if not r:
            return b""
        data = self._conn.recv(4096)
        if not data:  # the client went away: wait for the next one
            self._conn.close()
            self._conn = None
        return data

    def _write(self, data: bytes) -> None:
        if self._srv is not None:
            if self._conn is not None:
                self._conn.sendall(data)
        else:
            os.write(self._master, data)

    def _send(self, reply: bytes, cmd_len: int, t_in: float) -> None:
        f = self.faults
        if f.serial_garble_rate and self.rng.random() < f.serial_garble_rate and len(reply) > 2:
            k = self.rng.randrange(len(reply) - 1)
            reply = reply[:k] + bytes([self.rng.choice(b"#?~\x07")]) + reply[k + 1:]
        if f.serial_drop_rate and self.rng.random() < f.serial_drop_rate:
            reply = reply[:-1]  # the terminator is lost: the client times out and resyncs
        if self.baud:
            target = t_in + (cmd_len + len(reply)) * 10.0 / self.baud + self.latency
            delay = target - time.monotonic()
            # sleep() overshoots by 0.1 ms typically and by milliseconds at times on a VM (measured:
            # p99 3.3 ms), which would charge the driver for the simulator's scheduling: sleep only
            # through long waits (9600 baud), spin through the last 2 ms
            if delay > 4e-3:
                time.sleep(delay - 2e-3)
            while time.monotonic() < target:
                pass
        try:
            self._write(reply)
        except OSError:
            pass

    def _handle(self, cmd: str) -> bytes | None:
        self.commands_served += 1
        if self.faults.serial_timeout_rate and self.rng.random() < self.faults.serial_timeout_rate:
            return None
        parts = cmd.upper().split(",")
        head = parts[0]
        if head in ("M0", "M1", "M2"):
            if self.mode != "measure":
                return f"ER,{head},01\r".encode()
            if len(parts) != 1:
                return f"ER,{head},21\r".encode()
            v1, v2 = self._values()
            vals = {"M0": [v1, v2], "M1": [v1], "M2": [v2]}[head]
            return (",".join([head] + vals) + "\r").encode()
        if head == "Q0":
            self.mode = "setting"
            return b"Q0\r"
        if head == "R0":
            self.mode = "measure"
            return b"R0\r"
        if head == "VR":
            if len(parts) != 2 or parts[1] not in ("0", "1", "2"):
                return b"ER,VR,22\r"
            return b"VR\r"
        return f"ER,{head or '?'},00\r".encode()

    def _values(self) -> list[str]:
        t = self.clock()
        f = self.faults
        if Faults.active(f.laser_invalid, t):
            return ["XXXXXXXX", "XXXXXXXX"]
        if Faults.active(f.laser_over_range, t):
            return ["+FFFFFFF", "+FFFFFFF"]
        out = []
        for v in self.source():
            if v is not None and v in (float("inf"), float("-inf")):
                out.append("+FFFFFFF" if v > 0 else "-FFFFFFF")
            else:
                out.append(format_value(v, self.unit, self.decimals, self.full_scale))
        return out
