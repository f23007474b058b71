"""Put this folder on PYTHONPATH with LAB_BLOCK=... to take away what Windows does not have:

- ``pty``: the module is unimportable for everyone;
- ``fcntl@ours``: unimportable from this project's packages only (pyserial needs it on POSIX);
- ``os.pwrite``: the attribute is removed (POSIX-only functions and signals).
"""

import builtins
import os
import sys

ENTRIES = [m for m in os.environ.get("LAB_BLOCK", "").split(",") if m]
OURS = ("lab", "drivers", "analysis", "protocols")
BLOCKED = {m for m in ENTRIES if "@" not in m and "." not in m}
BLOCKED_FOR_US = {m.split("@")[0] for m in ENTRIES if m.endswith("@ours")}
REMOVED = [m for m in ENTRIES if "." in m and "@" not in m]


class _Blocker:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"{name} is blocked (LAB_BLOCK): this platform has no such module")
        return None


if BLOCKED:
    for m in list(sys.modules):
        if m.split(".")[0] in BLOCKED:
            del sys.modules[m]
    sys.meta_path.insert(0, _Blocker())

if BLOCKED_FOR_US:
    _import = builtins.__import__

    def _guarded(name, globals=None, locals=None, fromlist=(), level=0):
        importer = (globals or {}).get("__name__", "") or ""
        if level == 0 and name.split(".")[0] in BLOCKED_FOR_US and importer.split(".")[0] in OURS:
            raise ImportError(f"{name} is blocked for {importer} (LAB_BLOCK): this platform has no such module")
        return _import(name, globals, locals, fromlist, level)

    builtins.__import__ = _guarded

for entry in REMOVED:
    module, attr = entry.split(".", 1)
    mod = __import__(module)
    if hasattr(mod, attr):
        delattr(mod, attr)
