"""Read a run file that a crashed writer left flagged "open for writing", as ``h5clear -s -i`` would.

HDF5 (superblock version 2 and 3, which ``libver="latest"`` writes) keeps file-consistency flags
in the superblock; a writer that dies outside SWMR leaves them set and HDF5 then refuses to open
the file. h5py cannot clear them, so this module does it on a *copy* (the original is never
modified): flags byte set to 0, the stored end-of-file address raised to at least the real size
(``-i``) or the copy padded up to it, and the superblock's Jenkins lookup3 checksum recomputed.

Superblock layout (HDF5 File Format Specification, "Superblock Version 2 and 3"): signature (8),
version (1), size of offsets (1), size of lengths (1), consistency flags (1), base address,
superblock extension address, end-of-file address, root group object header address (one offset
each), checksum (4).
"""

from __future__ import annotations

import os
import shutil
import struct
import tempfile
from pathlib import Path

SIGNATURE = b"\x89HDF\r\n\x1a\n"
M = 0xFFFFFFFF


def _rot(x: int, k: int) -> int:
    return ((x << k) | (x >> (32 - k))) & M


def lookup3(data: bytes, initval: int = 0) -> int:
    """Bob Jenkins' lookup3 ``hashlittle``, as HDF5's H5_checksum_lookup3."""
    n = len(data)
    a = b = c = (0xDEADBEEF + n + initval) & M
    i = 0
    while n > 12:
        a = (a + int.from_bytes(data[i:i + 4], "little")) & M
        b = (b + int.from_bytes(data[i + 4:i + 8], "little")) & M
        c = (c + int.from_bytes(data[i + 8:i + 12], "little")) & M
        a = (a - c) & M; a ^= _rot(c, 4); c = (c + b) & M  # noqa: E702
        b = (b - a) & M; b ^= _rot(a, 6); a = (a + c) & M  # noqa: E702
        c = (c - b) & M; c ^= _rot(b, 8); b = (b + a) & M  # noqa: E702
        a = (a - c) & M; a ^= _rot(c, 16); c = (c + b) & M  # noqa: E702
        b = (b - a) & M; b ^= _rot(a, 19); a = (a + c) & M  # noqa: E702
        c = (c - b) & M; c ^= _rot(b, 4); b = (b + a) & M  # noqa: E702
        n -= 12
        i += 12
    if n == 0:
        return c
    tail = data[i:i + n] + bytes(12 - n)
    a = (a + int.from_bytes(tail[0:4], "little")) & M
    b = (b + int.from_bytes(tail[4:8], "little")) & M
    c = (c + int.from_bytes(tail[8:12], "little")) & M
    c ^= b; c = (c - _rot(b, 14)) & M  # noqa: E702
    a ^= c; a = (a - _rot(c, 11)) & M  # noqa: E702
    b ^= a; b = (b - _rot(a, 25)) & M  # noqa: E702
    c ^= b; c = (c - _rot(b, 16)) & M  # noqa: E702
    a ^= c; a = (a - _rot(c, 4)) & M  # noqa: E702
    b ^= a; b = (b - _rot(a, 14)) & M  # noqa: E702
    c ^= b; c = (c - _rot(b, 24)) & M  # noqa: E702
    return c


def superblock(raw: bytes) -> tuple[int, int, int, int]:
    """(version, size of offsets, flags, end-of-file address) of a v2/v3 superblock; ValueError otherwise."""
    if raw[:8] != SIGNATURE:
        raise ValueError("no HDF5 signature at offset 0")
    version, so = raw[8], raw[9]
    if version not in (2, 3) or so not in (4, 8):
        raise ValueError(f"superblock version {version} (offsets {so} bytes): only versions 2 and 3 are repaired")
    fmt = "<I" if so == 4 else "<Q"
    eof = struct.unpack_from(fmt, raw, 12 + 2 * so)[0]
    end = 12 + 4 * so
    if struct.unpack_from("<I", raw, end)[0] != lookup3(raw[:end]):
        raise ValueError("the superblock's checksum does not match: not a flag left by a crash")
    return version, so, raw[11], eof


def cleared(raw: bytes, size: int) -> bytes:
    """The superblock bytes with the flags cleared and the end-of-file address at least ``size``."""
    _, so, _, eof = superblock(raw)
    fmt = "<I" if so == 4 else "<Q"
    end = 12 + 4 * so
    b = bytearray(raw[:end + 4])
    b[11] = 0
    struct.pack_into(fmt, b, 12 + 2 * so, max(eof, size))
    struct.pack_into("<I", b, end, lookup3(bytes(b[:end])))
    return bytes(b)


def open_flagged_copy(path: str | Path):
    """An h5py.File (read-only) on a repaired temporary copy of ``path``; the original is untouched."""
    import h5py

    p = Path(path)
    with open(p, "rb") as f:
        raw = f.read(64)
    superblock(raw)  # raises ValueError for anything but a v2/v3 superblock with a good checksum
    fd, tmp = tempfile.mkstemp(suffix=".h5", prefix="lab-repaired-")
    os.close(fd)
    try:
        shutil.copyfile(p, tmp)
        size = os.path.getsize(tmp)
        _, _, _, eof = superblock(raw)
        fixed = cleared(raw, size)
        with open(tmp, "r+b") as f:
            f.write(fixed)
            if eof > size:  # the writer died before the file reached its recorded end: pad it
                f.truncate(eof)
        h = h5py.File(tmp, "r")
    except BaseException:
        os.unlink(tmp)
        raise
    if os.name == "posix":
        os.unlink(tmp)  # the open file stays readable; nothing is left behind
    return h
