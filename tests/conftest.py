"""Test session settings: Qt offscreen (no screen in CI)."""

import os

import pytest

os.environ.setdefault("QT_QPA_PLATFORM", "offscreen")


@pytest.fixture
def fake_nidaqmx(monkeypatch):
    """The real nidaqmx package with its Task and device listing replaced by the recording fake
    (tests/support/fakes/nidaqmx_tasks.py); returns the fake device (its line level, log and tasks)."""
    import nidaqmx
    import nidaqmx.system

    from tests.support.fakes.nidaqmx_tasks import FakeDevice, FakeTask

    dev = FakeDevice()
    monkeypatch.setattr(nidaqmx, "Task", lambda: FakeTask(dev))
    monkeypatch.setattr(nidaqmx.system.System, "local",
                        staticmethod(lambda: type("S", (), {"devices": [type("D", (), {"name": "Dev1"})()]})()))
    return dev
