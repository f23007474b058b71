"""Where numba keeps compiled kernels: a place that can be written, and one per version of the sources.

numba caches next to the source (``__pycache__``), else under ``NUMBA_CACHE_DIR`` or the user's
cache folder. With none writable (a system-wide install, a read-only home) every ``cache=True``
kernel raises at import, so that ``lab --help`` itself is a traceback. And numba checks a cached
kernel only against its own file: a kernel that calls (inlines) one from another module keeps the
old code after that other module changes (measured: after an update of analysis/layer_sum.py,
layers.force_q still used the old rule). :func:`ensure` runs before any kernel is defined and
points ``NUMBA_CACHE_DIR`` at a folder named after a hash of the package's sources, inside the
package's ``__pycache__`` or a given ``NUMBA_CACHE_DIR``, else a private folder in the system's
temporary directory. In the package's own ``__pycache__`` the folders of other versions are stale
(this tree's sources changed) and are removed; a given or temporary folder may serve other checkouts
at once, so there every version keeps its folder (~3 MB each).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import tempfile
from pathlib import Path

PREFIX = "springroll-kernels-"


def writable(folder: Path) -> bool:
    """Whether a file can be created in ``folder`` (made if missing); tried, not guessed from modes."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe-"):
            return True
    except OSError:
        return False


def source_stamp(package_dir: Path) -> str:
    """A hash of every module of the package: any edit gives the kernels a new cache."""
    h = hashlib.sha256()
    for f in sorted(package_dir.glob("*.py")):
        h.update(f.name.encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:16]


def ensure(package_dir: Path, env: dict | None = None, probe=writable) -> str:
    """Set NUMBA_CACHE_DIR in ``env`` (default os.environ) to this version's kernel folder, the first of
    (given NUMBA_CACHE_DIR or the package's __pycache__)/PREFIX<hash>, then the temporary directory's,
    that can be written; returns it. In the package's own __pycache__, other versions' folders are
    removed (best effort): no other tree uses them."""
    env = os.environ if env is None else env
    stamp = source_stamp(package_dir)
    given = env.get("NUMBA_CACHE_DIR")
    if given and Path(given).name.startswith(PREFIX):  # a folder ensure() chose, inherited by a child process:
        given = str(Path(given).parent)  # its root (not a folder nested inside it, compiled all over again)
    uid = os.getuid() if hasattr(os, "getuid") else os.getpid()
    roots = [Path(given)] if given else [package_dir / "__pycache__"]
    roots.append(Path(tempfile.gettempdir()) / f"springroll-numba-{uid}")
    for root in roots:
        folder = root / f"{PREFIX}{stamp}"
        if probe(folder):
            if root == package_dir / "__pycache__":
                _prune(root, folder)
            break
    else:
        folder = Path(tempfile.mkdtemp(prefix="numba-"))
    env["NUMBA_CACHE_DIR"] = str(folder)
    if env is os.environ and "numba" in sys.modules:  # numba read its configuration already
        from numba.core import config

        config.reload_config()
    return str(folder)


def _prune(root: Path, keep: Path) -> None:
    try:
        for old in root.glob(f"{PREFIX}*"):
            if old != keep:
                shutil.rmtree(old, ignore_errors=True)
    except OSError:
        pass


def cold(package_dir: Path, env: dict | None = None) -> bool:
    """Whether no compiled kernel of this version is cached yet (the first run compiles them all)."""
    env = os.environ if env is None else env
    given = env.get("NUMBA_CACHE_DIR")
    folder = Path(given) if given else package_dir / "__pycache__"
    if folder.name != f"{PREFIX}{source_stamp(package_dir)}":  # before ensure(): this version's folder within
        folder = folder / f"{PREFIX}{source_stamp(package_dir)}"
    return not any(folder.rglob("curve_kernel.*.nbi"))


def note_if_cold(package_dir: Path) -> None:
    """A one-line note on stderr before a first run compiles the kernels (~10 s of silence otherwise)."""
    if cold(package_dir):
        print("note: compiling the numerical kernels (first run only; they are cached for the next)",
              file=sys.stderr, flush=True)
