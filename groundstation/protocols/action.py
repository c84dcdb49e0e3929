"""The vehicle's actions, in the shape of MAVSDK's Action plugin: one typed async method per
command, each waiting for the final COMMAND_ACK (CommandClient) and returning its
CommandResult, or raising CommandDenied (with the vehicle's reason) / CommandTimeout.

The TUI's service, the scripting API (missions.api) and the CLI all send their commands
through here, so each is encoded one way on the wire:

- arm/disarm: COMPONENT_ARM_DISARM, param2 FORCE_MAGIC when forced (else 0).
- set_domain: WUKONG_CMD_SET_DOMAIN, param1 the domain's code, param2 FORCE_MAGIC when forced;
  the vehicle reports the transition with IN_PROGRESS, passed to `progress` in percent.
- set_mode: a domain name as set_domain, else DO_SET_MODE (custom mode enabled, PX4 main and
  sub mode), the name resolved in AVAILABLE_MODES and PX4's names (protocols/modes.py).
- takeoff: NAV_TAKEOFF with params 4-6 NaN and param7 the altitude AMSL (NaN: the vehicle's
  MIS_TAKEOFF_ALT).
- land: NAV_LAND "here", sent as 0, 0, 0, NaN, NaN, NaN, NaN. MAV_CMD's definition says NaN
  is the value for "use the current" yaw or position, where 0, 0 is a real place (0 N 0 E);
  QGC and MAVSDK send NaN too. The Wukong commander lands where the vehicle is whatever the
  params say (it reads NaN params 1-6 as 0 and a NaN param7 as "default"), so both encodings
  land the same; NaN is the one that means "here" to any other MAVLink vehicle.
- return_to_launch: NAV_RETURN_TO_LAUNCH, no params.

There is no goto or hold command here: the firmware has no DO_REPOSITION (missions.api's goto
runs a one-waypoint mission) and hold is a mode ("Hold").
"""

from __future__ import annotations

import math
from collections.abc import Callable

from groundstation.dialect import CMD_SET_DOMAIN, FORCE_MAGIC, Domain, mavlink
from groundstation.link.port import LinkPort
from groundstation.protocols.commands import CommandClient, CommandResult
from groundstation.protocols.modes import ModeTarget, fetch_available_modes, is_domain, resolve

M = mavlink
ProgressFn = Callable[[int], None]  # percent, 0..100


class Action:
    def __init__(self, link: LinkPort, commands: CommandClient | None = None) -> None:
        self.link = link
        self.commands = commands or CommandClient(link)

    async def arm(self, force: bool = False) -> CommandResult:
        return await self.commands.long(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, _force(force))

    async def disarm(self, force: bool = False) -> CommandResult:
        return await self.commands.long(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, _force(force))

    async def set_domain(self, domain: Domain, *, force: bool = False,
                         progress: ProgressFn | None = None) -> CommandResult:
        """Run the transition; the final ACK comes when the servos are done."""
        return await self.commands.long(CMD_SET_DOMAIN, Domain(domain).code, _force(force),
                                        progress=progress)

    async def resolve_mode(self, text: str, available: dict[int, str] | None = None
                           ) -> ModeTarget:
        """What `text` names: a domain, or a mode of `available` (None: asked for from the
        vehicle, unless `text` is a domain) or of PX4's; ProtocolError if nothing."""
        if available is None and not is_domain(text):
            available = await fetch_available_modes(self.link)
        return resolve(text, available)

    async def set_mode(self, mode: str | ModeTarget, available: dict[int, str] | None = None,
                       progress: ProgressFn | None = None) -> tuple[ModeTarget, CommandResult]:
        """Switch to a control mode, or to a domain (with `progress`), by name or target."""
        target = mode if isinstance(mode, ModeTarget) else await self.resolve_mode(
            mode, available)
        if target.kind == "domain":
            assert target.domain is not None
            return target, await self.set_domain(target.domain, progress=progress)
        return target, await self.commands.long(
            M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, target.main, target.sub)

    async def takeoff(self, alt_amsl_m: float = math.nan) -> CommandResult:
        """Take off (air domain) to `alt_amsl_m` (NaN: the vehicle's take-off altitude)."""
        return await self.commands.long(M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan,
                                        math.nan, alt_amsl_m)

    async def land(self) -> CommandResult:
        """Land where the vehicle is (see the module docstring for the encoding)."""
        return await self.commands.long(M.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan,
                                        math.nan, math.nan)

    async def return_to_launch(self) -> CommandResult:
        return await self.commands.long(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)


def _force(force: bool) -> int:
    return FORCE_MAGIC if force else 0
