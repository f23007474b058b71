"""Opening serial ports for the drivers (pyserial), with the framing as the bench file gives it."""

from __future__ import annotations

import serial

from .errors import InstrumentLost

PARITY = {"none": serial.PARITY_NONE, "even": serial.PARITY_EVEN, "odd": serial.PARITY_ODD}


def open_port(url: str, baud: int = 9600, bytesize: int = 8, parity: str = "none", stopbits: float = 1,
              timeout: float = 0.2) -> serial.SerialBase:
    """Open a device path or pyserial URL (loop://, socket://...) with explicit framing."""
    if parity not in PARITY:
        raise ValueError(f"laser.parity: one of {', '.join(PARITY)}, got {parity!r}")
    try:
        return serial.serial_for_url(url, baudrate=baud, bytesize=bytesize, parity=PARITY[parity],
                                     stopbits=stopbits, timeout=timeout)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise InstrumentLost(f"cannot open serial port {url!r}: {exc}") from exc
