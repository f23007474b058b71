"""The HDF5 recorder: one file per run, never overwritten, flushed while the run goes on.

The one place that opens run files for writing. Layout: lab/schema.py. The file is created with
mode "x" (an existing file is an error, atomically), switched to SWMR so that a crash or kill -9
leaves a file that opens with every sample up to the last flush, and reopened normally at the end
to stamp the status (attributes cannot change under SWMR).
"""

from __future__ import annotations

import json
import os
import socket
import time
import uuid
from datetime import datetime, timezone
from pathlib import Path

import h5py
import numpy as np

from . import __version__
from .schema import EVENTS, SAMPLES, SCHEMA_VERSION

CHUNK = 4096


def utc_now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def new_run_path(out_dir: str | Path, name: str) -> Path:
    """A fresh file name in out_dir from the time and the protocol's name."""
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in name)[:60] or "run"
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    p = d / f"{stamp}_{safe}.h5"
    k = 2
    while p.exists():
        p = d / f"{stamp}_{safe}-{k}.h5"
        k += 1
    return p


class Recorder:
    def __init__(self, path: str | Path, meta: dict[str, str], clock_kind: str, flush_interval: float = 0.5):
        self.path = Path(path)
        self.flush_interval = flush_interval
        try:
            self.f = h5py.File(self.path, "x", libver="latest")
        except FileExistsError:
            raise FileExistsError(f"{self.path}: exists; a run file is never overwritten") from None
        except OSError as exc:
            if self.path.exists():
                raise FileExistsError(f"{self.path}: exists; a run file is never overwritten") from None
            raise OSError(f"{self.path}: cannot create ({exc})") from None
        a = self.f.attrs
        a["schema_version"] = SCHEMA_VERSION
        a["status"] = "running"
        a["reason"] = ""
        a["software_version"] = __version__
        a["run_id"] = uuid.uuid4().hex
        a["start_time"] = utc_now()
        a["clock"] = clock_kind
        a["flush_interval"] = float(flush_interval)
        a["writer_pid"] = os.getpid()
        a["writer_host"] = socket.gethostname()
        for k, v in meta.items():
            a[k] = v if isinstance(v, str) else json.dumps(v)
        g = self.f.create_group("samples")
        self.ds = {}
        for fld in SAMPLES:
            d = g.create_dataset(fld.name, shape=(0,), maxshape=(None,), chunks=(CHUNK,), dtype=fld.dtype)
            d.attrs["units"] = fld.units
            d.attrs["description"] = fld.doc
            self.ds[fld.name] = d
        e = self.f.create_group("events")
        self.ev = {}
        for fld in EVENTS:
            dt = h5py.string_dtype("utf-8") if fld.dtype == "str" else fld.dtype
            d = e.create_dataset(fld.name, shape=(0,), maxshape=(None,), chunks=(256,), dtype=dt)
            d.attrs["units"] = fld.units
            self.ev[fld.name] = d
        self.f.swmr_mode = True
        self._buf: dict[str, list] = {f.name: [] for f in SAMPLES}
        self._ebuf: list[tuple[float, str]] = []
        self._last_flush = time.monotonic()
        self.count = 0
        self.peak_command = 0.0
        self.closed = False

    def append(self, **sample) -> None:
        """One sample; every SAMPLES field must be given."""
        for k, lst in self._buf.items():
            lst.append(sample[k])
        self.peak_command = max(self.peak_command, abs(sample["voltage_command"]))
        if time.monotonic() - self._last_flush >= self.flush_interval:
            self.flush()

    def event(self, t: float, message: str) -> None:
        self._ebuf.append((t, message))

    def flush(self) -> None:
        n = len(self._buf["time"])
        if n:
            for name, d in self.ds.items():
                d.resize((self.count + n,))
                d[self.count:] = np.asarray(self._buf[name], dtype=d.dtype)
                self._buf[name].clear()
            self.count += n
        if self._ebuf:
            m = self.ev["time"].shape[0]
            self.ev["time"].resize((m + len(self._ebuf),))
            self.ev["message"].resize((m + len(self._ebuf),))
            self.ev["time"][m:] = [t for t, _ in self._ebuf]
            self.ev["message"][m:] = [s for _, s in self._ebuf]
            self._ebuf.clear()
        for d in (*self.ds.values(), *self.ev.values()):
            d.flush()
        self.f.flush()
        self._last_flush = time.monotonic()

    def close(self, status: str, reason: str) -> None:
        """Flush, close, and stamp the final status (reopening outside SWMR)."""
        if self.closed:
            return
        self.closed = True
        try:
            self.flush()
        finally:
            self.f.close()
        with h5py.File(self.path, "r+", libver="latest") as f:
            f.attrs["status"] = status
            f.attrs["reason"] = reason
            f.attrs["end_time"] = utc_now()
            f.attrs["n_samples"] = self.count
            f.attrs["peak_command"] = self.peak_command
