"""The live window, offscreen: it follows a real run on the simulated bench."""

from __future__ import annotations

import os

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")

import numpy as np  # noqa: E402

from lab.live import LiveWindow  # noqa: E402
from tests.test_engine import RAMP, execute  # noqa: E402


def test_live_window_follows_a_run(tmp_path):
    w = LiveWindow("test")
    res, _ = execute(tmp_path, RAMP, subscribers=(w,))
    w.redraw()
    x, y = w.c_cmd.getData()
    assert res.status == "completed" and w.samples == res.samples == x.size
    assert np.nanmax(y) == 5.0  # kV on the axis
    xd, yd = w.c_disp.getData()
    assert np.nanmax(yd) > 1.0  # mm
    assert w.p_v.getViewBox().state["autoRange"][0]
    w.close()


def test_live_window_keeps_up_with_an_hour_of_samples():
    w = LiveWindow("soak")
    for k in range(200_000):
        w.on_sample({"time": k * 0.02, "voltage_command": 3000.0, "voltage_monitor": 3000.0,
                     "displacement": 1e-3 * np.sin(k / 100)})
    w.redraw()
    assert w.samples == 200_000 and w.c_disp.getData()[0].size <= 200_000
    w.close()
