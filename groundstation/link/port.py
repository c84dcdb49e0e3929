"""What protocol clients need from a link: encode and send, the bus, and the peer's ids."""

from __future__ import annotations

from typing import Protocol

from groundstation.dialect import mavlink
from groundstation.link.bus import MessageBus


class LinkPort(Protocol):
    mav: mavlink.MAVLink  # the GCS's own encoder: its srcSystem/srcComponent are ours
    bus: MessageBus
    target_system: int
    target_component: int

    def send(self, msg: mavlink.MAVLink_message) -> None:
        """Pack with `mav` (sequence numbers, signing) and write; never blocks."""
        ...


def from_target_to_us(link: LinkPort, msg) -> bool:
    """A reply counts only from the target vehicle and addressed to us (or to everyone)."""
    return ((msg.sysid, msg.compid) == (link.target_system, link.target_component)
            and msg.get("target_system", 0) in (0, link.mav.srcSystem)
            and msg.get("target_component", 0) in (0, link.mav.srcComponent))
