"""Open a run file for SWMR reading with a bounded number of metadata read attempts.

A SWMR reader re-reads metadata whose checksum fails, because a live writer may be half-way
through a flush; HDF5's default is 100 attempts with a growing pause between them, so one flipped
bit in an interrupted file can hold a read for many minutes. The attempts are a file-access
property (``H5Pset_metadata_read_attempts``) that h5py does not wrap, so it is set through the
HDF5 library h5py itself loaded. Where that library cannot be found (an unusual build), the
file opens as h5py would, unbounded.
"""

from __future__ import annotations

import ctypes
import functools
import glob
import os
import sys
from pathlib import Path

import h5py
from h5py import h5f, h5p

READ_ATTEMPTS = 10  # enough for a live writer's torn flush; a corrupt block fails in milliseconds


def _candidates() -> list[str]:
    """Where a wheel or a conda build keeps the HDF5 library h5py links (Linux, macOS, Windows)."""
    here = Path(h5py.__file__).parent
    patterns = [here.parent / "h5py.libs" / "libhdf5-*", here / ".dylibs" / "libhdf5*", here / "hdf5*.dll",
                Path(sys.prefix) / "lib" / "libhdf5.so*", Path(sys.prefix) / "Library" / "bin" / "hdf5*.dll"]
    found = [p for pat in patterns for p in sorted(glob.glob(str(pat))) if "_hl" not in Path(p).name]
    return found


@functools.cache
def _set_attempts():
    """The library's ``H5Pset_metadata_read_attempts``, if it is the instance h5py uses, else None."""
    probe = h5p.create(h5p.FILE_ACCESS)
    for path in _candidates():
        try:
            lib = ctypes.CDLL(path)
            setter, getter = lib.H5Pset_metadata_read_attempts, lib.H5Pget_metadata_read_attempts
        except (OSError, AttributeError):
            continue
        setter.argtypes, setter.restype = [ctypes.c_int64, ctypes.c_uint], ctypes.c_int
        getter.argtypes, getter.restype = [ctypes.c_int64, ctypes.POINTER(ctypes.c_uint)], ctypes.c_int
        got = ctypes.c_uint(0)
        # another instance of the library knows nothing of h5py's identifiers: the probe fails there
        if setter(probe.id, 3) >= 0 and getter(probe.id, ctypes.byref(got)) >= 0 and got.value == 3:
            return setter
    return None


def open_swmr_read(path: str | Path) -> h5py.File:
    """``h5py.File(path, "r", swmr=True)``, each metadata read tried at most READ_ATTEMPTS times."""
    setter = _set_attempts()
    if setter is None:
        return h5py.File(path, "r", swmr=True)
    fapl = h5p.create(h5p.FILE_ACCESS)
    if setter(fapl.id, READ_ATTEMPTS) < 0:
        return h5py.File(path, "r", swmr=True)
    fid = h5f.open(os.fsencode(str(path)), h5f.ACC_RDONLY | h5f.ACC_SWMR_READ, fapl=fapl)
    return h5py.File(fid)
