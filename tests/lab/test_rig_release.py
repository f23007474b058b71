"""`lab rig status|release`: a watchdog retrying a dead run's safe state is freed by a person, a run never."""

from __future__ import annotations

import random
import subprocess
import sys

import pytest

from lab.cli import main
from lab.config import BENCHES

HOLDER = """
import signal, sys, time
from lab.locks import RigLock, claim
lock = RigLock(sys.argv[2:])
for fd in lock.fds:
    claim(fd, role=sys.argv[1])
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
print("held", flush=True)
time.sleep(60)
"""


@pytest.fixture
def bench(tmp_path):
    """The example hardware bench at an address no other test uses, with its laser on a file of its own."""
    port = random.randrange(20000, 60000)
    laser = tmp_path / "ttyLASER"
    laser.touch()
    text = (BENCHES / "example_hardware.toml").read_text()
    text = text.replace("TCPIP0::192.168.1.20::5025::SOCKET", f"TCPIP0::127.0.0.1::{port}::SOCKET")
    text = text.replace('port = "/dev/ttyUSB0"', f'port = "{laser}"')
    path = tmp_path / "rig.toml"
    path.write_text(text)
    return path, [f"TCPIP0::127.0.0.1::{port}::SOCKET", str(laser)]


def hold(role: str, keys: list[str]) -> subprocess.Popen:
    p = subprocess.Popen([sys.executable, "-c", HOLDER, role, *keys], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    return p


def test_release_ends_the_watchdog_that_holds_the_rig_and_frees_it(bench, capsys):
    path, keys = bench
    wd = hold("watchdog", keys)
    try:
        assert main(["rig", "status", "--bench", str(path)]) == 0
        assert f"held by watchdog pid {wd.pid}" in capsys.readouterr().out
        assert main(["rig", "release", "--bench", str(path), "--yes"]) == 0
        assert "released" in capsys.readouterr().out
        assert wd.wait(timeout=5) == 0  # it was asked (SIGTERM), not killed
        assert main(["rig", "status", "--bench", str(path)]) == 0
        assert "no process holds" in capsys.readouterr().out
    finally:
        wd.kill()


def test_release_never_ends_a_run_and_asks_for_the_word_on_a_terminal(bench, capsys, monkeypatch):
    path, keys = bench
    run = hold("run", keys)
    try:
        assert main(["rig", "release", "--bench", str(path), "--yes"]) == 2
        assert "a run is stopped with Ctrl-C" in capsys.readouterr().err
        assert run.poll() is None
    finally:
        run.kill()
    wd = hold("watchdog", keys)
    try:  # without --yes and without a terminal: refused, the watchdog untouched
        monkeypatch.setattr(sys.stdin, "isatty", lambda: False)
        assert main(["rig", "release", "--bench", str(path)]) == 2
        assert "give --yes" in capsys.readouterr().err
        assert wd.poll() is None
    finally:
        wd.kill()
