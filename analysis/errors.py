"""The one base class for input the code cannot use: a malformed file, a bad option, data that
cannot be analysed. The command line maps these (and only these, with refusals, instrument and
file-system errors) to exit 2 with a message; anything else is a bug and says so."""

from __future__ import annotations


class InputError(ValueError):
    """Input (a file, an option, a run's data) that cannot be used, and why."""
