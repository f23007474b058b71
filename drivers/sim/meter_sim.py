"""A SCPI multichannel voltmeter simulator (Keysight DAQ970A/34970A-style scan of two channels).

Serves the amplifier's voltage and current monitors, read by ``drivers.scpi_meter.ScpiMonitors``:
``CONF:VOLT:DC (@101,102)``, ``ROUT:SCAN (@101,102)``, ``READ?`` answering the scanned channels
as ``+1.234E+00,+5.678E-03``. ``read`` returns monitor volts by channel name.

As documented for the 34980A (help, ``ROUTe:SCAN:ORDered``: "by default scans ... in ascending
order ... channels are reordered as needed"), and the worst case for the 34970A/DAQ970A, whose
guides do not say: a scan runs in ascending channel order, whatever order the list gives. The
reading format (``FORM:READ:CHAN/TIME/UNIT``) is instrument state a previous user may leave on;
``*RST`` switches it off (with the unit on, a reading reads ``+1.234E+00 VDC``).
"""

from __future__ import annotations

import re
import threading
import time
from typing import Callable

from .faults import Faults
from .scpi_server import ScpiServer

CHANNELS = re.compile(r"\(@([0-9,:\s]+)\)")


class MeterSimulator(ScpiServer):
    def __init__(self, read: Callable[[], dict[str, float]], idn: str = "Keysight Technologies,DAQ970A,SIM0002,A.03",
                 faults: Faults | None = None):
        self.read = read
        self.idn = idn
        self.faults = faults or Faults()
        self.reads = 0
        self.scan: list[str] = []
        self.formats = {"CHAN": False, "TIME": False, "UNIT": False}
        self.errors: list[str] = []
        self.log: list[str] = []
        self._lock = threading.Lock()
        super().__init__("meter-sim")

    def handle(self, line: str) -> list[str]:
        out = []
        for cmd in filter(None, (c.strip() for c in line.split(";"))):
            with self._lock:
                self.log.append(cmd)
                r = self._execute(cmd)
            if r is not None:
                out.append(r)
        return out

    def _execute(self, cmd: str) -> str | None:
        head = cmd.split(" ", 1)[0].upper()
        m = CHANNELS.search(cmd)
        if head == "*IDN?":
            return self.idn
        if head in ("*RST", "*CLS"):
            self.scan, self.errors = ([] if head == "*RST" else self.scan), []
            if head == "*RST":
                self.formats = dict.fromkeys(self.formats, False)
            return None
        if head.startswith("FORM:READ:"):
            what = head[len("FORM:READ:"):][:4]
            if what in self.formats:
                self.formats[what] = cmd.split(" ", 1)[1].strip().upper() in ("ON", "1")
                return None
        if head in ("SYST:ERR?", "SYSTEM:ERROR?"):
            return self.errors.pop(0) if self.errors else '+0,"No error"'
        if head.startswith(("CONF", "ROUT:SCAN")) and m:
            self.scan = [c.strip() for c in m.group(1).split(",")]
            return None
        if head == "READ?":
            if not self.scan:
                self.errors.append('-221,"Settings conflict; empty scan list"')
                return "+9.91000000E+37"
            self.reads += 1
            if self.faults.meter_slow_read is not None and self.reads == int(self.faults.meter_slow_read):
                time.sleep(self.faults.meter_slow_reply)  # a slow but healthy reply (a busy scan, a slow LAN)
            values = self.read()
            return ",".join(self._reading(ch, values.get(ch, float("nan"))) for ch in sorted(self.scan, key=int))
        self.errors.append(f'-113,"Undefined header; {cmd[:40]}"')
        return None

    def _reading(self, channel: str, value: float) -> str:
        text = f"{value:+.8E}" + (" VDC" if self.formats["UNIT"] else "")
        if self.formats["TIME"]:
            text += f",{time.monotonic():+.3E}"
        return text + (f",{channel}" if self.formats["CHAN"] else "")
