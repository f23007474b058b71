"""A dead host costs at most one piece: levels are finite hardware-timed pieces the run re-arms.

In process, on the simulator's own output: a host that stops calling the rig is a clock that moves
on with nobody re-arming; the same rig re-armed holds its level. Real processes killed together
are in test_deadman.py.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from lab.config import BENCHES, load_bench
from lab.rig import Rig
from protocols.load import ProtocolError, library_protocol, load_protocol
from lab.preflight import validate


def simulated_rig(max_unattended: float = 2.0) -> Rig:
    cfg = load_bench()
    cfg = dataclasses.replace(cfg, source={**cfg.source, "max_unattended": max_unattended})
    rig = Rig(cfg)
    rig.arm(confirmed=True)
    return rig


def output_after(rig: Rig, seconds: float, step: float, rearm: bool) -> np.ndarray:
    """The simulator's true output every ``step`` s for ``seconds``, the run ticking (``rearm``) or dead."""
    out = []
    for _ in range(int(round(seconds / step))):
        rig.clock.sleep(step)
        if rearm:
            rig.heartbeat()
        rig.sim.advance()
        out.append(rig.sim.output)
    return np.array(out)


def test_a_level_left_alone_ends_at_0_V_within_one_piece():
    rig = simulated_rig(2.0)
    try:
        rig.set_level(3000.0)
        v = output_after(rig, 2.2, 0.01, rearm=False)
        assert v[50] == pytest.approx(3000.0, rel=1e-3)  # energised inside the piece
        assert np.all(np.abs(v[-15:]) < 1.0)  # 0 V once the piece has played out: nobody re-armed it
    finally:
        rig.close()


def test_a_level_the_run_keeps_re_arming_holds_but_for_the_pieces_edges():
    rig = simulated_rig(2.0)
    try:
        rig.set_level(3000.0)
        v = output_after(rig, 10.0, 0.001, rearm=True)
        low = v < 0.99 * 3000.0
        assert v[-1] == pytest.approx(3000.0, rel=1e-3)
        assert 0 < low.mean() < 0.04, low.mean()  # four piece boundaries of ~50 ms in 10 s
    finally:
        rig.close()


def test_a_hardware_waveform_longer_than_max_unattended_is_refused_before_arming():
    hw = load_bench(BENCHES / "example_hardware.toml")
    hw = dataclasses.replace(hw, source={**hw.source, "max_unattended": 5.0})
    proto, _ = load_protocol(library_protocol("bending_ramp_continuous"))
    with pytest.raises(ProtocolError, match="source.max_unattended"):
        validate(proto, hw.limits)
    longer = dataclasses.replace(hw, source={**hw.source, "max_unattended": 600.0})
    validate(proto, longer.limits)  # accepted when the bench says it may run that long unattended


PIECED_RAMP = """
[protocol]
kind = "bending_ramp"
name = "levels longer than a piece"
[ramp]
mode = "staircase"
start_voltage = 1000.0
stop_voltage = 4000.0
step = 1000.0
dwell = 6.0
samples_per_step = 120
[[laser_positions]]
from_voltage = 0.0
distance = 0.045
"""


def test_readings_in_the_pieces_dips_are_left_out_and_every_level_is_kept(tmp_path):
    """Levels of 6 s played as 2 s pieces dip to 0 V twice each; the fit's points leave the dips and
    their recovery out (each stretch settled on its own) and agree with the same run without pieces."""
    from lab import api
    from lab.analysis_io import measurement_points
    from lab.runfile import open_run, read_samples

    proto = tmp_path / "ramp.toml"
    proto.write_text(PIECED_RAMP)
    text = (BENCHES / "simulated.toml").read_text()
    assert "[source]\n" in text
    pieced = tmp_path / "pieced.toml"
    pieced.write_text(text.replace("[source]\n", "[source]\nmax_unattended = 2.0\n", 1))
    api.run(proto, bench=pieced, out=tmp_path / "pieces")
    api.run(proto, out=tmp_path / "plain")
    with_pieces, plain = (next((tmp_path / d).glob("*.h5")) for d in ("pieces", "plain"))
    with open_run(with_pieces) as f:
        cmd, seg = read_samples(f)["voltage_command"], read_samples(f)["segment"]
    dipped = [k for k in np.unique(seg) if len(np.unique(cmd[seg == k])) > 1]
    assert len(dipped) >= 4, "the pieces' dips are in the file's commands"
    got, _ = measurement_points(with_pieces)
    want, _ = measurement_points(plain)
    assert np.array_equal(got.volts, want.volts) and got.volts.size == 5  # 0 V and the four levels
    sigma = np.hypot(got.sigma, want.sigma)
    assert np.all(np.abs(got.reading - want.reading) < 4 * sigma), (got.reading - want.reading) / sigma
