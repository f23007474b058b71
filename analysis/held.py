"""Which samples of a level are settled: the stretches at the level, each without its step response.

A level is usually one stretch of constant command. On a bench whose source plays levels as finite
pieces (``source.max_unattended``), each piece ends at 0 V and is re-armed, so a level is several
stretches at its value separated by short dips; a reading in a dip, or in the film's recovery from
one, is not a reading at the level. Each stretch is therefore judged as a level of its own: its
first ``settle_fraction`` is the step response and left out. With one stretch this is the plain
rule (the level's last ``1 - settle_fraction``).
"""

from __future__ import annotations

import numpy as np


HELD_SHARE = 0.9  # of a level's samples at its value at least (a piece's edges and dips are ~1 %)


def held_value(command: np.ndarray) -> float | None:
    """The value a level holds: its most frequent command, if at least HELD_SHARE of the samples
    command it (None: the segment is not a level, e.g. a waveform)."""
    values, counts = np.unique(np.asarray(command), return_counts=True)
    if counts.size == 0 or counts.max() < HELD_SHARE * counts.sum():
        return None
    return float(values[np.argmax(counts)])


def settled(idx: np.ndarray, command: np.ndarray, level: float, settle_fraction: float) -> np.ndarray:
    """Of one level's sample indices ``idx`` (in time order): those in stretches commanding exactly
    ``level``, each stretch without its first ``settle_fraction``."""
    idx = np.asarray(idx)
    at = np.asarray(command)[idx] == level
    if not at.any():
        return idx[:0]
    edges = np.flatnonzero(np.diff(np.concatenate([[0], at.astype(np.int8), [0]])))
    keep = [idx[a + int((b - a) * settle_fraction):b] for a, b in zip(edges[::2], edges[1::2])]
    return np.concatenate(keep)
