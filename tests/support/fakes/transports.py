"""Byte-level fakes: a serial port and a VISA resource that replay (written, answered) pairs.

Modelled on PyMeasure's expected_protocol: the test lists the exact bytes the driver must write
and what the instrument answers; any other write fails the test.
"""

from __future__ import annotations

from collections import deque


class ScriptedSerial:
    """A pyserial-like port. Each pair: (bytes the driver must write, bytes to make readable)."""

    def __init__(self, pairs, fail_after: int | None = None):
        self.pairs = deque(pairs)
        self.rx = bytearray()
        self.timeout = 0.05
        self.writes: list[bytes] = []
        self.fail_after = fail_after

    def write(self, data: bytes) -> int:
        if self.fail_after is not None and len(self.writes) >= self.fail_after:
            raise OSError(5, "Input/output error")
        self.writes.append(bytes(data))
        assert self.pairs, f"unexpected write {data!r}"
        want, reply = self.pairs.popleft()
        assert data == want, f"driver wrote {data!r}, expected {want!r}"
        self.rx += reply
        return len(data)

    @property
    def in_waiting(self) -> int:
        return len(self.rx)

    def read(self, size: int = 1) -> bytes:
        if self.fail_after is not None and len(self.writes) > self.fail_after:
            raise OSError(5, "Input/output error")
        out = bytes(self.rx[:size])
        del self.rx[:size]
        return out

    def reset_input_buffer(self) -> None:
        self.rx.clear()

    def done(self) -> bool:
        return not self.pairs


class ScriptedResource:
    """A pyvisa-like resource: queries answered from a dict of prefix -> reply (or a callable)."""

    def __init__(self, answers: dict[str, str]):
        self.answers = answers
        self.written: list[str] = []
        self.timeout = 2000

    def write(self, cmd: str) -> None:
        self.written.append(cmd)

    def query(self, cmd: str) -> str:
        self.written.append(cmd)
        for prefix, reply in self.answers.items():
            if cmd.startswith(prefix):
                return reply() if callable(reply) else reply
        raise AssertionError(f"unexpected query {cmd!r}")
