"""Typed instrument errors: what went wrong on the wire, in terms a run can act on."""

from __future__ import annotations


class InstrumentError(Exception):
    """Base class: something an instrument did (or did not do) that the run must handle."""


class InstrumentTimeout(InstrumentError):
    """No complete reply within the timeout (partial bytes were discarded and the link resynced)."""


class GarbledReply(InstrumentError):
    """A reply that does not parse: wrong header, wrong width, non-numeric where a number belongs."""


class DeviceError(InstrumentError):
    """The instrument answered with an error (a Keyence ER reply, a SCPI error-queue entry)."""

    def __init__(self, message: str, code: str | int | None = None):
        super().__init__(message)
        self.code = code


class InstrumentLost(InstrumentError):
    """The link is gone (port closed, device unplugged, socket reset)."""


class SafetyError(Exception):
    """A refusal to energise: the command or configuration could exceed a limit or is unverified."""
