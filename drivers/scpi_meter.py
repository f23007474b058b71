"""The amplifier's voltage and current monitors read by a SCPI multichannel voltmeter.

For labs that read the Trek's monitor outputs with a DMM or data-acquisition unit instead of an NI
DAQ: two channels scanned on each ``READ?``. Syntax from the Keysight DAQ970A/34970A command
reference (``CONF:VOLT:DC (@101,102)``, ``ROUT:SCAN``, ``READ?`` answering the channels in scan
order, comma-separated); confirmed against the simulator only, not on hardware. Talks to a pyvisa
resource it is given, like the generator driver.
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
            vm, im = (float(x) for x in parts)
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
