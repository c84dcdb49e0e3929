"""Typed failures of the protocol clients; every message names what failed.

All derive from `ProtocolError`, so a caller (the CLI) can catch one type and print it.
"""

from __future__ import annotations


class ProtocolError(Exception):
    """A MAVLink protocol exchange with the vehicle failed."""


class CommandDenied(ProtocolError):
    """The vehicle answered a command with a result other than ACCEPTED or IN_PROGRESS."""

    def __init__(self, command: str, result: int, result_name: str, reason: str = "") -> None:
        self.command = command
        self.result = result
        self.result_name = result_name
        self.reason = reason  # the vehicle's STATUSTEXT seen around the ACK, or ""
        text = f"{command}: {result_name}"
        super().__init__(f"{text}: {reason}" if reason else text)


class CommandTimeout(ProtocolError):
    """No final COMMAND_ACK: none at all after the retries, or IN_PROGRESS for too long."""


class MissionTransferError(ProtocolError):
    """The vehicle ended a mission transfer with a MISSION_ACK error (or refused a request)."""

    def __init__(self, message: str, code: int, code_name: str, seq: int | None = None) -> None:
        self.code = code
        self.code_name = code_name  # e.g. "MAV_MISSION_UNSUPPORTED_FRAME"
        self.seq = seq  # the item the error is about, when known
        super().__init__(message)


class TransferTimeout(ProtocolError):
    """A mission or parameter exchange got no answer after its retries."""


class ParamError(ProtocolError):
    """The vehicle refused or does not know a parameter; the message carries its reason."""

    def __init__(self, message: str, name: str = "", reason: str = "") -> None:
        self.name = name
        self.reason = reason
        super().__init__(message)


class LinkLost(ProtocolError):
    """The link went away while an exchange was running."""
