"""One run per rig, whatever the address's spelling or the user's TMPDIR (issue 26.2)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from lab.locks import RigBusy, RigLock, UnlockableAddress, identity_key, normalise

ROOT = Path(__file__).resolve().parents[2]
SOCKET = "TCPIP0::127.0.0.1::5025::SOCKET"


@pytest.mark.parametrize("alias", [
    "TCPIP::127.0.0.1::5025::SOCKET", "TCPIP1::127.0.0.1::5025::SOCKET", "tcpip0::localhost::5025::socket",
    "TCPIP0::127.1::5025::SOCKET", "TCPIP0::2130706433::5025::SOCKET", "TCPIP0::127.0.0.1::05025::SOCKET",
    "socket://127.0.0.1:5025", "spy://socket://localhost:5025?file=x.txt", "alt://socket://127.1:5025?class=Serial",
])
def test_every_spelling_of_one_network_instrument_is_refused_while_it_is_held(tmp_path, alias):
    held = RigLock([SOCKET], lock_dir=tmp_path)
    try:
        with pytest.raises(RigBusy, match="one run per rig"):
            RigLock([alias], lock_dir=tmp_path)
    finally:
        held.release()


def test_a_serial_port_is_its_device_through_a_link_and_a_pyserial_wrapper(tmp_path):
    link = tmp_path / "ttyLASER"
    link.symlink_to("/dev/null")
    assert normalise(str(link)) == normalise("/dev/null") == normalise("spy:///dev/null?color")
    assert normalise("ASRL/dev/null::INSTR") == normalise("/dev/null")


def test_a_usb_instrument_is_its_vendor_product_and_serial():
    assert normalise("USB0::0x0957::0x2C07::MY52801234::INSTR") == normalise("usb1::2391::11271::my52801234::0::INSTR")


def test_a_url_that_hides_its_device_is_refused():
    with pytest.raises(UnlockableAddress, match="loop://"):
        normalise("loop://")
    with pytest.raises(UnlockableAddress, match="hwgrep://"):
        normalise("hwgrep://FTDI")


def test_the_same_unit_on_another_address_is_refused_by_its_identity(tmp_path):
    a = RigLock([SOCKET], lock_dir=tmp_path)
    a.add(identity_key("Agilent Technologies,33522B,MY12345678,4.00"))
    try:
        other = RigLock(["USB0::0x0957::0x2C07::MY12345678::INSTR"], lock_dir=tmp_path)
        with pytest.raises(RigBusy):
            other.add(identity_key("AGILENT TECHNOLOGIES,33522B,MY12345678,4.00"))
        other.release()
    finally:
        a.release()


def test_the_lock_folder_is_the_same_whatever_tmpdir_says(tmp_path):
    code = f"import sys; sys.path.insert(0, {str(ROOT)!r}); import lab.locks as l; print(l.LOCK_DIR)"
    dirs = {subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                           env={**os.environ, "TMPDIR": str(d)}).stdout.strip() for d in (tmp_path, tmp_path / "x")}
    assert len(dirs) == 1 and str(tmp_path) not in dirs.pop()


# ---------- the watchdog never gives up while it holds a dead run's rig (issue 26.4) ----------

def test_the_watchdog_keeps_trying_past_its_fast_window_until_the_source_is_safe():
    from lab.watchdog import make_safe

    lines: list[str] = []
    calls = {"n": 0}

    def safe() -> list[str]:  # a generator that refuses for well past the fast retries (a reboot)
        calls["n"] += 1
        return ["connection refused"] if calls["n"] < 12 else []
    assert make_safe(safe, lines.append, window=0.05, first_delay=0.001, slow=0.01)
    assert calls["n"] == 12 and "retrying every" in "".join(lines) and "safe state confirmed" in lines[-1]
    assert not any("GAVE UP" in line for line in lines)


def test_only_a_person_stops_a_watchdog_whose_source_never_comes_back():
    from lab.watchdog import make_safe

    lines: list[str] = []
    calls = {"n": 0}

    def safe() -> list[str]:
        calls["n"] += 1
        return ["connection refused"]
    assert not make_safe(safe, lines.append, window=0.02, first_delay=0.001, slow=0.005,
                         give_up=lambda: calls["n"] >= 30)
    assert calls["n"] == 30 and "RELEASED BY A PERSON" in lines[-1] and "NOT CONFIRMED" in lines[-1]
