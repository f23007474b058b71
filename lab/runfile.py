"""Reading run files: open safely (interrupted files included), summarise, and clear errors for
corrupt, truncated and foreign files. Used by `lab inspect` and by the analysis commands."""

from __future__ import annotations

import os
import socket
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from .schema import SAMPLES


class RunFileError(ValueError):
    """A file that is not a readable run file, and why."""


def open_run(path: str | Path, mode: str = "r") -> h5py.File:
    p = Path(path)
    if not p.exists():
        raise RunFileError(f"{p}: no such file")
    try:
        f = h5py.File(p, mode)
    except OSError as first:
        msg = str(first).lower()
        if "signature" in msg:
            raise RunFileError(f"{p}: not an HDF5 file") from None
        if "already open for write" not in msg and "consistency flags" not in msg:
            raise RunFileError(f"{p}: corrupt or truncated HDF5 file ({first})") from None
        if mode != "r":
            raise RunFileError(f"{p}: an interrupted run file opens read-only ({first})") from None
        try:  # a writer that died in SWMR mode leaves a flag only SWMR readers accept
            f = h5py.File(p, "r", swmr=True)
        except OSError as exc:  # (SWMR readers retry bad checksums: only reached for flagged files)
            raise RunFileError(f"{p}: corrupt or truncated HDF5 file ({exc})") from None
    if "schema_version" not in f.attrs or "samples" not in f:
        f.close()
        raise RunFileError(f"{p}: an HDF5 file, but not a run file of this lab (no schema_version or samples)")
    return f


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@dataclass
class RunSummary:
    path: str
    status: str  # completed, aborted, failed, running, interrupted
    reason: str
    protocol_name: str
    protocol_kind: str
    samples: int
    datasets: dict[str, str]  # name -> units
    start_time: str
    end_time: str | None
    duration: float  # s of samples

    def to_json_dict(self) -> dict:
        return self.__dict__.copy()


def sample_count(f: h5py.File) -> int:
    return min((f["samples"][fl.name].shape[0] for fl in SAMPLES if fl.name in f["samples"]), default=0)


def read_samples(f: h5py.File) -> dict[str, np.ndarray]:
    n = sample_count(f)
    return {k: f["samples"][k][:n] for k in f["samples"]}


def summarise(path: str | Path) -> RunSummary:
    with open_run(path) as f:
        a = f.attrs
        status = str(a.get("status", "?"))
        reason = str(a.get("reason", ""))
        if status == "running":
            same_host = str(a.get("writer_host", "")) == socket.gethostname()
            if not (same_host and _pid_alive(int(a.get("writer_pid", -1)))):
                status = "interrupted"
                reason = "the writer stopped before closing the file (crash or kill); samples up to the last flush"
        n = sample_count(f)
        t = f["samples"]["time"]
        duration = float(t[n - 1]) if n else 0.0
        return RunSummary(str(path), status, reason, str(a.get("protocol_name", "")), str(a.get("protocol_kind", "")),
                          n, {k: str(f["samples"][k].attrs.get("units", "?")) for k in f["samples"]},
                          str(a.get("start_time", "")), str(a["end_time"]) if "end_time" in a else None, duration)
