"""High voltage never outlives a dead, hung or confused run: real processes, the truth from the served rig.

`lab sim serve` hosts the simulated rig in its own process and records the amplifier's true output;
`lab run --arm` sees it as hardware (with the watchdog a hardware run starts). Every test asserts
on that truth, with generous bounds (0 V within 2 s); the latencies against their targets are in
bench/deadman_latency.py.
"""

from __future__ import annotations

from tests.support import inproc

import os
import random
import resource
import signal
import subprocess
import time

import h5py
import numpy as np
import pytest

from lab.config import BENCHES
from lab.locks import LOCK_DIR, holder
from lab.runfile import ending, open_run, read_samples, summarise, verify
from protocols.load import library_protocol
from tests.support.runs import RAMP
from tests.support.served import ENERGISED, HOLD, SIM_BENCH, Run, ServedRig, lab_command, protocol

pytestmark = pytest.mark.skipif(os.name != "posix", reason="the served rig's laser is a pty")


@pytest.fixture
def rig(tmp_path):
    r = ServedRig(tmp_path)
    yield r
    r.close()


def served(tmp_path, faults: str):
    return ServedRig(tmp_path, faults)


def energised(rig: ServedRig, run: Run, timeout: float = 30.0) -> float:
    try:
        return rig.wait_output(lambda v: v > ENERGISED, timeout)
    except AssertionError:
        raise AssertionError(f"never energised; lab run said: {run.stderr}") from None


def test_kill_9_from_a_folder_with_a_lab_py_reaches_0_V(rig, tmp_path):
    """1. A user's lab.py (or lab/__init__.py) in the working directory cannot stand in for the watchdog."""
    work = tmp_path / "work"
    (work / "lab").mkdir(parents=True)
    marker = tmp_path / "shadow_ran"
    (work / "lab.py").write_text(f"open({str(marker)!r}, 'w').write('lab.py')\nraise SystemExit(0)\n")
    (work / "lab" / "__init__.py").write_text(f"open({str(marker)!r}, 'w').write('lab/')\nraise SystemExit(0)\n")
    run = Run(rig, protocol(tmp_path, HOLD), cwd=work)
    energised(rig, run)
    time.sleep(0.3)
    t = run.kill()
    assert rig.zero_since(t, hold=1.0) < 2.0
    assert not marker.exists(), "code from the working directory ran"
    assert "TRIP" in (run.file().with_name(run.file().name + ".watchdog.log")).read_text()


def test_a_killed_watchdog_fails_the_run_safely(rig, tmp_path):
    """2. Nothing supervised the watchdog: now its death ends the run failed, at 0 V."""
    run = Run(rig, protocol(tmp_path, HOLD))
    energised(rig, run)
    t = time.monotonic()
    os.kill(run.watchdog_pid(), signal.SIGKILL)
    code, _, err = run.wait()
    assert code == 1 and "watchdog" in err and "failed" in err
    assert rig.zero_since(t, hold=0.5) < 2.0
    s = summarise(run.file())
    assert s.status == "failed" and "watchdog lost" in s.reason


def test_a_stopped_watchdog_fails_the_run_safely(rig, tmp_path):
    """2b. A watchdog that stops answering (SIGSTOP) is lost too."""
    run = Run(rig, protocol(tmp_path, HOLD))
    energised(rig, run)
    pid = run.watchdog_pid()
    t = time.monotonic()
    os.kill(pid, signal.SIGSTOP)
    try:
        code, _, err = run.wait()
    finally:
        try:
            os.kill(pid, signal.SIGCONT)
        except ProcessLookupError:
            pass  # the run ended it
    assert code == 1 and "stopped answering" in summarise(run.file()).reason
    assert rig.zero_since(t, hold=0.5) < 3.0


def test_a_crash_while_the_generator_refuses_connections_reaches_0_V(rig, tmp_path):
    """2c. The watchdog retries with back-off on fresh connections; it used to give up within 4 ms."""
    run = Run(rig, protocol(tmp_path, HOLD))
    energised(rig, run)
    wd = run.watchdog_pid()
    time.sleep(0.3)
    rig.refuse_generator()  # for 1 s: connections dropped and refused
    t = run.kill()
    latency = rig.zero_since(t, hold=0.5, timeout=15)
    assert 0.5 < latency < 2.5, latency  # not before the generator is back, and soon after
    log = run.file().with_name(run.file().name + ".watchdog.log").read_text()
    assert "attempt 1:" in log and "safe state confirmed" in log
    claimed = [holder(f) for f in LOCK_DIR.glob("*.lock")]  # the watchdog said it held the rig meanwhile
    assert any(h.get("pid") == wd and h.get("role") == "watchdog" for h in claimed), claimed


def test_a_stopped_run_is_made_safe_and_never_resumes(rig, tmp_path):
    """3. SIGSTOP: the heartbeat stops, the watchdog ends the run and makes the source safe; after
    SIGCONT nothing re-energises."""
    run = Run(rig, protocol(tmp_path, HOLD))
    energised(rig, run)
    time.sleep(0.3)
    t = run.kill(signal.SIGSTOP)
    assert rig.zero_since(t, hold=0.5) < 2.0
    os.kill(run.proc.pid, signal.SIGCONT)
    code, _, _ = run.wait()
    assert code == -signal.SIGKILL  # ended by the watchdog, not resumed
    time.sleep(1.0)
    assert max(abs(r["output"]) for r in rig.truth() if r["t"] > t + 1.5) <= 1.0
    log = run.file().with_name(run.file().name + ".watchdog.log").read_text()
    assert "no heartbeat" in log and "killed" in log
    assert summarise(run.file()).status == "interrupted"


def test_sighup_goes_through_the_safe_path(rig, tmp_path):
    """4. The terminal closing (SIGHUP) used to kill the run without its own safe state."""
    run = Run(rig, protocol(tmp_path, HOLD))
    energised(rig, run)
    t = run.kill(signal.SIGHUP)
    code, _, err = run.wait()
    assert code == 1 and "SIGHUP" in err
    assert rig.zero_since(t, hold=0.5) < 2.0
    assert summarise(run.file()).status == "aborted"


RAMP_PROMPT = RAMP.replace('name = "test ramp"', 'name = "ramp with a prompt"') + "\n[stop]\nprompt_timeout = 2.0\n"


def test_the_operator_prompt_is_at_0_V_and_times_out(rig, tmp_path):
    """5. The prompt used to hold the previous level with no monitoring and no timeout."""
    run = Run(rig, protocol(tmp_path, RAMP_PROMPT), stdin=subprocess.PIPE)
    run.wait_stderr("45 mm from the clamp")
    run.proc.stdin.write(b"\n")  # the first move, before anything is energised
    run.proc.stdin.flush()
    energised(rig, run)
    run.wait_stderr("25 mm from the clamp")
    t = time.monotonic()
    assert rig.zero_since(t - 0.5, hold=1.0) < 0.7  # at 0 V while the operator is asked
    code, _, err = run.wait()
    assert code == 1 and "did not confirm" in err
    s = summarise(run.file())
    assert s.status == "aborted" and "prompt_timeout" in s.reason


HOLD_NO_SAMPLES = """
[protocol]
kind = "step_hold"
name = "holds with no samples"
[hold]
voltages = [1000.0, 2000.0]
hold = 20.0
rest = 0.0
sample_rate = 0.001
"""  # the film confirmed at 1 kV, so its collapse at 2 kV is a breakdown


def test_breakdown_during_a_hold_with_no_samples_is_seen(tmp_path):
    """6. The interlocks run at their own rate (>= 20 Hz), not the protocol's sample rate."""
    rig = served(tmp_path, "breakdown_voltage = 1500.0\n")
    try:
        t0 = time.monotonic()
        run = Run(rig, protocol(tmp_path, HOLD_NO_SAMPLES))
        code, _, err = run.wait(timeout=120)
        s = summarise(run.file())
        assert code == 0 and s.status == "completed" and "breakdown" in s.reason, err
        assert time.monotonic() - t0 < 35  # seen at once, not at the end of the 20 s hold
        assert rig.zero_since(t0, hold=0.3) < 30
        assert abs(rig.output_now()) <= 1.0
    finally:
        rig.close()


SINE_RAISED = """
[protocol]
kind = "sinusoid"
name = "raised sine"
[drive]
low_voltage = 3000.0
high_voltage = 4000.0
frequencies = [10.0]
cycles = 30
settle_time = 0.0
rest_time = 0.5
sample_rate = 100.0
[stop]
laser_invalid_streak = 1000000
min_valid_fraction = 0.0
"""


def test_a_sine_with_a_raised_low_level_ends_at_0_V_by_itself(tmp_path):
    """7. With the run and its watchdog both dead, the hardware-timed drive still ends at 0 V."""
    rig = unattended_rig(tmp_path, 4.0)  # the 3.2 s drive, accepted as unattended for that long
    try:
        _raised_sine_ends_at_0_V(rig, tmp_path)
    finally:
        rig.close()


def _raised_sine_ends_at_0_V(rig, tmp_path):
    run = Run(rig, protocol(tmp_path, SINE_RAISED))
    t_on = rig.wait_output(lambda v: v > 2500.0)
    wd = run.watchdog_pid()
    time.sleep(0.5)
    try:
        os.kill(wd, signal.SIGSTOP)  # nobody may act: the waveform alone must end at 0 V
    except ProcessLookupError:
        raise AssertionError(f"the watchdog was gone mid-drive; the run said: {run.wait()}") from None
    run.kill()
    os.kill(wd, signal.SIGKILL)
    assert rig.output_now() > 2500.0  # still driving: the run is dead mid-drive
    planned = 30 / 10.0 + 2 * 0.1
    latency = rig.zero_since(t_on, hold=0.5, timeout=15)
    assert latency < planned + 1.0, f"0 V {latency:.2f} s after the drive began, planned {planned:.2f} s"


def test_one_run_per_rig(rig, tmp_path):
    """8. A second run on the same instruments is refused (exit 2), naming the holder."""
    first = Run(rig, protocol(tmp_path, HOLD))
    energised(rig, first)
    second = Run(rig, protocol(tmp_path, HOLD, "again.toml"), out=tmp_path / "second")
    code, _, err = second.wait()
    assert code == 2 and f"pid {first.proc.pid}" in err and "one run per rig" in err
    assert not list((tmp_path / "second").glob("*.h5"))
    assert first.proc.poll() is None
    first.kill(signal.SIGTERM)
    assert first.wait()[0] == 1


SHORT_HOLD = HOLD.replace("hold = 120.0", "hold = 3.0")


def test_a_laser_that_never_answers_fails_the_run(tmp_path):
    """9. Timeouts on every reply used to end a ramp `completed` with no valid sample."""
    rig = served(tmp_path, "serial_timeout_rate = 1.0\n")
    try:
        run = Run(rig, protocol(tmp_path, SHORT_HOLD))
        code, _, err = run.wait()
        assert code == 1 and "laser link failing" in err
        assert summarise(run.file()).status == "failed"
        assert abs(rig.output_now()) <= 1.0
    finally:
        rig.close()


def test_garbled_crawler_readings_fail_and_the_report_warns(tmp_path):
    """9b. A crawler run with every reply garbled ended `completed` with 2140 NaN samples."""
    rig = ServedRig(tmp_path, "serial_garble_rate = 1.0\n", base=(BENCHES / "crawler.toml").read_text())
    try:
        run = Run(rig, library_protocol("crawler_0_6kV"))
        code, _, err = run.wait()
        assert code == 1 and "laser link failing" in err
        rep = inproc.lab("report", str(run.file()))
        assert "invalid" in rep.stdout + rep.stderr
    finally:
        rig.close()


def test_a_full_disk_ends_the_run_failed_and_safe_without_a_crash(rig, tmp_path):
    """10. A write error: safe state, the reason recorded, exit 1, no segfault, a file that opens."""
    text = HOLD.replace("sample_rate = 20.0", "sample_rate = 400.0")

    def small_disk():  # the run process may write at most this many bytes to any file
        resource.setrlimit(resource.RLIMIT_FSIZE, (300_000, 300_000))
    run = Run(rig, protocol(tmp_path, text), preexec=small_disk)
    code, _, err = run.wait(timeout=120)
    assert code == 1, (code, err)  # not a segfault, not a traceback
    assert "Traceback" not in err and "write error" in err
    assert abs(rig.output_now()) <= 1.0
    p = inproc.lab("inspect", str(run.file()))
    assert p.returncode == 0 and "failed" in p.stdout and "write error" in p.stdout


def test_byte_flips_never_pass_as_intact_data(rig, tmp_path):
    """11. Of 140 random flips, 60 opened with different sample data and no complaint; now every
    flip that changes what a reader gets is reported (by opening or by --verify)."""
    run = Run(rig, protocol(tmp_path, SHORT_HOLD))
    assert run.wait()[0] == 0
    path = run.file()
    with open_run(path) as f:
        truth = read_samples(f)
    data = path.read_bytes()
    rng = random.Random(7)
    silent = detected = 0
    for k in range(60):
        bad = tmp_path / f"flip{k}.h5"
        b = bytearray(data)
        i = rng.randrange(len(b))
        b[i] ^= 1 << rng.randrange(8)
        bad.write_bytes(bytes(b))
        try:
            problems = verify(bad)
        except ValueError:  # RunFileError: a clear refusal to open
            detected += 1
            continue
        if problems:
            detected += 1
            continue
        with open_run(bad) as f:  # verified intact: then what a reader gets must be the original
            got = read_samples(f)
        assert set(got) == set(truth) and all(np.array_equal(got[n], truth[n], equal_nan=True) for n in truth), \
            f"flip at byte {i} changed the samples and passed verification"
        silent += 1
    assert detected > 0
    bad = tmp_path / "chunk.h5"
    with h5py.File(path, "r") as f:
        off = f["samples/displacement"].id.get_chunk_info(0).byte_offset
    b = bytearray(data)
    b[off + 17] ^= 0x10
    bad.write_bytes(bytes(b))
    p = inproc.lab("inspect", "--verify", str(bad))
    assert p.returncode == 1 and "NOT INTACT" in p.stdout and "Traceback" not in p.stderr


def test_a_bench_beyond_the_amplifier_rating_is_refused(rig, tmp_path):
    """12. amplifier.max_output above the Trek 10/40A's 10 kV is an error before anything opens."""
    bench = tmp_path / "big.toml"
    bench.write_text(rig.bench.read_text().replace("max_output = 10000.0", "max_output = 20000.0"))
    p = subprocess.run([*lab_command(), "run", str(protocol(tmp_path, HOLD)), "--bench", str(bench), "--arm",
                        "--out", str(tmp_path / "x")], capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "amplifier.max_output" in p.stderr and "Traceback" not in p.stderr
    assert not (tmp_path / "x").exists() or not list((tmp_path / "x").glob("*.h5"))
    assert max((abs(r["output"]) for r in rig.truth()), default=0.0) == 0.0


def test_sim_serve_stops_on_sigterm(tmp_path):
    rig = ServedRig(tmp_path)
    rig.proc.send_signal(signal.SIGTERM)
    assert rig.proc.wait(timeout=10) == 0
    rows = rig.truth()
    assert rows and all(set(r) == {"t", "output", "output_on", "spot"} for r in rows)  # every line whole
    assert all(b["t"] >= a["t"] for a, b in zip(rows, rows[1:]))


def test_the_served_laser_over_socket_url(tmp_path):
    """The LK-G link over pyserial's socket:// (a serial-to-Ethernet converter; any OS)."""
    rig = ServedRig(tmp_path, laser="socket")
    try:
        assert 'port = "socket://127.0.0.1:' in rig.bench.read_text()
        run = Run(rig, protocol(tmp_path, SHORT_HOLD))
        code, _, err = run.wait()
        assert code == 0, err
        s = summarise(run.file())
        assert s.status == "completed" and s.invalid_readings == 0 and s.samples > 60
    finally:
        rig.close()


# ---------- a dead host: the run and its watchdog killed together ----------
UNATTENDED = 2.0  # s: the served bench's source.max_unattended in these tests


def kill_both(run: Run) -> float:
    """What `systemctl stop`, `docker kill` or a dead host do: the run and its watchdog gone at once."""
    wd = run.watchdog_pid()
    os.kill(wd, signal.SIGSTOP)  # nobody may act: the hardware alone must end at 0 V
    t = run.kill()
    os.kill(wd, signal.SIGKILL)
    return t


def unattended_rig(tmp_path, seconds: float = UNATTENDED) -> ServedRig:
    return ServedRig(tmp_path, base=SIM_BENCH.replace('kind = "generator"', f'kind = "generator"\nmax_unattended = {seconds}'))


STAIRCASE = """
[protocol]
kind = "step_hold"
name = "staircase"
[hold]
voltages = [1500.0, 2500.0, 3500.0]
hold = 4.0
rest = 0.0
sample_rate = 20.0
"""


@pytest.mark.parametrize("text, kind", [(HOLD, "hold"), (STAIRCASE, "staircase")])
def test_a_level_outlives_a_dead_host_by_at_most_one_piece(tmp_path, text, kind):
    """26.1: a 2.5 kV hold stayed on 4/4 after the run and its watchdog were killed together; each level
    is now played as finite pieces that end at 0 V unless the run re-arms them."""
    rig = unattended_rig(tmp_path)
    try:
        run = Run(rig, protocol(tmp_path, text))
        energised(rig, run)
        time.sleep(2.7 if kind == "staircase" else 1.3)  # off a piece's edge: inside a level
        assert rig.output_now() > ENERGISED
        t = kill_both(run)
        latency = rig.zero_since(t, hold=1.5, timeout=UNATTENDED + 5)
        assert latency < UNATTENDED + 0.3, f"0 V {latency:.2f} s after both died (max_unattended {UNATTENDED} s)"
    finally:
        rig.close()


SHORT_SINE = SINE_RAISED.replace("low_voltage = 3000.0", "low_voltage = 0.0").replace("cycles = 30", "cycles = 15")


SHORT_CONTINUOUS = """
[protocol]
kind = "bending_ramp"
name = "a continuous ramp within one piece"
[ramp]
mode = "continuous"
start_voltage = 0.0
stop_voltage = 4000.0
rate = 2500.0
sample_rate = 20.0
[[laser_positions]]
from_voltage = 0.0
distance = 0.045
"""


@pytest.mark.parametrize("text", [SHORT_SINE, SHORT_CONTINUOUS], ids=["sine", "continuous ramp"])
def test_a_waveform_outlives_a_dead_host_by_at_most_max_unattended(tmp_path, text):
    """26.1: hardware-timed drives are bounded by source.max_unattended on a hardware bench."""
    rig = unattended_rig(tmp_path)
    try:
        run = Run(rig, protocol(tmp_path, text), stdin=subprocess.PIPE)
        if "laser_positions" in text:  # the operator's move, confirmed at 0 V
            run.wait_stderr("Move the laser spot to 45 mm")
            rig.move_spot(0.045)
            run.proc.stdin.write(b"\n")
            run.proc.stdin.flush()
        t_on = rig.wait_output(lambda v: v > 2500.0)
        t = kill_both(run)
        latency = rig.zero_since(t_on, hold=1.0, timeout=10)
        assert latency < UNATTENDED + 0.3 and t - t_on < UNATTENDED
    finally:
        rig.close()


def test_a_slow_but_healthy_meter_reply_does_not_get_the_run_killed(tmp_path):
    """26.5: one meter reply of 1.5 s (inside its 2 s timeout) made the watchdog kill a healthy run:
    a reading's heartbeat grace was 1 s."""
    rig = served(tmp_path, "meter_slow_read = 60\n")  # well inside the run, once it is energised
    try:
        run = Run(rig, protocol(tmp_path, SHORT_HOLD))
        code, _, err = run.wait(timeout=120)
        s = summarise(run.file())
        assert code == 0 and s.status == "completed", err
        t = read_samples(h5py.File(run.file(), "r"))["time"]
        assert np.max(np.diff(t)) > 1.2  # the slow reply happened while the run was sampling
        assert abs(rig.output_now()) <= 1.0
    finally:
        rig.close()


def test_a_run_the_watchdog_ended_has_its_ending_recorded(rig, tmp_path):
    """26.6: a SIGSTOPped run's ending existed only in the watchdog's log; the watchdog now writes it
    into the sidecar the run reserved before arming."""
    run = Run(rig, protocol(tmp_path, HOLD))
    energised(rig, run)
    run.kill(signal.SIGSTOP)
    run.wait()
    log = run.file().with_name(run.file().name + ".watchdog.log")
    end = time.monotonic() + 20
    while "ending written" not in log.read_text() and time.monotonic() < end:  # after the safe state
        time.sleep(0.05)
    with open_run(run.file()) as f:
        e = ending(f, run.file())
    assert e.status == "interrupted" and e.stop_kind == "watchdog" and "the watchdog ended the run" in e.reason
    assert "safe state confirmed by the watchdog" in e.reason and abs(rig.output_now()) <= 1.0
