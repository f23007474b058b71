"""The typed confirmation before anything on a real rig is driven (`lab run`, `lab commission`)."""

from __future__ import annotations

import sys

from drivers.errors import SafetyError


def confirm_typed(prompt: str, what: str) -> None:
    """Ask for the word ARM on the terminal; SafetyError unless it is typed. No terminal: refused
    (``what`` says what to give instead). The prompt is printed, then the line read: unlike
    ``input()``, whose readline may not be listening yet, a Ctrl-C at the prompt always interrupts."""
    if not sys.stdin.isatty():
        raise SafetyError(f"refusing to {what}: give --arm, or run interactively to confirm")
    try:
        print(prompt, end="", flush=True)
        answer = sys.stdin.readline()
    except KeyboardInterrupt:
        raise SafetyError("not armed: the confirmation was not typed") from None
    if answer.strip() != "ARM":
        raise SafetyError("not armed: the confirmation was not typed")
