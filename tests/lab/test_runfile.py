"""A run file describes itself: readers take every fact from it, never from re-parsed TOML."""

from __future__ import annotations

from tests.support import inproc

import json
import shutil
import subprocess

import h5py
import pytest

from lab.config import BENCHES
from lab.runfile import bench_resolved, ending, open_run, segments
from lab.schema import STOP_KINDS
from protocols.load import library_protocol, load_protocol
from protocols.plan import compile_plan


def _lab(*args, cwd=None):
    return inproc.lab(*args, cwd=cwd)  # the command's output and exit code, in this process


@pytest.fixture(scope="module")
def ramp_file(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    p = _lab("run", "bending_ramp_2_6kV", "--out", str(out), "--quiet")
    assert p.returncode == 0, p.stderr
    return next(out.glob("*.h5"))


def test_the_file_holds_the_resolved_bench_the_plan_and_how_it_stopped(ramp_file):
    with open_run(ramp_file) as f:
        b = bench_resolved(f, ramp_file)
        seg = segments(f)
        e = ending(f, ramp_file)
        versions = json.loads(f.attrs["package_versions"])
        units = json.loads(f["plan/segments"].attrs["units"])
    assert b["amplifier"]["gain"] == 1000.0 and b["units"]["amplifier.gain"] == "V/V"
    assert b["laser"]["surface"] == "active" and b["actuator"]["shear_modulus"] == 15e3
    plan = compile_plan(load_protocol(library_protocol("bending_ramp_2_6kV"))[0])
    assert len(seg) == len(plan) and [r["level"] for r in seg] == [s.level for s in plan]
    assert units["start"] == "s" and units["level"] == "V"
    assert e.status == "completed" and e.stop_kind == "breakdown" and e.stop_kind in STOP_KINDS
    assert "numpy" in versions and "h5py" in versions


def test_report_and_fit_need_no_toml_text(ramp_file, tmp_path):
    bare = tmp_path / "bare.h5"
    shutil.copy(ramp_file, bare)
    with h5py.File(bare, "r+") as f:
        for key in ("bench", "protocol", "actuator"):
            del f.attrs[key]
    rep = _lab("report", str(bare), "--figure", str(tmp_path / "r.png"))
    assert rep.returncode == 0, rep.stderr
    assert "breakdown at" in rep.stdout and "max angle" in rep.stdout
    fit = _lab("fit", str(bare), "--free", "shear_modulus", "--json")
    assert fit.returncode == 0, fit.stderr
    assert "shear_modulus" in json.loads(fit.stdout)["parameters"]


def test_an_actuator_from_a_file_and_an_inactive_spot_reach_the_report(tmp_path):
    """The report used to re-parse the stored bench text, and fell back to the active surface on
    any error (a bench with `file = "act.toml"` could not be re-parsed without its folder)."""
    act = tmp_path / "act.toml"
    act.write_text('[actuator]\npreset = "table1"\nshear_modulus = 15e3\nspring_rate = 200.0\n')
    bench = tmp_path / "bench.toml"
    text = (BENCHES / "simulated.toml").read_text()
    text = text.replace('surface = "active"', 'surface = "inactive"')
    text = text[:text.index("[actuator]")] + '[actuator]\nfile = "act.toml"\n\n' + text[text.index("[sim]"):]
    bench.write_text(text)
    out = tmp_path / "runs"
    p = _lab("run", "bending_ramp_2_6kV", "--bench", str(bench), "--out", str(out), "--quiet", cwd=tmp_path / "..")
    assert p.returncode == 0, p.stderr
    f = next(out.glob("*.h5"))
    with open_run(f) as h:
        assert bench_resolved(h, f)["laser"]["surface"] == "inactive"
    rep = _lab("report", str(f), "--figure", str(tmp_path / "r.png"), cwd=tmp_path.parent.parent)
    assert rep.returncode == 0 and "max angle" in rep.stdout, rep.stderr


WRITER_DIES = """
import os, sys
import h5py, numpy as np
f = h5py.File(sys.argv[1], "w", libver="latest")
f.attrs["schema_version"] = 1
f.attrs["bench"] = "x" * 3000
d = f.create_dataset("samples/time", shape=(0,), maxshape=(None,), chunks=(1024,), dtype="f8")
f.swmr_mode = True
for k in range(5):
    d.resize((1024 * (k + 1),))
    d[-1024:] = np.arange(1024.0)
    f.flush()
os.kill(os.getpid(), 9)
"""


@pytest.mark.timeout(120, method="thread")  # a hang is in HDF5's C code, out of a signal's reach
def test_a_flipped_bit_in_an_interrupted_file_fails_fast_instead_of_hanging(tmp_path):
    """26.7: flips in an interrupted (SWMR) file held lab inspect's read for minutes: HDF5 retries a
    failing metadata checksum 100 times with a growing pause. Each read is now bounded."""
    import sys
    import time

    from lab.runfile import RunFileError

    good = tmp_path / "interrupted.h5"
    subprocess.run([sys.executable, "-c", WRITER_DIES, str(good)], timeout=60)
    data = good.read_bytes()
    with open_run(good) as f:  # the interrupted file itself reads
        assert f["samples/time"].shape == (5120,)
    slowest = 0.0
    for i in range(0, 1400, 3):  # the superblock, the root's header and the attributes' heap
        bad = tmp_path / "bad.h5"
        b = bytearray(data)
        b[i] ^= 1 << (i % 8)
        bad.write_bytes(bytes(b))
        t = time.perf_counter()
        try:
            with open_run(bad) as f:
                dict(f.attrs)
                f["samples/time"][()]
        except (RunFileError, OSError, KeyError, ValueError, RuntimeError):
            pass
        slowest = max(slowest, time.perf_counter() - t)
    assert slowest < 5.0, f"a read of a flipped interrupted file took {slowest:.1f} s"
