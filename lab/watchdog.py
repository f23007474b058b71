"""A dead-man's switch for software-set levels: if the run process dies, the generator goes safe.

Started by the rig when it arms a hardware bench: a separate process that holds a pipe from the run.
When the pipe closes without the word "done" (the run process was killed, even with SIGKILL), it
opens the generator itself and sends output off and 0 V (or, for a DAQ source, writes 0 V to its
AO line). Hardware-timed waveforms end at 0 V on their own; this covers the levels set from
software (staircase steps, holds).
"""

from __future__ import annotations

import subprocess
import sys


def spawn(address: str, channel: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "lab.watchdog", address, str(channel)], stdin=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def spawn_daq(device: str, channel: str) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "lab.watchdog", "--daq", device, channel], stdin=subprocess.PIPE,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def release(proc: subprocess.Popen) -> None:
    """The run ended cleanly and made the bench safe itself: stand the watchdog down."""
    try:
        proc.stdin.write(b"done\n")
        proc.stdin.close()
        proc.wait(timeout=5)
    except (OSError, ValueError, subprocess.TimeoutExpired):
        proc.kill()


def _zero_daq(device: str, channel: str) -> None:
    """0 V on the AO line through a fresh task (the dead run's tasks are released with its process)."""
    import nidaqmx

    with nidaqmx.Task() as t:
        t.ao_channels.add_ao_voltage_chan(f"{device}/{channel}")
        t.write(0.0, auto_start=True)


def main(argv: list[str]) -> int:
    data = sys.stdin.buffer.read()  # returns when the run process closes the pipe or dies
    if b"done" in data:
        return 0
    if argv[0] == "--daq":
        for _ in range(3):
            try:
                _zero_daq(argv[1], argv[2])
                return 0
            except Exception:  # noqa: BLE001 - keep trying: this is the last line of defence
                continue
        return 1
    address, channel = argv[0], int(argv[1])
    from drivers.function_generator import FunctionGenerator
    from drivers.visa import open_resource

    for _ in range(3):
        try:
            gen = FunctionGenerator(open_resource(address, timeout_ms=2000), channel=channel)
            if not gen.safe_state():
                return 0
        except Exception:  # noqa: BLE001 - keep trying: this is the last line of defence
            continue
    return 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
