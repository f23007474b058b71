"""Running a shipped protocol on a bench in-process (virtual clock), for tests."""

from __future__ import annotations

from pathlib import Path

from lab.engine import RunResult, run
from lab.recorder import Recorder
from lab.rig import Rig
from protocols.load import library_protocol, load_protocol
from protocols.validate import validate


def execute_on(tmp: Path, name: str, cfg) -> tuple[RunResult, object]:
    """Run the shipped protocol ``name`` on ``cfg``; returns the result and the simulator (its truth)."""
    proto, text = load_protocol(library_protocol(name))
    plan, _ = validate(proto, cfg.limits)
    rig = Rig(cfg)
    path = Path(tmp) / f"{name}.h5"
    rec = Recorder(path, {"protocol": text, "protocol_kind": proto.kind}, clock_kind="virtual")
    try:
        res = run(proto, plan, rig, rec, armed=True)
        rig.sim.clock.sleep(0.01)
        rig.sim.advance()
        return res, rig.sim
    finally:
        rig.close()
