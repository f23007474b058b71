"""The DAQ analog output on the simulated bench, as the amplifier's source.

It drives the bench's amplifier input (``SimulatedBench.daq_level`` / ``daq_play``) through the
same :class:`drivers.daq_source.DaqSource` rules as NI hardware. Fault ``daq_disconnect_at``: from
then on every call fails and the line keeps its last value, the worst case of a lost device.
"""

from __future__ import annotations

import numpy as np

from ..errors import InstrumentLost


class SimulatedAo:
    def __init__(self, bench):
        self.bench = bench

    @property
    def identity(self) -> str:
        return "Simulated DAQ AO (ao0)"

    def _alive(self, what: str) -> None:
        t_lost = self.bench.s.faults.daq_disconnect_at
        if t_lost is not None and self.bench.clock.now() >= t_lost:
            raise InstrumentLost(f"simulated DAQ: device gone ({what})")

    def level(self, volts: float) -> None:
        self._alive(f"level {volts:g} V")
        self.bench.daq_level(float(volts))

    def play(self, volts: np.ndarray, rate: float) -> None:
        self._alive("waveform")
        self.bench.daq_play(self.bench.clock.now(), rate, volts)

    def safe_state(self) -> list[str]:
        try:
            self.level(0.0)
        except InstrumentLost as exc:
            return [str(exc)]
        return []

    def close(self) -> None:
        pass
