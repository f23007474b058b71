"""The amplifier's voltage and current monitors read by a SCPI multichannel voltmeter.

For labs that read the Trek's monitor outputs with a DMM or data-acquisition unit instead of an NI
DAQ: two channels scanned on each ``READ?``. Syntax from the Keysight DAQ970A/34970A command
reference (``CONF:VOLT:DC (@101,102)``, ``ROUT:SCAN``, ``READ?`` answering comma-separated);
confirmed against the simulator only, not on hardware. Talks to a pyvisa resource it is given,
like the generator driver.

``*RST`` first: a previous user's reading format (units, time stamps, channel numbers) would garble
every reading. The readings are mapped to channels in ascending channel order, as the 34980A
documents its scans (whatever the list's order) and the 34970A/DAQ970A guides leave open: a bench
numbering the voltage monitor above the current monitor would otherwise swap them.
"""

from __future__ import annotations

import math

from .errors import GarbledReply, InstrumentLost
from .visa import visa_call


class ScpiMonitors:
    """Two monitor channels (voltage, current) of one SCPI meter, in monitor volts."""

    def __init__(self, resource, voltage_channel: str = "101", current_channel: str = "102"):
        self.res = resource
        self.channels = (str(voltage_channel), str(current_channel))
        self.idn = self._query("*IDN?")
        if len(set(self.channels)) != 2 or not all(c.isdigit() for c in self.channels):
            raise InstrumentLost(f"monitor meter: channels {self.channels} must be two different channel numbers")
        self._write("*RST")
        self._write("*CLS")
        self._order = sorted(range(2), key=lambda k: int(self.channels[k]))  # the scan's order
        scan = ",".join(self.channels)
        self._write(f"CONF:VOLT:DC (@{scan})")
        self._write(f"ROUT:SCAN (@{scan})")
        err = self._query("SYST:ERR?")
        if not err.lstrip("+").startswith("0"):
            raise InstrumentLost(f"monitor meter refused the scan (@{scan}): {err}")
        self.identity = f"{self.idn}: voltage monitor on {self.channels[0]}, current monitor on {self.channels[1]}"

    def _write(self, cmd: str) -> None:
        visa_call("monitor meter", self.res.write, cmd)

    def _query(self, cmd: str) -> str:
        return str(visa_call("monitor meter", self.res.query, cmd)).strip()

    def read(self) -> tuple[float, float]:
        """(voltage monitor V, current monitor V); a reply that is not two finite numbers is garbled."""
        text = self._query("READ?")
        parts = text.split(",")
        try:
            by_scan = [float(x) for x in parts]
            if len(by_scan) != 2:
                raise ValueError
            vm, im = (by_scan[self._order.index(k)] for k in range(2))
        except ValueError:
            raise GarbledReply(f"monitor meter: READ? answered {text!r}, not two numbers") from None
        if not (math.isfinite(vm) and math.isfinite(im)) or max(abs(vm), abs(im)) > 1e30:
            raise GarbledReply(f"monitor meter: READ? answered {text!r} (overload or no scan)")
        return vm, im

    def close(self) -> None:
        try:
            self.res.close()
        except Exception:  # noqa: BLE001
            pass
