"""The HDF5 recorder: one file per run, never overwritten, flushed while the run goes on.

The one place that opens run files for writing. Layout: lab/schema.py. The file is created with
mode "x" (an existing file is an error, atomically) and switched to SWMR, so that a crash or
kill -9 leaves a file that opens with every sample up to the last flush. Sample datasets carry
HDF5's fletcher32 checksum, so a corrupted chunk is detected when it is read.

How the run ended lives in the ``status`` group: small fixed-size datasets created, with their
storage allocated, before SWMR starts, and written at the end like any sample. The end therefore
needs no reopening of the file (which a concurrent SWMR reader would block) and no new space
(which a full disk would refuse). A write error never escapes as a crash: the recorder marks
itself broken and raises :class:`RecorderError` once, the run goes to the safe state, and
:meth:`Recorder.close` records the ending in the file if it can, else in a sidecar
``<run>.h5.status.json``, and never raises.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import sys
import time
import uuid
from datetime import datetime, timezone
from pathlib import Path

import h5py
import numpy as np

from . import __version__
from .schema import (EVENTS, LASER_SERIAL, NEXUS_AUXILIARY, NEXUS_SIGNAL, REASON_BYTES, SAMPLES, SCHEMA_VERSION,
                     SEGMENTS, STATUS)

CHUNK = 4096
BYTES_PER_SAMPLE = sum(np.dtype(f.dtype).itemsize for f in SAMPLES)
_ABANDONED: list = []  # handles of files with a write error, never closed or collected


def _nexus(f: h5py.File) -> None:
    """NeXus structure beside the lab's own (before SWMR: no group can be made after): NXroot →
    NXentry → NXdata of soft links into ``samples``, so generic viewers find the default plot."""
    f.attrs["NX_class"] = "NXroot"
    f.attrs["default"] = "entry"
    entry = f.create_group("entry")
    entry.attrs["NX_class"] = "NXentry"
    entry.attrs["default"] = "data"
    data = entry.create_group("data")
    data.attrs["NX_class"] = "NXdata"
    data.attrs["signal"] = NEXUS_SIGNAL
    data.attrs["axes"] = "time"
    data.attrs["auxiliary_signals"] = list(NEXUS_AUXILIARY)
    for name in ("time", NEXUS_SIGNAL, *NEXUS_AUXILIARY):
        data[name] = h5py.SoftLink(f"/samples/{name}")


class RecorderError(OSError):
    """The run file could not be written (disk full, a write error, the file gone)."""


def metadata_digests(f: h5py.File) -> dict[str, str]:
    """SHA-256 of every text root attribute written at the start (the bench, the protocol, the resolved
    bench, ...) and of the plan's bytes: HDF5 checksums samples (fletcher32), not attributes."""
    out = {}
    for name, v in f.attrs.items():
        if name != "metadata_sha256" and isinstance(v, (str, bytes)):
            out[name] = hashlib.sha256(v.encode("utf-8") if isinstance(v, str) else v).hexdigest()
    if "plan/segments" in f:
        out["plan/segments"] = hashlib.sha256(f["plan/segments"][()].tobytes()).hexdigest()
    return out


def utc_now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def sidecar_path(path: str | Path) -> Path:
    p = Path(path)
    return p.with_name(p.name + ".status.json")


SIDECAR_BYTES = 8192  # reserved for the sidecar before the run starts: a full disk can still take the ending


def reserve_sidecar(path: Path) -> None:
    """Make the sidecar now, blank (spaces: not JSON, so no reader takes it for an ending)."""
    with open(path, "xb") as f:
        f.write(b" " * SIDECAR_BYTES)
        f.flush()
        os.fsync(f.fileno())


def write_sidecar(path: Path, record: dict) -> None:
    """The ending, written into the reserved bytes in place (no new block needed), or a new file."""
    data = (json.dumps(record, indent=1) + "\n").encode("utf-8")
    if len(data) > SIDECAR_BYTES:
        record = {**record, "reason": record["reason"][:SIDECAR_BYTES // 2]}
        data = (json.dumps(record, indent=1) + "\n").encode("utf-8")
    fd = os.open(path, os.O_WRONLY | os.O_CREAT, 0o644)
    try:
        os.write(fd, data)
        os.ftruncate(fd, len(data))
        os.fsync(fd)
    finally:
        os.close(fd)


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


def planned_bytes(n_samples: int, n_events: int = 0) -> int:
    """A generous estimate of a run file's size: whole chunks, events, metadata, a margin."""
    chunks = -(-max(n_samples, 1) // CHUNK)
    return int(chunks * CHUNK * BYTES_PER_SAMPLE * 1.25 + n_events * 300 + 2_000_000)


class Recorder:
    def __init__(self, path: str | Path, meta: dict[str, str], clock_kind: str, flush_interval: float = 0.5,
                 plan: list | None = None):
        """``meta``: root attributes (lab.runmeta.run_metadata); ``plan``: the segments, stored as a table."""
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
        st = os.stat(self.path)
        self._identity = (st.st_dev, st.st_ino)  # the file the path must keep naming (flush checks it)
        try:
            reserve_sidecar(sidecar_path(self.path))
        except OSError as exc:
            self.f.close()
            self.path.unlink(missing_ok=True)
            raise OSError(f"{sidecar_path(self.path)}: cannot reserve the ending's sidecar ({exc})") from None
        a = self.f.attrs
        a["schema_version"] = SCHEMA_VERSION
        a["software_version"] = __version__
        a["run_id"] = uuid.uuid4().hex
        a["start_time"] = utc_now()
        a["clock"] = clock_kind
        a["flush_interval"] = float(flush_interval)
        a["writer_pid"] = os.getpid()
        a["writer_host"] = socket.gethostname()
        for k, v in meta.items():
            a[k] = v if isinstance(v, str) else json.dumps(v)
        st = self.f.create_group("status")
        self.st = {}
        for fld in STATUS:
            d = st.create_dataset(fld.name, shape=(), dtype=fld.dtype)
            d.attrs["units"] = fld.units
            d.attrs["description"] = fld.doc
            self.st[fld.name] = d
        self.st["state"][()] = b"running"
        if plan is not None:
            from .runmeta import segments_table

            seg = self.f.create_dataset("plan/segments", data=segments_table(plan))
            seg.attrs["units"] = json.dumps({f.name: f.units for f in SEGMENTS})
        g = self.f.create_group("samples")
        self.ds = {}
        for fld in SAMPLES:
            d = g.create_dataset(fld.name, shape=(0,), maxshape=(None,), chunks=(CHUNK,), dtype=fld.dtype,
                                 fletcher32=True)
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
        ls = self.f.create_group("laser_serial")
        self.serial = {}
        for fld in LASER_SERIAL:
            d = ls.create_dataset(fld.name, shape=(0,), maxshape=(None,), chunks=(256,), dtype=fld.dtype)
            d.attrs["units"] = fld.units
            d.attrs["description"] = fld.doc
            self.serial[fld.name] = d
        self._sbuf: list[tuple[float, float, int]] = []
        _nexus(self.f)
        a["metadata_sha256"] = json.dumps(metadata_digests(self.f))  # what a reader may trust, checked on read
        self.f.swmr_mode = True
        self._buf: dict[str, list] = {f.name: [] for f in SAMPLES}  # single samples, in order ...
        self._chunks: dict[str, list[np.ndarray]] = {f.name: [] for f in SAMPLES}  # ... packed, and blocks
        self._pending = 0
        self._ebuf: list[tuple[float, str]] = []
        self._last_flush = time.monotonic()
        self.count = 0
        self.peak_command = 0.0
        self.closed = False
        self.broken: str | None = None

    def append(self, **sample) -> None:
        """One sample; every SAMPLES field must be given."""
        for k, lst in self._buf.items():
            lst.append(sample[k])
        self.peak_command = max(self.peak_command, abs(sample["voltage_command"]))
        if time.monotonic() - self._last_flush >= self.flush_interval:
            self.flush()

    def append_block(self, **block: np.ndarray) -> None:
        """A block of samples (hardware-clocked acquisition): every SAMPLES field, arrays of one length."""
        self._pack()
        n = len(block["time"])
        for k, lst in self._chunks.items():
            a = np.asarray(block[k], dtype=self.ds[k].dtype)
            if a.shape != (n,):
                raise ValueError(f"recorder: block field {k} has shape {a.shape}, expected ({n},)")
            lst.append(a)
        self._pending += n
        if n:
            self.peak_command = max(self.peak_command, float(np.max(np.abs(block["voltage_command"]))))
        if time.monotonic() - self._last_flush >= self.flush_interval:
            self.flush()

    def _pack(self) -> None:
        n = len(self._buf["time"])
        if n:
            for k, lst in self._buf.items():
                self._chunks[k].append(np.asarray(lst, dtype=self.ds[k].dtype))
                lst.clear()
            self._pending += n

    def serial_reading(self, t: float, displacement: float, state: int) -> None:
        """One cross-check reading of the laser's serial link (hardware-clocked runs)."""
        self._sbuf.append((t, displacement, state))

    def mark_time_zero(self) -> None:
        """Records the wall time of sample time 0: arming comes between `start_time` and it."""
        self.st["time_zero"][()] = utc_now().encode()

    def event(self, t: float, message: str) -> None:
        self._ebuf.append((t, message))

    def flush(self) -> None:
        if self.broken:
            raise RecorderError(f"{self.path}: not writable ({self.broken})")
        if not self._still_there():  # writing on would only fill a file nobody can open
            self.broken = "the run file was deleted or moved while the run was writing it"
            raise RecorderError(f"{self.path}: {self.broken}")
        try:
            self._flush()
        except Exception as exc:  # noqa: BLE001 - any HDF5 write failure: mark broken, report once
            self.broken = f"{type(exc).__name__}: {exc}"
            raise RecorderError(f"{self.path}: {self.broken}") from None

    def _still_there(self) -> bool:
        """The path still names the file being written (not deleted, moved or replaced)."""
        try:
            st = os.stat(self.path)
        except OSError:
            return False
        return (st.st_dev, st.st_ino) == self._identity

    def _flush(self) -> None:
        self._pack()
        n = self._pending
        if n:
            for name, d in self.ds.items():
                d.resize((self.count + n,))
                parts = self._chunks[name]
                d[self.count:] = parts[0] if len(parts) == 1 else np.concatenate(parts)
            for lst in self._chunks.values():
                lst.clear()
            self.count += n
            self._pending = 0
        if self._ebuf:
            m = self.ev["time"].shape[0]
            self.ev["time"].resize((m + len(self._ebuf),))
            self.ev["message"].resize((m + len(self._ebuf),))
            self.ev["time"][m:] = [t for t, _ in self._ebuf]
            self.ev["message"][m:] = [s for _, s in self._ebuf]
            self._ebuf.clear()
        if self._sbuf:
            m = self.serial["time"].shape[0]
            cols = list(zip(*self._sbuf))
            for name, col in zip(("time", "displacement", "laser_state"), cols):
                self.serial[name].resize((m + len(self._sbuf),))
                self.serial[name][m:] = np.asarray(col, dtype=self.serial[name].dtype)
            self._sbuf.clear()
        for d in (*self.ds.values(), *self.ev.values(), *self.serial.values()):
            d.flush()
        self.f.flush()
        self._last_flush = time.monotonic()

    def close(self, status: str, reason: str, stop_kind: str = "") -> bool:
        """Flush, stamp the ending into the status datasets, close. Never raises; returns whether
        the ending is in the file (if not, it is in the sidecar, or at least on stderr)."""
        if self.closed:
            return not self.broken
        self.closed = True
        if not self.broken:
            try:
                self.flush()
            except RecorderError:
                pass
        if self.broken:
            # HDF5's state for this file is broken: closing it (or letting the interpreter's shutdown
            # close it) writes again, fails, and has crashed the process. Never touch it again here:
            # keep every handle referenced, and let the caller leave with os._exit (see ``abandoned``).
            _ABANDONED.append((self.f, self.ds, self.ev, self.st, self.serial))
            self._sidecar(status, f"{reason}; run file: {self.broken} (samples up to the last good flush are "
                                  "kept; the file opens read-only)", stop_kind)
            return False
        stamped = False
        try:
            values = {"state": status.encode(), "reason": reason.encode("utf-8")[:REASON_BYTES],
                      "end_time": utc_now().encode(), "n_samples": self.count, "peak_command": self.peak_command,
                      "stop_kind": stop_kind.encode()}
            for name, v in values.items():
                self.st[name][()] = v
                self.st[name].flush()
            self.f.flush()
            stamped = True
        except Exception:  # noqa: BLE001 - the sidecar below records it instead
            pass
        try:
            self.f.close()
        except Exception:  # noqa: BLE001
            stamped = False
        self.ds, self.ev, self.st, self.serial = {}, {}, {}, {}
        if not stamped:
            self._sidecar(status, reason, stop_kind)
        else:
            sidecar_path(self.path).unlink(missing_ok=True)  # the file holds the ending: the reserve is not needed
        return stamped

    @property
    def abandoned(self) -> bool:
        """The file had a write error and was left open on purpose: leave the process with
        os._exit once everything else is done, so HDF5 never flushes it at shutdown."""
        return self.broken is not None

    def _sidecar(self, status: str, reason: str, stop_kind: str = "") -> None:
        record = {"status": status, "reason": reason, "stop_kind": stop_kind, "end_time": utc_now(),
                  "n_samples_flushed": self.count,
                  "peak_command": self.peak_command, "run_file": str(self.path)}
        try:
            write_sidecar(sidecar_path(self.path), record)
        except OSError as exc:
            print(f"lab: could not record the ending of {self.path} ({exc}): {status}: {reason}", file=sys.stderr)
