"""`lab` where there is no pty, tty or termios (Windows): it imports, runs the simulated bench over
socket://, and runs the hardware path against a served rig. pyserial itself needs termios on
POSIX, so the runs block pty and tty only; the imports block all three."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from lab.config import BENCHES
from lab.runfile import summarise
from tests.support.served import HOLD, ServedRig, lab_command, protocol

BLOCKER = Path(__file__).resolve().parents[1] / "support" / "blocker"


def _lab(*args, block: str, cwd=None):
    env = {**os.environ, "PYTHONPATH": str(BLOCKER), "LAB_BLOCK": block}
    return subprocess.run([*lab_command(), *args], capture_output=True, text=True, timeout=300, env=env, cwd=cwd)


def test_the_blocker_blocks():
    p = _lab("run", "--help", block="tqdm")
    assert p.returncode != 0 and "blocked" in p.stderr


def test_lab_imports_and_answers_without_pty_tty_termios(tmp_path):
    for args in (["--version"], ["--help"], ["model", "--preset", "table1", "--voltages", "1kV,2kV", "--json"],
                 ["run", "--help"], ["sim", "serve", "--help"]):
        p = _lab(*args, block="pty,tty,termios")
        assert p.returncode == 0, (args, p.stderr)
    bad = tmp_path / "x.h5"
    bad.write_bytes(b"not hdf5")
    p = _lab("inspect", str(bad), block="pty,tty,termios")
    assert p.returncode == 2 and "not an HDF5 file" in p.stderr


def test_the_simulated_bench_runs_over_socket_without_a_pty(tmp_path):
    bench = tmp_path / "sock.toml"
    bench.write_text((BENCHES / "simulated.toml").read_text().replace("seed = 1", 'seed = 1\nlaser_transport = "socket"'))
    p = _lab("run", "gripper_holds", "--bench", str(bench), "--out", str(tmp_path / "runs"), "--quiet",
             block="pty,tty")
    assert p.returncode == 0, p.stderr
    s = summarise(next((tmp_path / "runs").glob("*.h5")))
    assert s.status == "completed" and s.invalid_readings == 0


# what Python 3.11 on Windows lacks that the armed hardware path could reach. Left untested here:
# the msvcrt branch of lab.locks (fcntl stays: pyserial uses it on POSIX, and the lock needs one of
# the two), and the watchdog process, which runs as python -I and so never reads PYTHONPATH
WINDOWS = ("pty,tty,termios@ours,os.pwrite,os.pread,os.fchmod,os.getuid,os.killpg,os.setsid,"
           "signal.SIGHUP,signal.SIGQUIT,signal.SIGUSR1,signal.SIGUSR2,signal.SIGALRM,signal.SIGTSTP,"
           "signal.SIGKILL,signal.SIGSTOP")


def test_the_blocker_takes_attributes_and_our_imports_away(tmp_path):
    p = _lab("run", "--help", block="fcntl@ours,os.pwrite")
    assert p.returncode == 0, p.stderr
    code = "import os, fcntl, serial; print(hasattr(os, 'pwrite'))\nimport lab.locks"
    env = {**os.environ, "PYTHONPATH": str(BLOCKER), "LAB_BLOCK": "fcntl@ours,os.pwrite"}
    q = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                       cwd=Path(__file__).resolve().parents[2])
    assert q.stdout.strip() == "False" and q.returncode == 0, q.stderr  # lab.locks imports fcntl lazily
    lock = f"from lab.locks import RigLock\nRigLock([], lock_dir={str(tmp_path)!r}).add('host:10.0.0.1')"
    r = subprocess.run([sys.executable, "-c", lock],
                       capture_output=True, text=True, env=env, cwd=Path(__file__).resolve().parents[2])
    assert "blocked for lab.locks" in r.stderr


@pytest.mark.skipif(os.name != "posix", reason="the served rig's signals are POSIX")
def test_the_hardware_path_runs_armed_without_what_windows_lacks(tmp_path):
    rig = ServedRig(tmp_path, laser="socket")
    try:
        p = _lab("run", str(protocol(tmp_path, HOLD.replace("hold = 120.0", "hold = 2.0"))), "--bench", str(rig.bench),
                 "--arm", "--uncommissioned", "--out", str(tmp_path / "runs"), "--quiet", block=WINDOWS)
        assert p.returncode == 0, p.stderr
        assert summarise(next((tmp_path / "runs").glob("*.h5"))).status == "completed"
        assert abs(rig.output_now()) <= 1.0
    finally:
        rig.close()


def test_numba_gets_a_writable_cache_when_nothing_else_is(tmp_path):
    from analysis.numba_cache import ensure, writable

    ok = tmp_path / "ok"
    env: dict = {}
    chosen = ensure(ok, env)  # the package folder works: this version's folder in its __pycache__
    assert Path(chosen).parent == ok / "__pycache__" and env["NUMBA_CACHE_DIR"] == chosen
    env = {"NUMBA_CACHE_DIR": "/dev/null/not-a-folder"}  # a given folder that cannot be made
    chosen = ensure(tmp_path / "ro", env, probe=lambda p: "ro" not in p.parts and writable(p))
    assert chosen and env["NUMBA_CACHE_DIR"] == chosen and writable(Path(chosen))
    env = {}
    chosen = ensure(tmp_path / "ro", env, probe=lambda p: "ro" not in p.parts and writable(p))  # read-only install
    assert chosen and env["NUMBA_CACHE_DIR"] == chosen


def test_an_edit_to_any_module_gives_the_kernels_a_new_cache(tmp_path):
    """numba checks a cached kernel against its own file only: one that inlines another module's kernel
    would keep the old code after that module changed. The cache folder is named after all the sources,
    and the old version's folder goes."""
    from analysis.numba_cache import PREFIX, ensure

    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "a.py").write_text("x = 1\n")
    (pkg / "b.py").write_text("y = 2\n")
    first = Path(ensure(pkg, {}))
    (first / "kernel.nbi").write_text("cached")
    assert Path(ensure(pkg, {})) == first and (first / "kernel.nbi").exists()  # unchanged: the same cache
    (pkg / "b.py").write_text("y = 3\n")  # only the other module changes
    second = Path(ensure(pkg, {}))
    assert second != first and second.name.startswith(PREFIX) and not first.exists()  # this tree's: stale
    shared = tmp_path / "shared"  # a given NUMBA_CACHE_DIR may serve other checkouts: their folders stay
    third = Path(ensure(pkg, {"NUMBA_CACHE_DIR": str(shared)}))
    (pkg / "b.py").write_text("y = 4\n")
    fourth = Path(ensure(pkg, {"NUMBA_CACHE_DIR": str(shared)}))
    assert third.parent == fourth.parent == shared and third != fourth and third.exists()


def test_a_child_process_keeps_the_kernel_folder_its_parent_chose(tmp_path):
    """A process that ran ensure() passes NUMBA_CACHE_DIR (this version's folder) to the processes it
    starts (lab run from the tests, the benches' workers): they use that folder, not a new one inside it
    (which they compiled all over again), in the package's __pycache__ and in a given folder alike."""
    from analysis.numba_cache import ensure

    pkg = tmp_path / "pkg"
    pkg.mkdir()
    (pkg / "a.py").write_text("x = 1\n")
    for env in ({}, {"NUMBA_CACHE_DIR": str(tmp_path / "shared")}):
        parent = ensure(pkg, env)
        child_env = dict(env)  # what a child inherits: NUMBA_CACHE_DIR as the parent set it
        assert ensure(pkg, child_env) == parent == child_env["NUMBA_CACHE_DIR"]
        assert not any(Path(parent).iterdir())  # nothing nested inside


def test_lab_model_runs_with_an_unusable_numba_cache_dir(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": "/dev/null/not-a-folder"}
    p = subprocess.run([*lab_command(), "model", "--preset", "table1", "--voltages", "1kV"], capture_output=True,
                       text=True, timeout=300, env=env)
    assert p.returncode == 0, p.stderr


def test_a_first_run_says_the_kernels_are_compiling(tmp_path):
    """A cold cache gets a one-line note on stderr (a first start is otherwise silent for seconds);
    a warm one gets none."""
    import sys

    from analysis.numba_cache import cold

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache")}
    assert cold(Path("analysis"), env)
    code = "from analysis.curve import analyse; from analysis.actuator import TABLE1; analyse(TABLE1, [1.0])"
    first = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert first.returncode == 0 and "compiling the numerical kernels" in first.stderr
    assert not cold(Path("analysis"), env)
    second = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300)
    assert second.returncode == 0 and "compiling" not in second.stderr
