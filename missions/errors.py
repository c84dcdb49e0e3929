"""The scripting API's typed failures; all are groundstation ProtocolErrors, so the CLI and a
script can catch them as one type or each on its own."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from groundstation.protocols import errors


class Denied(errors.CommandDenied):
    """The vehicle refused a command; `reason` is its own STATUSTEXT."""


class Timeout(errors.ProtocolError, TimeoutError):
    """A wait, a command or a transfer did not finish in time."""


LinkLost = errors.LinkLost  # no heartbeat from the vehicle: the core's own type


class MissionFailed(errors.ProtocolError):
    """The mission stopped before its end; `reason` is the vehicle's, `item` the current one."""

    def __init__(self, reason: str, item: int | None = None) -> None:
        self.reason = reason
        self.item = item
        super().__init__(f"mission failed: {reason}")


@contextlib.contextmanager
def typed_errors() -> Iterator[None]:
    """The protocol clients' failures as this API's types (already typed ones pass)."""
    try:
        yield
    except (Denied, Timeout, LinkLost, MissionFailed):
        raise
    except errors.CommandDenied as exc:
        raise Denied(exc.command, exc.result, exc.result_name, exc.reason) from None
    except (errors.CommandTimeout, errors.TransferTimeout) as exc:
        raise Timeout(str(exc)) from None
