"""What the firmware's domain-switch interlocks will say, predicted from the ground.

The rule is the firmware's own, `groundstation.dialect.switch_refusal`; only the facts it
looks at are found differently. `refusal` takes them from what the ground station can see
(the vehicle's domain, transition, landed state and relative altitude, and whether the map has
water under it); `preview` prefers `missions.feasibility.switch_refusal`, which computes them
from the world map and the position as the firmware does from its estimate, when both are
known. The vehicle decides; this is the preview shown in the confirmation dialog.
tests/test_tui_logic.py checks both against the firmware's decisions and denial reasons over
sim://.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from groundstation.dialect import Domain, SwitchFacts, switch_refusal
from missions import feasibility
from sim_backend.world import World

DEFAULT_AIR_LAND_H = 0.5  # TRN_AIR_LAND_H default
# Seen from the ground, the hull is in the water when floating or diving, or when an air
# vehicle over water is lower than this above the surface.
NEAR_WATER_M = 0.3


@dataclass(frozen=True)
class Situation:
    """The facts the interlocks depend on, as seen from the ground."""

    domain: str | None  # a Domain's word ("air", ...), None if unknown
    transitioning: bool
    over_water: bool  # the map has water under the vehicle
    height_m: float  # height above the surface under it (land or water), NaN if unknown
    flying: bool  # air domain and not landed


def situation(domain: str | None, transitioning: bool, landed_state: str, up_m: float,
              over_water: bool, ground_up_m: float) -> Situation:
    """`up_m`: vehicle height above the water level (m); `ground_up_m`: the surface under
    it (the water level 0 over water, the land height on land)."""
    surface = 0.0 if over_water else ground_up_m
    height = up_m - surface if math.isfinite(up_m) else math.nan
    flying = domain == Domain.AIR and landed_state not in ("on ground", "undefined")
    return Situation(domain, transitioning, over_water, height, flying)


def _domain(word: object) -> Domain | None:
    """The Domain a word names, None for anything else (unknown, None)."""
    try:
        return Domain(word)
    except ValueError:
        return None


def facts(s: Situation) -> SwitchFacts:
    """The interlocks' facts as the ground sees them."""
    domain = _domain(s.domain)
    in_water = s.over_water and (domain in (Domain.UNDERWATER, Domain.SURFACE) or
                                 (math.isfinite(s.height_m) and s.height_m < NEAR_WATER_M))
    return SwitchFacts(domain, s.transitioning, in_water, s.over_water, s.height_m, s.flying)


def refusal(s: Situation, target: str, air_land_h: float = DEFAULT_AIR_LAND_H) -> str | None:
    """The reason the firmware will refuse `target`, or None if it should accept."""
    goal = _domain(target)
    if goal is None:
        return f"unknown domain {target!r}"
    return switch_refusal(facts(s), goal, air_land_h)


def preview(world: World | None, params: Mapping[str, float], s: Situation, east: float,
            north: float, up: float, target: str) -> str | None:
    """`missions.feasibility.switch_refusal` where the world map and the position are known;
    else `refusal` on the ground's situation."""
    limit = params.get("TRN_AIR_LAND_H", DEFAULT_AIR_LAND_H)
    known = all(math.isfinite(v) for v in (east, north, up))
    domain, goal = _domain(s.domain), _domain(target)
    if world is None or not known or domain is None or goal is None:
        return refusal(s, target, limit)
    state = feasibility.PlannedState(domain, east, north, up, s.flying, s.transitioning)
    return feasibility.switch_refusal(world, {"TRN_AIR_LAND_H": limit, **params}, state, goal)
