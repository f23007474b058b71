"""What one poll of the rig returns, and how long the slowest healthy poll may take.

Its own module so that the run loops (lab.acquisition), the interlocks and the rig share it without
importing one another.
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.keyence_lkg import LaserReading
from drivers.visa import VISA_TIMEOUT

GRACE_MARGIN = 1.0  # s beyond the longest timeout of a blocking call before the heartbeat stops
# s a reading may take: the slowest reply an instrument may give within its timeout (the meter's VISA
# timeout), plus the margin, so that a slow but healthy reply never gets the run killed
READ_GRACE = VISA_TIMEOUT + GRACE_MARGIN


@dataclass
class Reading:
    laser: LaserReading
    voltage_monitor: float  # V at the output (from the monitor), NaN if not measured
    current_monitor: float  # A, NaN if not measured
    laser_link_error: bool = False  # the reading was lost on the link (timeout, garbled or dropped reply)
