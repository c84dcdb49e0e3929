"""What protocol clients need from a link: encode and send, the bus, and the peer's ids."""

from __future__ import annotations

from typing import Protocol

from pymavlink.dialects.v20 import development as mavlink

from groundstation.link.bus import MessageBus


class LinkPort(Protocol):
    mav: mavlink.MAVLink  # the GCS's own encoder: its srcSystem/srcComponent are ours
    bus: MessageBus
    target_system: int
    target_component: int

    def send(self, msg: mavlink.MAVLink_message) -> None:
        """Pack with `mav` (sequence numbers, signing) and write; never blocks."""
        ...
