"""Opening VISA resources for the drivers: pyvisa with the pure-Python pyvisa-py backend by default."""

from __future__ import annotations

import socket

from .errors import InstrumentLost, InstrumentTimeout


VISA_TIMEOUT = 2.0  # s an instrument may take to answer a query


def open_resource(address: str, backend: str = "@py", timeout_ms: int = int(VISA_TIMEOUT * 1000), rm=None):
    """Open a VISA resource with newline termination; raw SCPI sockets get TCP_NODELAY.

    ``rm``: an open ResourceManager to reuse (the watchdog keeps one ready).
    Without TCP_NODELAY a write followed by a query waits for the peer's delayed ACK (~40 ms) on
    each exchange; pyvisa-py exposes no attribute for it, so it is set on its socket directly.
    """
    import pyvisa

    try:
        rm = rm or pyvisa.ResourceManager(backend)
        res = rm.open_resource(address, read_termination="\n", write_termination="\n", timeout=timeout_ms)
    except (pyvisa.errors.VisaIOError, OSError, ValueError) as exc:
        raise InstrumentLost(f"cannot open VISA resource {address!r}: {exc}") from exc
    if address.upper().endswith("::SOCKET"):
        try:
            sess = rm.visalib.sessions[res.session]
            sock = getattr(sess, "interface", None)
            if isinstance(sock, socket.socket):
                sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        except (AttributeError, KeyError, OSError):
            pass
    return res


LOCAL_QUERIES = ("ASRL?*::INSTR", "USB?*::INSTR", "GPIB?*::INSTR")


def list_resources(backend: str = "@py") -> list[str]:
    """Local VISA resources (serial, USB, GPIB). TCPIP instruments are not discovered: that
    broadcasts on the network (VXI-11, mDNS); give their address in the bench file instead."""
    import warnings

    import pyvisa

    found: list[str] = []
    try:
        rm = pyvisa.ResourceManager(backend)
    except Exception as exc:  # noqa: BLE001 - discovery must not crash the listing
        return [f"(VISA unavailable: {exc})"]
    for q in LOCAL_QUERIES:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                found.extend(rm.list_resources(q))
            except Exception:  # noqa: BLE001 - a bus without support (no USB/GPIB backend) lists nothing
                continue
    return sorted(set(found))


def visa_call(who: str, fn, cmd: str):
    """``fn(cmd)`` on a pyvisa resource, its failures as typed errors: a timeout is InstrumentTimeout,
    any other VISA or socket error InstrumentLost (``who`` names the instrument in the message)."""
    import pyvisa

    try:
        return fn(cmd)
    except pyvisa.errors.VisaIOError as exc:
        if exc.error_code == pyvisa.constants.StatusCode.error_timeout:
            raise InstrumentTimeout(f"{who}: no reply to {cmd!r} ({exc.abbreviation})") from exc
        raise InstrumentLost(f"{who}: link error on {cmd!r} ({exc.abbreviation})") from exc
    except (OSError, ConnectionError, pyvisa.errors.InvalidSession) as exc:
        raise InstrumentLost(f"{who}: link lost on {cmd!r} ({exc})") from exc
