"""The typed confirmation before anything on a real rig is driven (`lab run`, `lab commission`)."""

from __future__ import annotations

import sys

from drivers.errors import SafetyError


def confirm_typed(prompt: str, what: str, word: str = "ARM", flag: str = "--arm", refused: str = "not armed") -> None:
    """Ask for ``word`` on the terminal; SafetyError (``refused``) unless it is typed. No terminal:
    refused (``what`` says what was asked, ``flag`` what to give instead). The prompt is printed, then
    the line read: unlike ``input()``, whose readline may not be listening yet, a Ctrl-C at the
    prompt always interrupts."""
    if not sys.stdin.isatty():
        raise SafetyError(f"refusing to {what}: give {flag}, or run interactively to confirm")
    try:
        print(prompt, end="", flush=True)
        answer = sys.stdin.readline()
    except KeyboardInterrupt:
        raise SafetyError(f"{refused}: the confirmation was not typed") from None
    if answer.strip() != word:
        raise SafetyError(f"{refused}: the confirmation was not typed")
