"""What the dialect's XML cannot say: the domain as one Python type, the custom_mode layout,
the forced-switch value, and the domain-switch interlock rule the firmware applies.

`Domain` is a StrEnum so that its members read and compare as the operator's words ("air"),
and carry their wire code (`Domain.AIR.code == WUKONG_DOMAIN_AIR`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

from groundstation.dialect import wukong as mavlink

CMD_SET_DOMAIN = mavlink.WUKONG_CMD_SET_DOMAIN
TRANSITION_BIT = mavlink.WUKONG_CUSTOM_MODE_FLAG_TRANSITION
FORCE_MAGIC = 21196  # PX4's and ArduPilot's "force" value (arm/disarm param2), here param2
DOMAIN_MASK = 0xFF


class Domain(StrEnum):
    AIR = "air"
    LAND = "land"
    UNDERWATER = "underwater"
    SURFACE = "surface"

    @property
    def code(self) -> int:
        """The WUKONG_DOMAIN value (param1 of the switch, low byte of custom_mode)."""
        return _CODES[self]

    @classmethod
    def from_code(cls, code: int) -> Domain:
        try:
            return _BY_CODE[int(code)]
        except (KeyError, ValueError, TypeError, OverflowError):
            known = ", ".join(f"{c} {d.value}" for c, d in _BY_CODE.items())
            raise ValueError(f"unknown domain code {code!r} ({known})") from None

    @classmethod
    def parse(cls, text: str) -> Domain:
        """A domain from its name in any case ("air", "AIR")."""
        try:
            return cls(str(text).strip().lower())
        except ValueError:
            raise ValueError(f"unknown domain {text!r} (one of "
                             f"{', '.join(d.value for d in cls)})") from None


_CODES = {Domain.AIR: mavlink.WUKONG_DOMAIN_AIR, Domain.LAND: mavlink.WUKONG_DOMAIN_LAND,
          Domain.UNDERWATER: mavlink.WUKONG_DOMAIN_UNDERWATER,
          Domain.SURFACE: mavlink.WUKONG_DOMAIN_SURFACE}
_BY_CODE = {code: d for d, code in _CODES.items()}


@dataclass(frozen=True)
class CustomMode:
    """HEARTBEAT.custom_mode taken apart: PX4's main and sub mode, the domain (None for a
    code this dialect does not know) and whether a transition is running."""

    main: int
    sub: int
    domain: Domain | None
    transition: bool


def encode_custom_mode(main: int, sub: int, domain: Domain, transition: bool) -> int:
    return ((main << 16) | (sub << 24) | (TRANSITION_BIT if transition else 0)
            | Domain(domain).code)


def decode_custom_mode(custom_mode: int) -> CustomMode:
    code = custom_mode & DOMAIN_MASK
    return CustomMode((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF,
                      _BY_CODE.get(code), bool(custom_mode & TRANSITION_BIT))


@dataclass(frozen=True)
class SwitchFacts:
    """What the domain-switch interlocks look at, however the caller knows it: the firmware
    from its estimate, the planner from the world map, the TUI from telemetry.
    `height_m`: height of the hull's bottom above the surface below it (NaN if unknown)."""

    domain: Domain | None
    transitioning: bool
    in_water: bool  # the hull is in the water
    over_water: bool  # there is water below the vehicle
    height_m: float
    flying: bool  # air domain and not landed


def switch_refusal(facts: SwitchFacts, target: Domain, air_land_h: float) -> str | None:
    """The firmware's interlock rule: why a switch to `target` is refused, or None.

    `air_land_h` is TRN_AIR_LAND_H. The words are the firmware's STATUSTEXT."""
    target = Domain(target)
    if facts.transitioning:
        return "a domain transition is already running"
    if target == facts.domain:
        return None
    if target == Domain.LAND:
        if facts.in_water or facts.over_water:
            return "cannot switch to land over water"
        if not math.isnan(facts.height_m) and facts.height_m > air_land_h:  # NaN: unknown
            return (f"cannot switch to land {facts.height_m:.1f} m above ground "
                    f"(limit {air_land_h:.1f} m)")
    if target in (Domain.UNDERWATER, Domain.SURFACE) and not facts.in_water:
        return f"cannot switch to {target.value}: not in water"
    if facts.domain == Domain.AIR and facts.flying and target != Domain.AIR:
        return "land first: the vehicle is flying"
    return None
