"""The scientist's workbench: the README's Python section as written, run metadata and `lab runs`,
CSV export that reloads to the same values, and the NeXus default plot a generic reader finds."""

from __future__ import annotations

from tests.support import inproc

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest

from analysis.errors import InputError
from drivers.errors import SafetyError
from lab import api
from lab.config import BENCHES, BenchError, bench_from_toml

ROOT = Path(__file__).resolve().parents[2]


def lab(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return inproc.lab(*args, cwd=cwd)  # the command's output and exit code, in this process


def test_the_readme_python_section_runs_as_written(tmp_path):
    text = (ROOT / "README.md").read_text()
    section = text[text.index("## Python"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300, cwd=tmp_path,
                       env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert p.returncode == 0, p.stderr
    lines = p.stdout.splitlines()
    assert lines[0].startswith("completed ") and lines[1].startswith("S-17 ") and lines[1].endswith(" m")
    assert lines[2].startswith("True ")
    assert list((tmp_path / "runs").glob("*.h5"))


@pytest.fixture(scope="module")
def folder(tmp_path_factory) -> Path:
    """Three runs of two specimens: a ramp of S-17 (fitted), a crawler drive of S-17, holds of S-9."""
    d = tmp_path_factory.mktemp("runs")
    ramp = api.run("bending_ramp_2_6kV", out=d, meta={"sample": "S-17", "operator": "AL", "note": "fresh",
                                                       "tags": ["ramp"]})
    api.fit(ramp.path, profile=False, write=True)
    api.run("crawler_0_6kV", bench=BENCHES / "crawler.toml", out=d, meta={"sample": "S-17"})
    api.run("gripper_holds", out=d, meta={"sample": "S-9", "tags": ["holds", "creep"]})
    return d


def test_metadata_is_stored_and_strict(folder, tmp_path):
    ramp = next(p for p in folder.glob("*.h5") if "ramp" in p.name)
    with h5py.File(ramp, "r") as f:
        assert f.attrs["sample"] == "S-17" and f.attrs["operator"] == "AL" and f.attrs["note"] == "fresh"
        assert json.loads(f.attrs["tags"]) == ["ramp"]
    with pytest.raises(InputError, match="meta: unknown key"):
        api.run("gripper_holds", out=tmp_path, meta={"specimen": "S-1"})
    assert not list(tmp_path.glob("*.h5"))
    base = (BENCHES / "simulated.toml").read_text()
    with pytest.raises(BenchError, match="meta.sampel: unknown key"):
        bench_from_toml(base + '\n[meta]\nsampel = "S-1"\n', "b.toml")
    cfg = bench_from_toml(base + '\n[meta]\nsample = "S-1"\ntags = ["rig-A"]\n', "b.toml")
    from lab.runmeta import run_meta
    assert run_meta(cfg, {"tags": ["x"]}) == {"sample": "S-1", "operator": "", "note": "", "tags": ["rig-A", "x"]}
    assert run_meta(cfg, {"sample": "S-2"})["sample"] == "S-2"  # the command line's over the bench's


def test_lab_runs_lists_every_run_and_a_specimens_history(folder):
    p = lab("runs", str(folder), "--json")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout)
    assert len(doc["runs"]) == 3 and doc["skipped"] == []
    by = {r["protocol"].split()[0]: r for r in doc["runs"]}
    ramp = by["bending"]
    assert ramp["sample"] == "S-17" and ramp["tags"] == ["ramp"] and ramp["peak_voltage"] == 6000.0
    assert ramp["max_angle"] > 0.5 and ramp["fit"]["shear_modulus"]["value"] == pytest.approx(15e3, rel=0.05)
    assert by["crawler"]["cycles"] > 10 and by["gripper"]["time_at_high_voltage"] > 10
    p = lab("runs", str(folder), "--sample", "S-17", "--json")
    h = json.loads(p.stdout)
    assert len(h["runs"]) == 2 and h["history"]["runs"] == 2 and len(h["history"]["fits"]) == 1
    assert h["history"]["time_at_high_voltage"] == pytest.approx(sum(r["time_at_high_voltage"] for r in h["runs"]))
    table = lab("runs", str(folder))
    assert table.returncode == 0 and table.stdout.count("S-17") == 2 and "S-9" in table.stdout


def test_csv_export_reloads_to_the_same_values(folder, tmp_path):
    ramp = next(p for p in folder.glob("*.h5") if "ramp" in p.name)
    out = tmp_path / "ramp.csv"
    p = lab("export", str(ramp), "--csv", "--out", str(out))
    assert p.returncode == 0, p.stderr
    text = out.read_text()
    assert "# sample: S-17" in text and "# units: time=s" in text
    k = int(re.match(r"# lab export: (\d+) comment lines", text).group(1))  # as its first line says
    back = np.genfromtxt(out, delimiter=",", names=True, skip_header=k)
    with h5py.File(ramp, "r") as f:
        for name in f["samples"]:
            want = f["samples"][name][:]
            assert np.array_equal(back[name], want, equal_nan=True), name
    assert lab("export", str(ramp), "--csv", "--out", str(out)).returncode == 2  # never over a file


def test_a_generic_nexus_reader_finds_the_default_plot(folder):
    """As h5web and silx do: follow the root's @default to an NXentry, its @default to an NXdata, and
    read @signal against @axes."""
    ramp = next(p for p in folder.glob("*.h5") if "ramp" in p.name)
    with h5py.File(ramp, "r") as f:
        entry = f[f.attrs["default"]]
        assert entry.attrs["NX_class"] == "NXentry"
        data = entry[entry.attrs["default"]]
        assert data.attrs["NX_class"] == "NXdata"
        y, x = data[data.attrs["signal"]], data[data.attrs["axes"]]
        assert y.shape == x.shape == f["samples/displacement"].shape and y.attrs["units"] == "m"
        assert np.array_equal(y[:], f["samples/displacement"][:], equal_nan=True)


def test_hardware_is_refused_without_arm_and_nothing_is_made(tmp_path):
    with pytest.raises(SafetyError, match="arm=True"):
        api.run("gripper_holds", bench=BENCHES / "example_hardware.toml", out=tmp_path, unmonitored=True)
    assert not list(tmp_path.glob("*.h5"))


def test_holds_report_their_creep_per_level(folder, tmp_path):
    holds = next(p for p in folder.glob("*.h5") if "gripper" in p.name)
    p = lab("report", str(holds), "--figure", str(tmp_path / "holds.png"))
    assert p.returncode == 0, p.stderr
    lines = [ln for ln in p.stdout.splitlines() if ln.startswith("creep:")]
    assert len(lines) == 3 and "4 kV held" in lines[0] and "µm/s" in lines[0]
    assert (tmp_path / "holds.png").exists()


def test_a_replaced_figure_is_said_and_long_steps_show_progress_on_a_terminal(folder, tmp_path):
    holds = next(p for p in folder.glob("*.h5") if "gripper" in p.name)
    fig = tmp_path / "h.png"
    assert "(replaced the earlier one)" not in lab("report", str(holds), "--figure", str(fig)).stdout
    assert "(replaced the earlier one)" in lab("report", str(holds), "--figure", str(fig)).stdout
    # progress bars draw only on a terminal: give the design studies one
    import fcntl
    import pty
    import struct
    import termios

    master, slave = pty.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))  # a terminal 100 columns wide
    p = subprocess.Popen([sys.executable, "-m", "lab.cli", "design", "--out", str(tmp_path / "d"), "--resolution",
                          "201"], stdout=subprocess.DEVNULL, stderr=slave, close_fds=True)
    os.close(slave)
    seen = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:
            break
        if not chunk:
            break
        seen += chunk
    assert p.wait(timeout=300) == 0
    os.close(master)
    assert b"design studies" in seen


def test_the_shipped_continuous_ramp_is_fitted_and_a_figure_folder_gets_a_file_inside(tmp_path):
    """The continuous ramp once refused ("too few valid points: 1"): every sample of the rise is a
    point now. Its 20 ms mechanical lag against the ramp is a systematic misfit, and is reported as one."""
    res = api.run("bending_ramp_continuous", out=tmp_path)
    figs = tmp_path / "figs"
    figs.mkdir()
    p = lab("fit", str(res.path), "--json", "--no-profile", "--no-write", "--figure", str(figs))
    assert p.stdout, p.stderr
    doc = json.loads(p.stdout)
    assert doc["n_points"] > 500 and set(doc["parameters"]) == {"shear_modulus", "spring_rate"}
    assert (p.returncode == 0) == doc["success"]
    assert doc["parameters"]["shear_modulus"]["value"] == pytest.approx(15e3, rel=0.5)
    assert Path(doc["figure"]).parent == figs and Path(doc["figure"]).name == res.path.with_suffix(".fit.png").name


def test_fitting_runs_of_different_actuators_together_is_refused(tmp_path):
    from lab.runfile import RunFileError

    other = tmp_path / "other.toml"
    other.write_text((BENCHES / "simulated.toml").read_text().replace("shear_modulus = 15e3", "shear_modulus = 16e3"))
    a = api.run("bending_ramp_2_6kV", out=tmp_path / "a").path
    b = api.run("bending_ramp_2_6kV", bench=other, out=tmp_path / "b").path
    with pytest.raises(RunFileError, match="different actuators"):
        api.fit([a, b], profile=False)
    with pytest.raises(RunFileError, match="given twice"):
        api.fit([a, a], profile=False)
    assert api.fit([a], profile=False).success


def test_the_creep_rates_sigma_holds_end_to_end(tmp_path):
    """Through lab run on the simulated bench, whose film does not creep: each hold's drift rate over
    its σ is a standard normal draw (12 seeded runs, 36 holds)."""
    from analysis.creep import hold_creep
    from lab.runfile import open_run as _open, segments

    pulls = []
    for seed in range(1, 13):
        bench = tmp_path / f"b{seed}.toml"
        bench.write_text((BENCHES / "simulated.toml").read_text().replace("seed = 1", f"seed = {seed}"))
        res = api.run("gripper_holds", bench=bench, out=tmp_path / f"r{seed}")
        run = api.open_run(res.path)
        with _open(res.path) as f:
            table = segments(f)
        levels = {i: float(r["level"]) for i, r in enumerate(table) if r["kind"] == b"level" and r["level"] > 0}
        s = run.samples
        pulls += [c.rate / c.rate_sigma for c in hold_creep(s["time"], s["displacement"], s["segment"], levels)]
    pulls = np.abs(np.array(pulls))
    assert pulls.size == 36
    assert 0.5 <= np.mean(pulls <= 1) <= 0.86 and np.mean(pulls <= 2) >= 0.83, pulls
