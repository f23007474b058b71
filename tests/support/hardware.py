"""Simulators in the test process, seen by a run as hardware: the bench file that points at them."""

from __future__ import annotations


def simulators_as_hardware(gen, laser, name: str = "simulators seen as hardware") -> str:
    """A hardware bench file for a GeneratorSimulator and a KeyenceSimulator (no monitors)."""
    return f"""
[bench]
name = "{name}"
kind = "hardware"
[amplifier]
limit_voltage = 6500.0
[source]
address = "{gen.address}"
[laser]
port = "{laser.port}"
baud = 115200
[actuator]
preset = "table1"
shear_modulus = 15e3
spring_rate = 200.0
"""
