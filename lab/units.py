"""People-friendly units at the edges (kV, mm, Hz, degrees); SI everywhere inside."""

from __future__ import annotations

import math
import re

from analysis.errors import InputError

_SUFFIX = {"": 1.0, "v": 1.0, "kv": 1e3, "mv": 1e-3}
_VOLT = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([a-zA-Z]*)\s*$")


def parse_voltage(text: str) -> float:
    """'1500', '1.5kV', '1500 V', '50mV' -> volts. Raises ValueError with the offending text.

    Only ``mV`` is millivolts: ``MV`` (megavolts, or a typo for either) is refused, never read as mV."""
    m = _VOLT.match(text)
    suffix = m.group(2) if m else ""
    if not m or suffix.lower() not in _SUFFIX or (suffix.lower() == "mv" and suffix != "mV"):
        raise InputError(f"not a voltage: {text!r} (write 1500, 1500V, 1.5kV or 50mV)")
    v = float(m.group(1)) * _SUFFIX[suffix.lower()]
    if not math.isfinite(v):
        raise InputError(f"not a finite voltage: {text!r}")
    return v


def parse_voltage_list(text: str) -> list[float]:
    return [parse_voltage(t) for t in text.split(",") if t.strip()]


def kv(v: float) -> str:
    return f"{v / 1e3:.4g} kV"


def mm(x: float) -> str:
    return f"{x * 1e3:.4g} mm"


def deg(rad: float) -> str:
    return f"{math.degrees(rad):.4g}°"
