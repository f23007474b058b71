"""Reading run files: open safely (interrupted and crash-flagged files included), summarise,
verify checksums, and clear errors for corrupt, truncated and foreign files. Used by `lab inspect`
and by the analysis commands.

How a run ended is read in one place, :func:`ending`: the file's ``status`` datasets, else the
sidecar ``<file>.status.json`` the recorder writes when the file could not take it, and the
watchdog's log ``<file>.watchdog.log`` if a watchdog acted.
"""

from __future__ import annotations

import json
import os
import socket
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

from analysis.errors import InputError

from .recorder import metadata_digests, sidecar_path
from .repair import open_flagged_copy
from .schema import SAMPLES
from .swmr import open_swmr_read


class RunFileError(InputError):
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
            f = open_swmr_read(p)
        except OSError:
            try:  # a writer that died outside SWMR: read a copy with the flags cleared, as h5clear would
                f = open_flagged_copy(p)
            except (OSError, ValueError) as exc:
                raise RunFileError(f"{p}: corrupt or truncated HDF5 file ({exc})") from None
    try:
        ok = "schema_version" in f.attrs and "samples" in f
    except Exception:  # noqa: BLE001 - corrupt metadata
        ok = False
    if not ok:
        f.close()
        raise RunFileError(f"{p}: an HDF5 file, but not a run file of this lab (no schema_version or samples)")
    return f


def pid_alive(pid: int) -> bool:
    """Whether a process with this pid exists (correct on POSIX and Windows; os.kill(pid, 0) on
    Windows would send CTRL_C_EVENT)."""
    if pid <= 0:
        return False
    if os.name == "nt":  # pragma: no cover - Windows
        import ctypes

        handle = ctypes.windll.kernel32.OpenProcess(0x1000, False, pid)  # PROCESS_QUERY_LIMITED_INFORMATION
        if not handle:
            return False
        code = ctypes.c_ulong()
        ctypes.windll.kernel32.GetExitCodeProcess(handle, ctypes.byref(code))
        ctypes.windll.kernel32.CloseHandle(handle)
        return code.value == 259  # STILL_ACTIVE
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _text(v) -> str:
    return v.decode("utf-8", "replace") if isinstance(v, bytes) else str(v)


@dataclass
class Ending:
    status: str  # completed, aborted, failed, running, interrupted
    reason: str
    end_time: str | None
    watchdog: list[str] = field(default_factory=list)  # what a watchdog did, from its log
    stop_kind: str = ""  # lab/schema.py STOP_KINDS


def watchdog_log(path: str | Path) -> list[str]:
    p = Path(path)
    log = p.with_name(p.name + ".watchdog.log")
    try:
        return log.read_text(encoding="utf-8").splitlines() if log.exists() else []
    except OSError:
        return []


def ending(f: h5py.File, path: str | Path) -> Ending:
    st = f["status"] if "status" in f else None
    status = _text(st["state"][()]) if st is not None else "?"
    reason = _text(st["reason"][()]) if st is not None else ""
    end = _text(st["end_time"][()]) if st is not None else ""
    kind = _text(st["stop_kind"][()]) if st is not None and "stop_kind" in st else ""
    side = sidecar_path(path)
    if status in ("running", "?") and side.exists():  # the file could not take its ending, or never got it
        try:
            rec = json.loads(side.read_text(encoding="utf-8"))
            status, reason, end = str(rec["status"]), str(rec["reason"]), str(rec.get("end_time", ""))
            kind = str(rec.get("stop_kind", kind))
        except (OSError, ValueError, KeyError, TypeError):
            pass
    wd = watchdog_log(path)
    if status == "running":
        a = f.attrs
        same_host = _text(a.get("writer_host", "")) == socket.gethostname()
        if not (same_host and pid_alive(int(a.get("writer_pid", -1)))):
            status = "interrupted"
            reason = "the writer stopped before closing the file (crash or kill); samples up to the last flush"
            trips = [line for line in wd if "TRIP" in line or "safe state" in line or "RELEASED" in line]
            if trips:
                reason += "; watchdog: " + " | ".join(t.split(": ", 1)[-1] for t in trips)
    return Ending(status, reason, end or None, wd, kind)


def metadata_problems(f: h5py.File) -> list[str]:
    """What of the metadata the writer hashed (``metadata_sha256``) no longer matches its digest."""
    try:
        stored = json.loads(_text(f.attrs["metadata_sha256"]))
    except KeyError:
        return []  # written before the digests were kept
    except (ValueError, OSError) as exc:
        return [f"metadata_sha256: unreadable ({exc})"]
    try:
        now = metadata_digests(f)
    except (OSError, ValueError) as exc:
        return [f"metadata: unreadable ({exc})"]
    if not isinstance(stored, dict):
        return ["metadata_sha256: not a JSON object"]
    return [f"{name}: its SHA-256 does not match the one written with the run (changed or corrupt)"
            for name in sorted(set(stored) | set(now)) if stored.get(name) != now.get(name)]


def bench_resolved(f: h5py.File, path: str | Path) -> dict:
    """The bench as the run used it (lab.runmeta.resolved_bench), as stored in the file, once its
    digest is checked: a flipped bit here would change every fit and report silently."""
    bad = [p for p in metadata_problems(f) if p.startswith(("bench_resolved", "metadata"))]
    if bad:
        raise RunFileError(f"{path}: {'; '.join(bad)}: not trusted")
    try:
        return json.loads(_text(f.attrs["bench_resolved"]))
    except (KeyError, ValueError) as exc:
        raise RunFileError(f"{path}: no readable bench_resolved attribute (a file from before schema 2.0?): "
                           f"{exc}") from None


def segments(f: h5py.File) -> np.ndarray | None:
    """The plan's segments table (lab/schema.py SEGMENTS), None in a file without one."""
    return f["plan/segments"][()] if "plan" in f and "segments" in f["plan"] else None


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
    invalid_readings: int = 0  # laser readings that were not valid
    watchdog: list[str] = field(default_factory=list)
    acquisition: str = "software"  # how the samples were timed: "daq" (the DAQ's clock) or "software"
    serial_check: dict | None = None  # the serial cross-check of the analog laser scale (clocked runs)

    def to_json_dict(self) -> dict:
        return self.__dict__.copy()


def sample_count(f: h5py.File) -> int:
    return min((f["samples"][fl.name].shape[0] for fl in SAMPLES if fl.name in f["samples"]), default=0)


def read_samples(f: h5py.File) -> dict[str, np.ndarray]:
    n = sample_count(f)
    return {k: f["samples"][k][:n] for k in f["samples"]}


def serial_crosscheck(f: h5py.File, n: int) -> dict | None:
    """The LK-G's serial readings against the analog ones taken at the same time (where the analog
    reading is steady within ±10 samples): slope and offset of analog on serial, rms difference."""
    if "laser_serial" not in f or f["laser_serial/time"].shape[0] == 0 or n < 21:
        return None
    ts, xs = f["laser_serial/time"][:], f["laser_serial/displacement"][:]
    t, x = f["samples/time"][:n], f["samples/displacement"][:n]
    k = np.clip(np.searchsorted(t, ts), 10, n - 11)
    steady = np.abs(x[k + 10] - x[k - 10]) < 10e-6
    ok = np.isfinite(xs) & np.isfinite(x[k]) & steady
    out = {"readings": int(ts.size), "compared": int(ok.sum()), "units": {"offset": "m", "rms_difference": "m"}}
    if ok.sum() >= 3 and np.ptp(xs[ok]) > 0:
        slope, offset = np.polyfit(xs[ok], x[k][ok], 1)
        out.update(slope=float(slope), offset=float(offset),
                   rms_difference=float(np.sqrt(np.mean((x[k][ok] - xs[ok]) ** 2))))
    return out


def summarise(path: str | Path) -> RunSummary:
    with open_run(path) as f:
        try:
            e = ending(f, path)
            a = f.attrs
            n = sample_count(f)
            t = f["samples"]["time"]
            duration = float(t[n - 1]) if n else 0.0
            invalid = int(np.count_nonzero(f["samples"]["laser_state"][:n])) if "laser_state" in f["samples"] else 0
            acq = json.loads(_text(a["acquisition"])) if "acquisition" in a else {"clock": "software"}
            clock = f"daq at {acq['rate']:g} S/s" if acq.get("clock") == "daq" else "software"
            return RunSummary(str(path), e.status, e.reason, _text(a.get("protocol_name", "")),
                              _text(a.get("protocol_kind", "")), n,
                              {k: _text(f["samples"][k].attrs.get("units", "?")) for k in f["samples"]},
                              _text(a.get("start_time", "")), e.end_time, duration, invalid, e.watchdog,
                              clock, serial_crosscheck(f, n))
        except (OSError, KeyError, ValueError, TypeError, IndexError) as exc:
            raise RunFileError(f"{path}: corrupt run file ({type(exc).__name__}: {exc})") from None


def verify(path: str | Path) -> list[str]:
    """Read every dataset in full, checking HDF5's checksums: the problems found (none: intact)."""
    problems: list[str] = []
    with open_run(path) as f:
        names: list[str] = []
        try:
            f.visit(names.append)
        except Exception as exc:  # noqa: BLE001
            return [f"the file's index cannot be walked ({type(exc).__name__}: {exc})"]
        for name in names:
            try:
                obj = f[name]
                dict(obj.attrs)
                if isinstance(obj, h5py.Dataset):
                    obj[()]
                    if obj.name.startswith("/samples/") and obj.fletcher32 is False:
                        problems.append(f"{name}: no checksum (written before schema 2.0)")
            except Exception as exc:  # noqa: BLE001 - any failure to read is a finding
                problems.append(f"{name}: {type(exc).__name__}: {exc}")
        try:
            dict(f.attrs)
            problems += metadata_problems(f)
        except Exception as exc:  # noqa: BLE001
            problems.append(f"root attributes: {type(exc).__name__}: {exc}")
    return problems

