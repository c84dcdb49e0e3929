"""The walk through a plan that validation makes: the predicted vehicle state (`WalkState`)
and what every item's check shares (`Walk`): the issues found, the legs' costs, the geometry
of items in the world, and the horizontal travel the performance table prices.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from groundstation.dialect import Domain
from groundstation.protocols.mission_raw import Item
from missions.feasibility import (
    FenceShape,
    LegPath,
    PlannedState,
    check_path,
    fence_breach,
    surface_up,
)
from missions.model import GLOBAL_FRAMES, RELATIVE_FRAMES, Plan
from missions.performance import Cost, PerformanceTable
from missions.report import Issue, Leg
from sim_backend.params import ParamSet
from sim_backend.physics import layout as L
from sim_backend.world import World

DEFAULT_ACC_RAD = {"air": "NAV_ACC_RAD", "land": "GND_ACC_RAD"}
WATER_ACC_RAD = 1.5  # the navigator's fixed acceptance on and under the water


def resting_up(world: World, float_up: float, east: float, north: float,
               up: float = math.inf) -> float:
    """Centre height of a vehicle standing on the surface below `up`, or floating."""
    ground = surface_up(world, east, north, up)
    if world.is_water(east, north) and ground <= 0.0:
        return float_up
    return ground + L.H_STAND_M


@dataclass
class WalkState:
    domain: Domain
    east: float
    north: float
    up: float
    flying: bool = False
    heading: float = 0.0  # rad from north toward east
    moving: bool = False
    speeds: dict[Domain, float] = field(default_factory=dict)

    def vehicle(self) -> PlannedState:
        return PlannedState(self.domain, self.east, self.north, self.up, self.flying)

    @property
    def pos(self) -> tuple[float, float]:
        return self.east, self.north

    @property
    def depth(self) -> float:
        return max(-self.up, 0.0)


@dataclass
class Walk:
    plan: Plan
    items: list[Item]
    world: World
    params: ParamSet
    table: PerformanceTable
    home: tuple[float, float, float]  # east, north, up of home in world metres
    fence: tuple[FenceShape, ...]
    float_up: float
    errors: list[Issue] = field(default_factory=list)
    warnings: list[Issue] = field(default_factory=list)
    legs: list[Leg] = field(default_factory=list)
    _seen: set = field(default_factory=set)

    # ---------------------------------------------------------------- issues
    def error(self, item: int | None, fld: str, message: str) -> None:
        self._add(self.errors, item, fld, message)

    def warn(self, item: int | None, fld: str, message: str) -> None:
        self._add(self.warnings, item, fld, message)

    def _add(self, out: list[Issue], item: int | None, fld: str, message: str) -> None:
        key = (id(out), item, fld, message)
        if key not in self._seen:  # an item inside a loop reports once
            self._seen.add(key)
            out.append(Issue(item, fld, message))

    # ---------------------------------------------------------------- geometry
    def target(self, it: Item) -> tuple[float, float] | None:
        """(east, north) of an item's position, None when it has none (x = y = 0)."""
        if it.frame not in GLOBAL_FRAMES or (it.x == 0 and it.y == 0):
            return None
        north, east, _ = self.world.from_geodetic(it.x / 1e7, it.y / 1e7, 0.0)
        return east, north

    def up_of(self, it: Item) -> float:
        """Centre height (m above the water level) of an item's altitude, as the navigator
        converts it: relative frames from home, the others above the world's datum."""
        if it.frame in RELATIVE_FRAMES:
            return self.home[2] + it.z
        return it.z - self.world.origin_alt_m

    def resting_up(self, east: float, north: float, up: float = math.inf) -> float:
        return resting_up(self.world, self.float_up, east, north, up)

    # ---------------------------------------------------------------- costs
    def add_leg(self, seq: int, domain: Domain, distance: float, cost: Cost) -> None:
        self.legs.append(Leg(seq, domain, distance, cost.seconds, cost.joules / 3600.0))

    def speed(self, s: WalkState, domain: Domain) -> float | None:
        return s.speeds.get(domain)

    def check_leg(self, seq: int, path: LegPath) -> None:
        for f in check_path(self.world, path, self.params["UW_DEPTH_MAX"]):
            (self.warn if f.warning else self.error)(seq, f.field, f.message)
        # A breach is reported where the vehicle crosses the fence, not again on every item
        # it then executes outside it.
        if self.fence and fence_breach(self.fence, path.a, path.a) is None:
            breach = fence_breach(self.fence, path.a, path.b)
            if breach:
                self.error(seq, "position", f"geofence: {breach}")

    def travel(self, seq: int, s: WalkState, domain: Domain, target: tuple[float, float],
               radius: float | None, speed: float | None = None) -> tuple[float, Cost]:
        """Distance and cost of a horizontal leg to `target`; moves the state to where the
        firmware counts the waypoint reached (short of it by the acceptance)."""
        de, dn = target[0] - s.east, target[1] - s.north
        distance = math.hypot(de, dn)
        heading = math.atan2(de, dn) if distance > 0.5 else s.heading
        turn = math.atan2(math.sin(heading - s.heading), math.cos(heading - s.heading))
        name = domain.value
        speed = speed if speed is not None else self.speed(s, domain)
        cost = self.table.leg(name, speed, distance, from_rest=not s.moving, turn_rad=turn)
        point = self.table.travel_point(name, speed)
        short = point.arrive_m
        default = self._default_radius(domain)
        if radius is not None and radius > 0 and default > 0:
            short *= radius / default
        short = min(short, distance)
        if distance > 0:
            s.east, s.north = target[0] - de / distance * short, target[1] - dn / distance * short
        s.heading = heading
        return distance, cost

    def _default_radius(self, domain: Domain) -> float:
        name = DEFAULT_ACC_RAD.get(domain.value)
        return self.params[name] if name else WATER_ACC_RAD
