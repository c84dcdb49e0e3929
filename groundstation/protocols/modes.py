"""Modes and domains: resolve what the operator typed to the command that does it.

"air", "land", "underwater", "surface" are domains (WUKONG_CMD_SET_DOMAIN). Anything else is
a control mode, looked up in the vehicle's AVAILABLE_MODES ("Land Mission") and then in
PX4's own names ("Mission", "Hold", "Position", ...), so other PX4 vehicles work too.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from pymavlink.dialects.v20 import development as mavlink

from groundstation.link.port import LinkPort
from groundstation.protocols.commands import CommandClient, CommandResult
from groundstation.protocols.errors import ProtocolError
from groundstation.vehicle_state import DOMAINS, PX4_AUTO, PX4_MAIN

M = mavlink
CMD_SET_DOMAIN = 31010


@dataclass(frozen=True)
class ModeTarget:
    kind: str  # "domain" or "mode"
    name: str
    domain: int = 0
    main: int = 0
    sub: int = 0


def _norm(text: str) -> str:
    return " ".join(text.lower().replace("_", " ").replace("-", " ").split())


def resolve(text: str, available: dict[int, str] | None = None) -> ModeTarget:
    """Domain or mode for what the operator typed; raises ProtocolError if unknown."""
    key = _norm(text)
    if key in DOMAINS:
        return ModeTarget("domain", key, domain=DOMAINS.index(key))
    for custom, name in (available or {}).items():
        if _norm(name) == key or _norm(name).split(" ", 1)[-1] == key:
            return ModeTarget("mode", name, main=(custom >> 16) & 0xFF,
                              sub=(custom >> 24) & 0xFF)
    for sub, name in PX4_AUTO.items():
        if _norm(name) == key or key == f"auto {_norm(name)}":
            return ModeTarget("mode", name, main=4, sub=sub)
    for main, name in PX4_MAIN.items():
        if _norm(name) == key:
            return ModeTarget("mode", name, main=main)
    known = list(DOMAINS) + sorted(set((available or {}).values())) + list(
        PX4_MAIN.values()) + list(PX4_AUTO.values())
    raise ProtocolError(f"unknown domain or mode {text!r} (known: {', '.join(known)})")


async def fetch_available_modes(link: LinkPort, timeout_s: float = 1.5) -> dict[int, str]:
    """The vehicle's AVAILABLE_MODES (empty if it does not speak the standard modes protocol)."""
    modes: dict[int, str] = {}
    total = [None]

    def on_mode(msg) -> None:
        modes[msg["custom_mode"]] = msg["mode_name"]
        total[0] = msg["number_modes"]

    unsubscribe = link.bus.subscribe(on_mode, ["AVAILABLE_MODES"])
    try:
        client = CommandClient(link)
        try:
            await client.long(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AVAILABLE_MODES, 0)
        except ProtocolError:
            return {}
        if total[0] is None or len(modes) < total[0]:  # they often came with the ACK
            await link.bus.wait_for(["AVAILABLE_MODES"],
                                    lambda m: len(modes) >= (total[0] or 1), timeout_s)
        return modes
    finally:
        unsubscribe()


async def set_mode_or_domain(link: LinkPort, text: str,
                             progress: Callable[[int], None] | None = None
                             ) -> tuple[ModeTarget, CommandResult]:
    """Switch domain (with IN_PROGRESS progress) or control mode; waits for the final ACK."""
    target = resolve(text, await fetch_available_modes(link)
                     if _norm(text) not in DOMAINS else None)
    client = CommandClient(link)
    if target.kind == "domain":
        result = await client.long(CMD_SET_DOMAIN, target.domain, progress=progress)
    else:
        result = await client.long(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                                   target.main, target.sub)
    return target, result
