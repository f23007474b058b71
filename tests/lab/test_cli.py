"""The command line's start-up: `lab --version` and `lab --help` import none of the commands (no
numpy, numba, SciPy or h5py), and the one-line help they list is each command's own."""

from __future__ import annotations

from tests.support import inproc

import subprocess
import sys
from pathlib import Path

from lab import cli

PROBE = """
import sys
from pathlib import Path
from lab import cli
try:
    cli.main([{arg!r}])
except SystemExit:
    pass
heavy = sorted(m for m in ("numpy", "numba", "scipy", "h5py", "pydantic", "pyvisa") if m in sys.modules)
print("HEAVY", ",".join(heavy))
"""


def _heavy(arg: str) -> str:
    p = subprocess.run([sys.executable, "-c", PROBE.format(arg=arg)], capture_output=True, text=True, timeout=120)
    line = next(ln for ln in p.stdout.splitlines() if ln.startswith("HEAVY"))
    return line[len("HEAVY"):].strip()


def test_version_and_help_import_no_command():
    assert _heavy("--version") == ""
    assert _heavy("--help") == ""


def test_the_listed_help_is_each_commands_own():
    full = cli.build_parser()  # every module imported
    sub = next(a for a in full._actions if a.dest == "command")
    own = {c.dest: c.help for c in sub._choices_actions}
    assert own == {name: h for name, (_, h) in cli.COMMANDS.items()}


def test_the_command_is_the_first_word_that_is_not_an_option():
    assert cli._command_of(["--version"]) == "" and cli._command_of(["fit", "run.h5", "--free", "model"]) == "fit"


def test_every_command_speaks_json(tmp_path):
    import json

    def run(*args):
        p = inproc.lab(*args)  # in this process: the subject is what each command prints
        assert p.returncode == 0, p.stderr
        return json.loads(p.stdout)  # stdout holds the JSON alone: progress and events go to stderr

    r = run("run", "gripper_holds", "--out", str(tmp_path), "--json")
    assert r["status"] == "completed" and r["stop_kind"] == "protocol_finished" and Path(r["path"]).exists()
    d = run("design", "--out", str(tmp_path / "design"), "--resolution", "21", "--json")
    assert set(d["sweeps"]) >= {"wire_diameter", "active_layers"} and d["units"]["failure_voltage"] == "V"
    rep = run("report", r["path"], "--json", "--figure", str(tmp_path / "r.png"))
    assert len(rep["creep"]) == 3 and rep["creep"][0]["units"]["rate"] == "m/s" and Path(rep["figure"]).exists()
    i = run("instruments", "--json")
    assert set(i) == {"visa", "serial", "nidaqmx"} and isinstance(i["nidaqmx"]["available"], bool)
