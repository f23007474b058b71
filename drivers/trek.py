"""Trek 10/40A high-voltage amplifier as a virtual instrument (it has no digital interface).

Like QCoDeS's SR560: the amplifier is its settings (gain, polarity, limits, monitor scales) on top
of an analog output (generator or DAQ AO) and optional analog-input monitors. It turns output
setpoints and waveforms (V at the amplifier output) into source volts and refuses what the
amplifier or the load cannot do, before anything is armed.

From the 10/40A-HS datasheet text (plain 10/40A figures unconfirmed): 0 to ±10 kV, ±40 mA DC,
±120 mA peak for 1 ms, ≤ 40 mA rms, gain 1000 V/V non-inverting, slew > 900 V/µs, input ±10 V.
Unconfirmed, hence settings with these defaults: input impedance, monitor scale factors (1/1000 V/V
voltage monitor is typical of Trek), enable/interlock wiring, overcurrent behaviour.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import SafetyError


@dataclass(frozen=True)
class TrekSpec:
    gain: float = 1000.0  # V/V
    polarity: int = 1  # +1 non-inverting
    max_output: float = 10e3  # V, the amplifier's rating
    dc_current: float = 40e-3  # A
    peak_current: float = 120e-3  # A, for at most 1 ms
    rms_current: float = 40e-3  # A
    slew_rate: float = 900e6  # V/s (> 900 V/µs)
    input_range: float = 10.0  # V
    voltage_monitor: float = 1000.0  # output volts per monitor volt (unconfirmed)
    current_monitor: float = 4e-3  # output amperes per monitor volt (unconfirmed)


@dataclass(frozen=True)
class Violation:
    name: str
    value: float
    limit: float
    unit: str

    def __str__(self) -> str:
        return f"{self.name}: {self.value:.4g} {self.unit} exceeds the limit {self.limit:.4g} {self.unit}"


class TrekAmplifier:
    """A Trek amplifier with a configured output limit (≤ its rating) for this bench."""

    def __init__(self, spec: TrekSpec, limit_voltage: float):
        if not (math.isfinite(limit_voltage) and 0 < limit_voltage <= spec.max_output):
            raise SafetyError(f"amplifier.limit_voltage: {limit_voltage!r} V must be in (0, {spec.max_output:g}] V")
        if spec.polarity not in (1, -1):
            raise SafetyError("amplifier.polarity: must be +1 or -1")
        if not spec.gain > 0:
            raise SafetyError("amplifier.gain: must be > 0")
        self.spec = spec
        self.limit_voltage = limit_voltage

    @property
    def source_range(self) -> tuple[float, float]:
        """Source volts that map onto [0, limit] at the output (unipolar: DEAs need no negative drive)."""
        lo, hi = 0.0, self.limit_voltage / self.spec.gain
        return (lo, hi) if self.spec.polarity > 0 else (-hi, lo)

    def source_volts(self, output_volts):
        """Source volts for output setpoints (V); refuses any beyond the limit or the input range."""
        v = np.asarray(output_volts, dtype=float)
        if not np.all(np.isfinite(v)):
            raise SafetyError("amplifier: non-finite setpoint")
        if np.any(v < -1e-9) or np.any(v > self.limit_voltage * (1 + 1e-12)):
            raise SafetyError(f"amplifier: setpoint {float(v.max() if v.max() > 0 else v.min()):.6g} V outside "
                              f"[0, {self.limit_voltage:g}] V")
        s = v / self.spec.gain * self.spec.polarity
        if np.any(np.abs(s) > self.spec.input_range):
            raise SafetyError(f"amplifier: source level beyond the ±{self.spec.input_range:g} V input")
        return s if s.ndim else float(s)

    def output_from_monitor(self, monitor_volts):
        return np.asarray(monitor_volts) * self.spec.voltage_monitor

    def current_from_monitor(self, monitor_volts):
        return np.asarray(monitor_volts) * self.spec.current_monitor

    def check_waveform(self, t: np.ndarray, v: np.ndarray, capacitance: float,
                       leak_resistance: float = math.inf) -> list[Violation]:
        """Every limit a waveform (output volts against time) breaks for a capacitive load.

        I = C dV/dt + V/R_leak; the peak is compared with the 1 ms peak rating when it lasts at most
        1 ms and with the DC rating otherwise; the rms over the waveform with the rms rating.
        """
        t, v = np.asarray(t, float), np.asarray(v, float)
        out: list[Violation] = []
        vmax = float(np.max(np.abs(v))) if v.size else 0.0
        if vmax > self.limit_voltage * (1 + 1e-12):
            out.append(Violation("output voltage", vmax, self.limit_voltage, "V"))
        if t.size < 2:
            return out
        dt = np.diff(t)
        if np.any(dt <= 0):
            out.append(Violation("time steps (must increase)", float(np.min(dt)), 0.0, "s"))
            return out
        dv = np.diff(v) / dt
        slew = float(np.max(np.abs(dv)))
        if slew > self.spec.slew_rate:
            out.append(Violation("slew rate", slew, self.spec.slew_rate, "V/s"))
        i = capacitance * dv + 0.5 * (v[1:] + v[:-1]) / leak_resistance
        ipk = float(np.max(np.abs(i)))
        over = np.abs(i) > self.spec.dc_current
        longest = _longest_run(dt, over)
        if ipk > self.spec.peak_current or (ipk > self.spec.dc_current and longest > 1e-3):
            limit = self.spec.peak_current if ipk > self.spec.peak_current else self.spec.dc_current
            out.append(Violation("peak current" if limit == self.spec.peak_current else "current beyond DC rating >1 ms",
                                 ipk, limit, "A"))
        irms = float(np.sqrt(np.sum(i**2 * dt) / np.sum(dt)))
        if irms > self.spec.rms_current:
            out.append(Violation("rms current", irms, self.spec.rms_current, "A"))
        return out


def _longest_run(dt: np.ndarray, mask: np.ndarray) -> float:
    best = cur = 0.0
    for d, m in zip(dt, mask):
        cur = cur + d if m else 0.0
        best = max(best, cur)
    return best
