"""What the firmware's domain-switch interlocks will say, predicted from the ground.

The rules mirror `SimVehicle.domain_switch_refusal` (sim_backend/vehicle.py), the firmware's
own check, evaluated on what the ground station can see: the vehicle state (domain,
transition, landed state, relative altitude) and the world map (water or land under the
vehicle). The vehicle decides; this is the preview shown in the confirmation dialog.
`preview` prefers the shared mirror `missions.feasibility.switch_refusal` when the map and
the position are known, and falls back to `refusal` here otherwise; tests/test_tui_logic.py
checks both against the firmware's decisions and denial reasons over sim://.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

IN_WATER_BELOW_M = 0.05  # the vehicle counts as in water when its hull is this far below 0
DEFAULT_AIR_LAND_H = 0.5  # TRN_AIR_LAND_H default
DOMAINS = ("air", "land", "underwater", "surface")


@dataclass(frozen=True)
class Situation:
    """The facts the interlocks depend on, as seen from the ground."""

    domain: str | None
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
    flying = domain == "air" and landed_state not in ("on ground", "undefined")
    return Situation(domain, transitioning, over_water, height, flying)


def refusal(s: Situation, target: str, air_land_h: float = DEFAULT_AIR_LAND_H) -> str | None:
    """The reason the firmware will refuse `target`, or None if it should accept."""
    if target not in DOMAINS:
        return f"unknown domain {target!r}"
    if s.transitioning:
        return "a domain transition is already running"
    if target == s.domain:
        return None
    in_water = s.over_water and (s.domain in ("underwater", "surface") or
                                 (math.isfinite(s.height_m) and s.height_m < 0.3))
    if target == "land":
        if s.over_water:
            return "cannot switch to land over water"
        if math.isfinite(s.height_m) and s.height_m > air_land_h:
            return (f"cannot switch to land {s.height_m:.1f} m above ground "
                    f"(limit {air_land_h:.1f} m)")
    if target in ("underwater", "surface") and not in_water:
        return f"cannot switch to {target}: not in water"
    if s.domain == "air" and s.flying and target != "air":
        return "land first: the vehicle is flying"
    return None



def preview(world, params: dict[str, float], s: Situation, east: float, north: float,
            up: float, target: str) -> str | None:
    """The shared mirror of the firmware, `missions.feasibility.switch_refusal`, where the
    world map and the position are known; else `refusal` on the ground's situation."""
    limit = params.get("TRN_AIR_LAND_H", DEFAULT_AIR_LAND_H)
    known = all(math.isfinite(v) for v in (east, north, up))
    if world is None or not known or s.domain not in DOMAINS or target not in DOMAINS:
        return refusal(s, target, limit)
    try:
        from missions import feasibility
        from missions.model import Domain
    except ImportError:
        return refusal(s, target, limit)
    state = feasibility.VehicleState(Domain(s.domain), east, north, up, s.flying,
                                     s.transitioning)
    return feasibility.switch_refusal(world, {"TRN_AIR_LAND_H": limit, **params}, state,
                                      Domain(target))
