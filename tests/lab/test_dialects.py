"""A generator that cannot play the plan is refused once it has said what it is, before arming."""

from __future__ import annotations

import pytest

from drivers.errors import SafetyError
from drivers.sim.generator_sim import GeneratorSimulator
from drivers.sim.keyence_sim import KeyenceSimulator
from lab import api
from tests.support.hardware import simulators_as_hardware


@pytest.fixture
def rig_33220a(tmp_path):
    gen = GeneratorSimulator(idn="Agilent Technologies,33220A,SIMX,2.0")
    laser = KeyenceSimulator(lambda: (1e-3, 1e-3))
    bench = tmp_path / "bench.toml"
    text = simulators_as_hardware(gen, laser, "a 33220A seen as hardware")  # a waveform's bound raised: the
    bench.write_text(text.replace("[source]\n", "[source]\nmax_unattended = 60.0\n"))  # refusal is the dialect's
    yield gen, bench, tmp_path / "out"
    laser.close()
    gen.close()


def test_a_continuous_ramp_on_a_33220a_is_refused_before_anything_is_energised(rig_33220a):
    gen, bench, out = rig_33220a
    with pytest.raises(SafetyError, match="continuous ramp.*33210A/33220A"):
        api.run("bending_ramp_continuous", bench, out, arm=True, unmonitored=True)
    assert not gen.ch[1].output and not any(c.startswith(("OUTP ON", "OUTP1 ON")) for c in gen.log)
    assert not out.exists() or not list(out.glob("*.h5"))
