"""Put this folder on PYTHONPATH with LAB_BLOCK=pty,tty,termios to make those modules unimportable,
as on Windows (where LK-Navigator and most NI-DAQmx benches live)."""

import os
import sys

BLOCKED = {m for m in os.environ.get("LAB_BLOCK", "").split(",") if m}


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
