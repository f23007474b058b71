"""The operator, asked to act at the rig (move the laser spot) while the engine keeps watch.

The engine brings the output to 0 V, asks, and then polls :meth:`answered` while it keeps the
heartbeat and the interlocks going, until the answer comes or the protocol's ``prompt_timeout``
runs out. A blocking function (the simulator's hand, a notebook callback) is wrapped by
:class:`CallbackOperator`; a person at a terminal answers a :class:`ConsoleOperator`.
"""

from __future__ import annotations

import queue
import sys
import threading
from typing import Callable, Protocol, TextIO


class OperatorRefused(Exception):
    """The operator declined (end of input, Ctrl-D) instead of confirming."""


class Operator(Protocol):
    def ask(self, distance: float) -> None:
        """Ask for the spot to be moved to ``distance`` (m from the clamp)."""

    def answered(self) -> bool:
        """Whether the operator has confirmed; raises OperatorRefused if they declined."""


class NoOperator:
    """A prompt on hardware with no one to answer it: the run stops safely at 0 V."""

    def ask(self, distance: float) -> None:
        pass

    def answered(self) -> bool:
        raise OperatorRefused("no operator: this run was started from Python without an operator callback")


class CallbackOperator:
    """A function that does the move and returns when it is done."""

    def __init__(self, fn: Callable[[float], None]):
        self.fn = fn

    def ask(self, distance: float) -> None:
        self.fn(distance)

    def answered(self) -> bool:
        return True


class ConsoleOperator:
    """Asks on the terminal; Enter confirms, end of input (Ctrl-D) declines, Ctrl-C aborts the run.

    Lines are read by a thread, so the engine never blocks in ``input()`` and stays responsive."""

    def __init__(self, stdin: TextIO | None = None, stdout: TextIO | None = None):
        self.stdin = stdin or sys.stdin
        self.stdout = stdout or sys.stderr
        self._lines: queue.Queue = queue.Queue()
        self._reader: threading.Thread | None = None

    def _read(self) -> None:
        while True:
            try:
                line = self.stdin.readline()
            except (OSError, ValueError):
                line = ""
            self._lines.put(line)
            if not line:
                return

    def ask(self, distance: float) -> None:
        while not self._lines.empty():  # what was typed before the question is no answer to it
            if self._lines.get_nowait() == "":
                self._lines.put("")
                break
        print(f"Output at 0 V. Move the laser spot to {distance * 1e3:.4g} mm from the clamp, then press Enter "
              "(Ctrl-C aborts) ", file=self.stdout, end="", flush=True)
        if self._reader is None:
            self._reader = threading.Thread(target=self._read, name="operator-input", daemon=True)
            self._reader.start()

    def answered(self) -> bool:
        try:
            line = self._lines.get_nowait()
        except queue.Empty:
            return False
        if line == "":
            self._lines.put("")
            raise OperatorRefused("the operator closed the input instead of confirming the laser move")
        return True
