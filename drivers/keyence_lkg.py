"""Keyence LK-G3000 series laser displacement controller (LK-G3001) over RS-232C.

Talks to any pyserial-like port it is given (``write``, ``read``, ``in_waiting``,
``reset_input_buffer``, ``timeout``), so it runs unchanged on a real port and on the simulator
behind a pty.

Verified against the LK-G user manual (chapter 5): CR terminates commands and replies; one command
at a time; the reply echoes the command header; ``ER,<cmd>,<code>`` errors with the codes in
:data:`ERROR_CODES`; a measured value is a sign and 7 characters with one decimal point,
``XXXXXXXX`` when invalid and ``±FFFFFFF`` when over range. ``M0``/``M1``/``M2``, ``Q0``/``R0`` and
``VR`` come from a public emulator of the controller, not from Keyence's text; storage and
sampling-cycle commands come from LK-G5000 code and are marked unconfirmed in :data:`COMMANDS`.
One edit to that table corrects a command.
"""

from __future__ import annotations

import math
import os
import select
import time
from dataclasses import dataclass
from enum import Enum
from typing import Protocol

from .errors import DeviceError, GarbledReply, InstrumentLost, InstrumentTimeout

CR = b"\r"

ERROR_CODES = {
    "00": "command error", "01": "status error (wrong mode for this command)", "20": "command length error",
    "21": "parameter count error", "22": "invalid parameter", "88": "timeout error", "99": "other error",
}


@dataclass(frozen=True)
class Command:
    text: str
    source: str  # where the syntax comes from
    confirmed: bool


COMMANDS: dict[str, Command] = {
    "read_both": Command("M0", "LK-G emulator", True),
    "read_out1": Command("M1", "LK-G emulator", True),
    "read_out2": Command("M2", "LK-G emulator", True),
    "setting_mode": Command("Q0", "LK-G emulator", True),
    "measure_mode": Command("R0", "LK-G emulator", True),
    "reset_output": Command("VR,{out}", "LK-G emulator", True),
    "storage_init": Command("AQ", "LK-G5000 code", False),
    "storage_start": Command("AS", "LK-G5000 code", False),
    "storage_stop": Command("AP", "LK-G5000 code", False),
    "sampling_cycle": Command("SW,CA,{n}", "LK-G5000 code", False),
}

SAMPLING_CYCLES_S = (2.55e-6, 5e-6, 10e-6, 20e-6, 50e-6, 100e-6, 200e-6, 500e-6, 1000e-6)  # SW,CA,n (unconfirmed)


class ReadingState(Enum):
    VALID = "valid"
    INVALID = "invalid"  # XXXXXXXX: no target, spot off the actuator, too dark
    OVER_HIGH = "over_range_high"  # +FFFFFFF
    OVER_LOW = "over_range_low"  # -FFFFFFF


@dataclass(frozen=True)
class LaserReading:
    """One output's reading: a displacement in metres when VALID, else None with the state."""

    state: ReadingState
    value: float | None

    @property
    def ok(self) -> bool:
        return self.state is ReadingState.VALID


def parse_value(field: str, unit: float = 1e-3) -> LaserReading:
    """Parse one fixed-width value field; ``unit`` is metres per displayed unit (mm: 1e-3)."""
    if len(field) != 8:
        raise GarbledReply(f"value field {field!r}: expected 8 characters (sign + 7)")
    if field == "XXXXXXXX":
        return LaserReading(ReadingState.INVALID, None)
    if field == "+FFFFFFF":
        return LaserReading(ReadingState.OVER_HIGH, None)
    if field == "-FFFFFFF":
        return LaserReading(ReadingState.OVER_LOW, None)
    sign, body = field[0], field[1:]
    if sign not in "+-" or body.count(".") != 1 or not body.replace(".", "").isdigit():
        raise GarbledReply(f"value field {field!r}: not a sign followed by digits with one decimal point")
    return LaserReading(ReadingState.VALID, float(field) * unit)


class SerialPort(Protocol):
    timeout: float | None

    def write(self, data: bytes) -> int | None: ...
    def read(self, size: int = 1) -> bytes: ...
    @property
    def in_waiting(self) -> int: ...
    def reset_input_buffer(self) -> None: ...


class KeyenceLKG:
    """Driver for one LK-G3000 controller on a given serial port."""

    SPIN_LEAD = 300e-6  # busy-wait this long before a reply is due (select wakes ~50 µs late, at times ms)

    def __init__(self, port: SerialPort, unit: float = 1e-3, timeout: float = 0.2, low_latency: bool = False):
        """``low_latency``: sleep until shortly before a reply is due (from the port's baud rate),
        then busy-wait for it. It costs CPU and, with another Python thread waiting for the GIL,
        that thread's latency: use it when the controller is its own device (real hardware, or a
        simulator in another process)."""
        self.port = port
        self.unit = unit
        self.timeout = timeout
        self.low_latency = low_latency
        self._buf = bytearray()
        self.resyncs = 0
        # set once: on pyserial, assigning a timeout reconfigures the port (a tcsetattr per read)
        self.port.timeout = min(timeout, 0.02)
        self._fd = self._file_descriptor(port)

    @staticmethod
    def _file_descriptor(port) -> int | None:
        """A POSIX serial port's (or socket's) descriptor, for reading whatever has arrived in one
        call; None elsewhere (on Windows os.read cannot read a COM port or a socket handle)."""
        if os.name != "posix":
            return None
        try:
            fd = port.fileno()
        except (AttributeError, OSError, ValueError, NotImplementedError):
            return None
        return fd if isinstance(fd, int) and fd >= 0 else None

    def _wire_time(self, n_bytes: int) -> float:
        """Seconds n_bytes take on the line (10 bits a byte), 0 if the port does not say its baud."""
        baud = getattr(self.port, "baudrate", None)
        return n_bytes * 10.0 / baud if isinstance(baud, (int, float)) and baud > 0 else 0.0

    # ---- framing ----
    def _read_line(self, due: float = 0.0) -> bytes:
        """One CR-terminated reply; ``due`` is when its last byte is expected (monotonic s)."""
        now = time.monotonic()
        deadline = now + self.timeout
        spin_from = due - self.SPIN_LEAD if (self.low_latency and self._fd is not None and due > 0) else math.inf
        spin_until = max(due, now) + 2e-3
        while True:
            i = self._buf.find(CR)
            if i >= 0:
                line = bytes(self._buf[:i])
                del self._buf[: i + 1]
                return line
            now = time.monotonic()
            remaining = deadline - now
            if remaining <= 0:
                partial = bytes(self._buf)
                self._resync()
                raise InstrumentTimeout(f"LK-G: no complete reply within {self.timeout:.3g} s"
                                        + (f" (partial {partial!r} discarded)" if partial else ""))
            try:
                if self._fd is not None and spin_from <= now <= spin_until:
                    chunk = self._read_nowait()
                elif self._fd is not None:
                    wait = min(remaining, 0.02, spin_from - now if now < spin_from else 0.02)
                    ready, _, _ = select.select([self._fd], [], [], wait)
                    chunk = os.read(self._fd, 4096) if ready else b""
                    if ready and not chunk:
                        raise OSError("end of file on the serial device")
                else:
                    n = self.port.in_waiting
                    chunk = self.port.read(n if n > 0 else 1)
            except (OSError, ValueError, TypeError, AttributeError) as exc:  # pyserial raises SerialException(OSError)
                raise InstrumentLost(f"LK-G: serial link lost ({exc})") from exc
            if chunk:
                self._buf += chunk

    def _read_nowait(self) -> bytes:
        """Whatever has arrived, b"" if nothing: pyserial's descriptor is non-blocking, and a tty
        in raw mode (VMIN = VTIME = 0) returns 0 bytes when empty. A lost device raises EIO."""
        try:
            return os.read(self._fd, 4096)
        except BlockingIOError:
            return b""

    def _resync(self) -> None:
        """Drop partial and late bytes so the next reply cannot be a stale one."""
        self.resyncs += 1
        self._buf.clear()
        try:
            end = time.monotonic() + min(self.timeout, 0.05)
            while time.monotonic() < end:
                if not self.port.read(max(self.port.in_waiting, 1)):
                    break
            self.port.reset_input_buffer()
        except (OSError, ValueError, TypeError, AttributeError) as exc:
            raise InstrumentLost(f"LK-G: serial link lost ({exc})") from exc

    def query(self, command: str, reply_bytes: int = 0) -> list[str]:
        """Send one command, return the reply's fields after the echoed header.

        ``reply_bytes``, the reply's expected length, tells low-latency mode when it is due.
        """
        data = command.encode("ascii") + CR
        due = time.monotonic() + self._wire_time(len(data) + reply_bytes) if reply_bytes else 0.0
        try:
            if self._fd is not None:
                while data:  # pyserial's write() adds a select and a loop per call: go direct
                    data = data[os.write(self._fd, data):]
            else:
                self.port.write(data)
        except (OSError, ValueError, TypeError, AttributeError) as exc:
            raise InstrumentLost(f"LK-G: serial link lost ({exc})") from exc
        raw = self._read_line(due)
        try:
            reply = raw.decode("ascii")
        except UnicodeDecodeError:
            self._resync()
            raise GarbledReply(f"LK-G: non-ASCII reply {raw!r} to {command!r}") from None
        fields = reply.split(",")
        header = command.split(",")[0].upper()
        if fields[0] == "ER":
            code = fields[2] if len(fields) > 2 else "?"
            raise DeviceError(f"LK-G: {command!r} refused: {ERROR_CODES.get(code, 'unknown code')} (ER {code})", code)
        if fields[0].upper() != header:
            self._resync()
            raise GarbledReply(f"LK-G: reply {reply!r} does not echo {header!r}")
        return fields[1:]

    # ---- commands ----
    def read(self, output: int = 1) -> LaserReading:
        """One reading of output 1 or 2."""
        key = {1: "read_out1", 2: "read_out2"}[output]
        fields = self.query(COMMANDS[key].text, 12)  # "M1," + 8 + CR
        if len(fields) != 1:
            self._resync()
            raise GarbledReply(f"LK-G: expected one value, got {fields!r}")
        return parse_value(fields[0], self.unit)

    def read_both(self) -> tuple[LaserReading, LaserReading]:
        fields = self.query(COMMANDS["read_both"].text, 21)  # "M0," + 8 + "," + 8 + CR
        if len(fields) != 2:
            self._resync()
            raise GarbledReply(f"LK-G: expected two values, got {fields!r}")
        return parse_value(fields[0], self.unit), parse_value(fields[1], self.unit)

    def setting_mode(self) -> None:
        self.query(COMMANDS["setting_mode"].text)

    def measure_mode(self) -> None:
        self.query(COMMANDS["measure_mode"].text)

    def reset_output(self, output: int = 0) -> None:
        self.query(COMMANDS["reset_output"].text.format(out=output))

    def poll(self, count: int, output: int = 1) -> list[LaserReading]:
        """``count`` back-to-back readings, as fast as the line allows (one command in flight)."""
        return [self.read(output) for _ in range(count)]
