"""Opening serial ports for the drivers (pyserial), with the framing as the bench file gives it."""

from __future__ import annotations

from .errors import InstrumentLost

PARITY = {"none": "N", "even": "E", "odd": "O"}  # pyserial's PARITY_NONE, PARITY_EVEN, PARITY_ODD


def open_port(url: str, baud: int = 9600, bytesize: int = 8, parity: str = "none", stopbits: float = 1,
              timeout: float = 0.2):
    """Open a device path or pyserial URL (loop://, socket://...) with explicit framing (a
    serial.SerialBase). pyserial is imported here: on POSIX it needs termios, which `lab` itself
    does not."""
    import serial

    if parity not in PARITY:
        raise ValueError(f"laser.parity: one of {', '.join(PARITY)}, got {parity!r}")
    try:
        return serial.serial_for_url(url, baudrate=baud, bytesize=bytesize, parity=PARITY[parity],
                                     stopbits=stopbits, timeout=timeout)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise InstrumentLost(f"cannot open serial port {url!r}: {exc}") from exc
