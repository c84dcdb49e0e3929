"""Validate a plan against the world, the firmware's limits and interlocks, and the battery.

`validate` walks the plan as the firmware's navigator would execute it (DO_JUMP loops
unrolled, items the navigator skips skipped, a return-to-launch ending the mission), keeping a
predicted vehicle state: domain, position, height, flying or not, heading, whether it is
moving, the speed per domain. For every item it checks the item's semantics, the domain
feasibility of the leg (missions/feasibility.py), the limits from the firmware's parameters
and the fence, and adds the leg's time and energy from the performance table measured on the
simulated vehicle (missions/performance/). The battery is the airframe's 4S pack: the state
of charge follows the charge drawn at each leg's power (with the internal resistance's sag),
and the plan must end above the critical-battery level (BAT_CRIT_THR) where the firmware's
failsafe would take over.

Coordinates: Start's east, north and up are metres from home (as LOCAL_POSITION_NED gives
them); home is the plan's home, else the world's origin, where the vehicle stands (on land) or
floats (on water) at boot. The function is pure apart from the performance table's cache, so
it may run in a worker thread.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import development as mavlink

from groundstation.protocols.missions import Item
from missions.feasibility import (
    FenceShape,
    LegPath,
    VehicleState,
    check_path,
    fence_breach,
    height_above_ground,
    in_water,
    surface_up,
    switch_refusal,
    where,
)
from missions.model import (
    CMD_SET_DOMAIN,
    GLOBAL_FRAMES,
    RELATIVE_FRAMES,
    Domain,
    Plan,
)
from missions.performance import (
    Cost,
    PerformanceTable,
    floating_up,
    make_params,
    performance_table,
)
from missions.report import Issue, Leg, Report
from sim_backend.firmware.battery import Battery
from sim_backend.firmware.runtime import validate_item as firmware_upload_check
from sim_backend.params import DEFAULT_AIRFRAME, PARAMS_BY_NAME, Airframe, ParamSet
from sim_backend.physics import layout as L
from sim_backend.world import World, get_world, lake

__all__ = ["Issue", "Leg", "Report", "Start", "validate", "validate_file"]

WAYPOINT, HOLD, RTL, LAND, TAKEOFF, JUMP, SPEED = 16, 19, 20, 21, 22, 177, 178
NAVIGATOR_COMMANDS = {WAYPOINT, HOLD, RTL, LAND, TAKEOFF, JUMP, SPEED, CMD_SET_DOMAIN}
MAX_EXECUTED = 100_000  # items executed (jumps unrolled) before validation gives up
DEFAULT_ACC_RAD = {"air": "NAV_ACC_RAD", "land": "GND_ACC_RAD"}
WATER_ACC_RAD = 1.5  # the navigator's fixed acceptance on and under the water
RTL_MIN_UP_M = 10.0  # the commander's return climbs to at least 10 m above home


@dataclass(frozen=True)
class Start:
    """Where the plan starts: metres east, north and up from home (as LOCAL_POSITION_NED
    gives them; home stands on the ground, so under water up = -(depth + home's height above
    the water)), the domain, and the battery energy (None: full). On land and on the surface
    `up` is ignored (the vehicle stands or floats)."""

    east: float = 0.0
    north: float = 0.0
    up: float = 0.0
    domain: Domain = Domain.LAND
    battery_wh: float | None = None


# ---------------------------------------------------------------------- battery
class _Pack:
    """The airframe's pack as sim_backend's battery model: OCV by state of charge, sag I R."""

    def __init__(self, airframe: Airframe) -> None:
        self.model = Battery(airframe.battery_cells, airframe.battery_capacity_ah,
                             airframe.battery_r_ohm)
        self.capacity_as = self.model.capacity_as
        n = 200
        self._soc = [i / n for i in range(n + 1)]
        wh = [0.0]
        for a, b in zip(self._soc, self._soc[1:], strict=False):
            mid = self.model.open_circuit(0.5 * (a + b))
            wh.append(wh[-1] + mid * (b - a) * self.capacity_as / 3600.0)
        self._wh = wh

    def wh_at(self, soc: float) -> float:
        """Energy (open-circuit) stored between empty and this state of charge."""
        return _interp(soc, self._soc, self._wh)

    def soc_at(self, wh: float) -> float:
        return _interp(wh, self._wh, self._soc)

    def drain(self, soc: float, joules: float, seconds: float) -> float:
        """State of charge after drawing `joules` over `seconds` from the terminals."""
        if joules <= 0.0:
            return soc
        power = joules / max(seconds, 1e-3)
        steps = max(1, int(joules / 20_000.0))  # about 0.5 % of the pack a step
        for _ in range(steps):
            volts = self.model.read((self.model.initial_soc - soc) * self.capacity_as,
                                    power).voltage_v
            soc -= joules / steps / volts / self.capacity_as
        return max(soc, 0.0)


def _interp(x: float, xs: list[float], ys: list[float]) -> float:
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    lo, hi = 0, len(xs) - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xs[mid] <= x:
            lo = mid
        else:
            hi = mid
    k = (x - xs[lo]) / (xs[hi] - xs[lo])
    return ys[lo] + (ys[hi] - ys[lo]) * k


# ---------------------------------------------------------------------- the walk
def resting_up(world: World, float_up: float, east: float, north: float,
               up: float = math.inf) -> float:
    """Centre height of a vehicle standing on the surface below `up`, or floating."""
    ground = surface_up(world, east, north, up)
    if world.is_water(east, north) and ground <= 0.0:
        return float_up
    return ground + L.H_STAND_M


@dataclass
class _State:
    domain: Domain
    east: float
    north: float
    up: float
    flying: bool = False
    heading: float = 0.0  # rad from north toward east
    moving: bool = False
    speeds: dict[Domain, float] = field(default_factory=dict)

    def vehicle(self) -> VehicleState:
        return VehicleState(self.domain, self.east, self.north, self.up, self.flying)

    @property
    def pos(self) -> tuple[float, float]:
        return self.east, self.north

    @property
    def depth(self) -> float:
        return max(-self.up, 0.0)


@dataclass
class _Walk:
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

    def speed(self, s: _State, domain: Domain) -> float | None:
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

    def travel(self, seq: int, s: _State, domain: Domain, target: tuple[float, float],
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


# ---------------------------------------------------------------------- items
def _explicit_domain(walk: _Walk, seq: int, domain: Domain) -> None:
    want = getattr(walk.plan.items[seq], "domain", None) if seq < len(walk.plan.items) else None
    if want is not None and Domain(want) != domain:
        walk.error(seq, "domain", f"the leg is marked {Domain(want).value} but the vehicle is "
                   f"in the {domain.value} domain here (a set_domain {Domain(want).value} is "
                   "missing before it?)")


def _set_domain(walk: _Walk, seq: int, it: Item, s: _State) -> None:
    code = it.param1
    if not (math.isfinite(code) and code in (0, 1, 2, 3)):
        walk.error(seq, "target", f"unknown domain {code:g} (0 air, 1 land, 2 underwater, "
                   "3 surface)")
        return
    target = Domain.from_code(int(code))
    _explicit_domain(walk, seq, target)
    if target == s.domain:
        walk.add_leg(seq, target, 0.0, Cost(0.02, 0.0))
        return
    reason = switch_refusal(walk.world, walk.params, s.vehicle(), target)
    if reason is not None:
        walk.error(seq, "target", f"the firmware refuses the switch from {s.domain.value} to "
                   f"{target.value}: {reason}")
    cost = walk.table.transition(s.domain.value, target.value)
    if cost is None:  # a pair the interlocks never allow: no measurement, already an error
        cost = Cost(0.0, 0.0)
    walk.add_leg(seq, target, 0.0, cost)
    s.domain, s.flying, s.moving = target, False, False
    if target == Domain.LAND:
        s.up = walk.resting_up(s.east, s.north, s.up)
    elif target == Domain.SURFACE:
        s.up = walk.float_up  # a submerged vehicle rises to float


def _takeoff(walk: _Walk, seq: int, it: Item, s: _State) -> None:
    _explicit_domain(walk, seq, Domain.AIR)
    if s.domain != Domain.AIR:
        walk.error(seq, "domain", f"take-off needs the air domain, the vehicle is in "
                   f"{s.domain.value} here (set_domain air is missing before it)")
        s.domain = Domain.AIR
    if walk.target(it) is not None:
        walk.warn(seq, "position", "the firmware climbs where the vehicle is: the take-off "
                  "position is ignored")
    if s.flying:
        walk.warn(seq, "command", "already flying: the take-off does nothing")
        walk.add_leg(seq, Domain.AIR, 0.0, Cost(0.02, 0.0))
        return
    climb = it.z if it.z > 0 else walk.params["MIS_TAKEOFF_ALT"]
    top = s.up + climb
    above_home = top - walk.home[2]
    if above_home > walk.params["NAV_MAX_ALT"]:
        walk.error(seq, "alt_m", f"the climb ends {above_home:.1f} m above home, above "
                   f"NAV_MAX_ALT {walk.params['NAV_MAX_ALT']:.0f} m")
    kind = "water" if in_water(walk.world, s.vehicle()) or s.up < 0 else "land"
    lift_off = max(s.up, surface_up(walk.world, s.east, s.north, s.up) + L.H_BOTTOM_M)
    walk.check_leg(seq, LegPath(Domain.AIR, s.pos, s.pos, lift_off, top))
    cost = walk.table.takeoff_cost(kind, climb + max(-s.up, 0.0))
    walk.add_leg(seq, Domain.AIR, climb, cost)
    s.up, s.flying, s.moving = top, True, False


def _air_leg(walk: _Walk, seq: int, s: _State, target: tuple[float, float], up: float,
             radius: float | None, speed: float | None = None) -> None:
    start, up0 = s.pos, s.up
    walk.check_leg(seq, LegPath(Domain.AIR, start, target, up0, up))
    distance, horizontal = walk.travel(seq, s, Domain.AIR, target, radius, speed)
    dz = up - up0
    cost = horizontal
    if abs(dz) > 0.3:
        vertical = walk.table.vertical(dz)
        power = horizontal.joules / max(horizontal.seconds, 1e-6)
        seconds = max(horizontal.seconds, vertical.seconds)
        extra = vertical.joules - walk.table.hold_w["air"] * vertical.seconds
        cost = Cost(seconds, max(power * seconds + extra, 0.0))
    walk.add_leg(seq, Domain.AIR, math.hypot(distance, dz), cost)
    s.up = up


def _landing(walk: _Walk, seq: int, s: _State) -> None:
    ground = surface_up(walk.world, s.east, s.north, s.up)
    on_water = walk.world.is_water(s.east, s.north) and ground <= 0.0
    obstacle = walk.world.obstacle_at(s.east, s.north, ground - 0.01)
    if obstacle is not None and not on_water:
        walk.warn(seq, "position", f"lands on top of obstacle {obstacle.name!r} at "
                  f"{where(s.pos)}")
    hag = height_above_ground(walk.world, s.vehicle())
    cost = walk.table.landing_cost("water" if on_water else "land", hag)
    walk.add_leg(seq, Domain.AIR, max(hag, 0.0), cost)
    s.up = walk.float_up if on_water else ground + L.H_BOTTOM_M
    s.flying, s.moving = False, False


def _land(walk: _Walk, seq: int, it: Item, s: _State) -> None:
    _explicit_domain(walk, seq, Domain.AIR)
    if s.domain != Domain.AIR:
        walk.error(seq, "domain", f"landing needs the air domain, the vehicle is in "
                   f"{s.domain.value} here (set_domain air and a take-off are missing?)")
        return
    if not s.flying:
        walk.warn(seq, "command", "not flying: there is nothing to land")
        walk.add_leg(seq, Domain.AIR, 0.0, Cost(0.02, 0.0))
        return
    target = walk.target(it)
    if target is not None:
        _air_leg(walk, seq, s, target, s.up, None)
        # Braking over the point before the descent, as measured in the trials.
        extra = max(walk.table.approach_s, 0.0)
        walk.add_leg(seq, Domain.AIR, 0.0, walk.table.hold("air", extra))
    _landing(walk, seq, s)


def _hold(walk: _Walk, seq: int, seconds: float, s: _State, fld: str) -> None:
    if not math.isfinite(seconds) or seconds < 0:
        walk.error(seq, fld, f"must be a time of 0 s or more, got {seconds:g}")
        return
    name = s.domain.value if s.domain != Domain.AIR or s.flying else "land"
    walk.add_leg(seq, s.domain, 0.0, walk.table.hold(name, seconds))
    s.moving = False


def _waypoint(walk: _Walk, seq: int, it: Item, s: _State) -> None:
    _explicit_domain(walk, seq, s.domain)
    target = walk.target(it)
    if target is None:
        walk.warn(seq, "position", "no position: the firmware skips this waypoint")
        return
    radius = it.param2 if it.param2 > 0 else None
    d = s.domain
    depth = -it.z if it.z < 0 else None
    if d == Domain.AIR:
        if not s.flying:
            walk.error(seq, "domain", "a waypoint in the air domain while landed: the "
                       "firmware stops the mission (take off first, or switch domain)")
            s.flying = True
        up = walk.up_of(it)
        above_home = up - walk.home[2]
        if above_home > walk.params["NAV_MAX_ALT"]:
            walk.error(seq, "alt_m", f"{above_home:.1f} m above home is above NAV_MAX_ALT "
                       f"{walk.params['NAV_MAX_ALT']:.0f} m")
        _air_leg(walk, seq, s, target, up, radius)
    elif d == Domain.UNDERWATER:
        _swim(walk, seq, it, s, target, radius)
    else:
        if depth is not None:
            walk.error(seq, "alt_m", f"a depth of {depth:.1f} m on a {d.value} leg: only the "
                       "underwater domain dives (set_domain underwater is missing?)")
        start = s.pos
        up = s.up
        walk.check_leg(seq, LegPath(d, start, target, up, up))
        distance, cost = walk.travel(seq, s, d, target, radius)
        walk.add_leg(seq, d, distance, cost)
        s.up = walk.resting_up(s.east, s.north, s.up + 0.5) if d == Domain.LAND else (
            walk.float_up)
    s.moving = True
    if it.param1 > 0:
        _hold(walk, seq, it.param1, s, "hold_s")
    elif it.param1 < 0 or not math.isfinite(it.param1):
        walk.error(seq, "hold_s", f"must be 0 s or more, got {it.param1:g}")


def _swim(walk: _Walk, seq: int, it: Item, s: _State, target: tuple[float, float],
          radius: float | None) -> None:
    if it.z < 0:
        depth = -it.z
    else:
        depth = s.depth
        walk.warn(seq, "alt_m", f"no depth (alt {it.z:g} m): the firmware keeps the present "
                  f"depth, {depth:.1f} m")
    start, up0 = s.pos, s.up
    distance = math.hypot(target[0] - start[0], target[1] - start[1])
    point = walk.table.travel_point("underwater", None)
    change = abs(depth - s.depth)
    run = 1.0
    if distance > 0:
        run = min(change / walk.table.dive_rate_mps * point.cruise_mps / distance, 1.0)
    walk.check_leg(seq, LegPath(Domain.UNDERWATER, start, target, up0, -depth, run))
    distance, horizontal = walk.travel(seq, s, Domain.UNDERWATER, target, radius)
    cost = horizontal
    if change > 0.3:
        vertical = walk.table.depth_change(change)
        if vertical.seconds > horizontal.seconds:
            power = vertical.joules / vertical.seconds
            cost = Cost(vertical.seconds, horizontal.joules
                        + power * (vertical.seconds - horizontal.seconds))
    walk.add_leg(seq, Domain.UNDERWATER, distance, cost)
    s.up = -depth


def _change_speed(walk: _Walk, seq: int, it: Item, s: _State) -> None:
    speed = it.param2
    walk.add_leg(seq, s.domain, 0.0, Cost(0.0, 0.0))
    if not math.isfinite(speed) or speed <= 0:
        return  # -1 or 0: "no change", as MAVLink defines it
    d = s.domain
    _explicit_domain(walk, seq, d)
    if d == Domain.UNDERWATER:
        walk.warn(seq, "speed_mps", "under water the firmware swims at its own pace: the "
                  "speed is kept but not used")
        return
    if d == Domain.AIR:
        limit, name = walk.params["MPC_XY_VEL_MAX"], "MPC_XY_VEL_MAX"
    elif d == Domain.LAND:
        limit, name = PARAMS_BY_NAME["GND_SPEED_TRIM"].max, "the land speed range"
    else:
        limit, name = PARAMS_BY_NAME["SRF_SPEED_TRIM"].max, "the surface speed range"
    if speed > limit + 1e-6:
        walk.error(seq, "speed_mps", f"{speed:g} m/s in the {d.value} domain is above {name} "
                   f"({limit:g} m/s)")
    lo, hi = walk.table.speed_range(d.value)
    if speed > hi + 1e-6:
        walk.warn(seq, "speed_mps", f"{speed:g} m/s is faster than the {hi:.2g} m/s measured in "
                  f"the {d.value} domain: the budget counts {hi:.2g} m/s")
    elif speed < lo - 1e-6:
        walk.warn(seq, "speed_mps", f"{speed:g} m/s is slower than the {lo:.2g} m/s measured in "
                  f"the {d.value} domain: the budget scales its times by the pace")
    s.speeds[d] = speed


def _return_home(walk: _Walk, seq: int, s: _State) -> None:
    """The commander's return per domain: air climbs to 10 m above home at least, flies home
    and lands; land drives home; under water it surfaces; on the surface it sails toward home
    and stops 2 m short of the shore."""
    home = walk.home[:2]
    p = walk.params
    d = s.domain
    if d == Domain.AIR:
        if not s.flying:
            return
        top = max(s.up, walk.home[2] + RTL_MIN_UP_M)
        _air_leg(walk, seq, s, s.pos, top, 1.0, p["MPC_XY_CRUISE"])
        _air_leg(walk, seq, s, home, top, None, p["MPC_XY_CRUISE"])
        _landing(walk, seq, s)
    elif d == Domain.LAND:
        walk.check_leg(seq, LegPath(d, s.pos, home, s.up, s.up))
        distance, cost = walk.travel(seq, s, d, home, 1.0, p["GND_SPEED_TRIM"])
        walk.add_leg(seq, d, distance, cost)
    elif d == Domain.UNDERWATER:
        walk.add_leg(seq, d, 0.0, walk.table.depth_change(s.depth))
        s.up = walk.float_up
    else:
        target = _shore_point(walk.world, s.pos, home)
        walk.check_leg(seq, LegPath(d, s.pos, target, s.up, s.up))
        distance, cost = walk.travel(seq, s, d, target, None, p["SRF_SPEED_TRIM"])
        walk.add_leg(seq, d, distance, cost)


def _shore_point(world: World, pos: tuple[float, float], home: tuple[float, float]
                 ) -> tuple[float, float]:
    """The commander's: the last water point 2 m short of land on the line toward home."""
    de, dn = home[0] - pos[0], home[1] - pos[1]
    dist = math.hypot(de, dn)
    last = pos
    for i in range(1, int(dist) + 1):
        p = (pos[0] + de * i / dist, pos[1] + dn * i / dist)
        if not world.is_water(*p):
            break
        last = p
    back = math.hypot(last[0] - pos[0], last[1] - pos[1])
    if back > 2.0:
        k = (back - 2.0) / back
        last = (pos[0] + (last[0] - pos[0]) * k, pos[1] + (last[1] - pos[1]) * k)
    return last


_UPLOAD_FIELDS = {  # MAV_MISSION_RESULT -> the model's field, by command
    mavlink.MAV_MISSION_INVALID_PARAM1: {CMD_SET_DOMAIN: "target", JUMP: "target",
                                         HOLD: "seconds"},
    mavlink.MAV_MISSION_INVALID_PARAM7: {},
}


def _upload_refusals(walk: _Walk) -> set[int]:
    """Items the firmware's mission server refuses at upload (its own check): the upload
    fails as a whole, so each is an error, and the walk does not execute them."""
    refused = set()
    for seq, it in enumerate(walk.items):
        result = firmware_upload_check(it)
        if result is None:
            continue
        refused.add(seq)
        name = mavlink.enums["MAV_MISSION_RESULT"][result].name
        fld = _UPLOAD_FIELDS.get(result, {}).get(it.command, "alt_m" if result ==
                                                 mavlink.MAV_MISSION_INVALID_PARAM7 else
                                                 "command")
        walk.error(seq, fld, f"the firmware refuses the upload with {name}: the value must be "
                   "a finite number in range")
    return refused


def _execute(walk: _Walk, s: _State) -> None:
    """Walk the items in the navigator's order."""
    refused = _upload_refusals(walk)
    items = walk.items
    jumps: dict[int, int] = {}
    seq = executed = 0
    while seq < len(items):
        executed += 1
        if executed > MAX_EXECUTED:
            walk.error(seq, "command", f"more than {MAX_EXECUTED} items executed: the DO_JUMP "
                       "loops are too long to budget")
            return
        it = items[seq]
        cmd = it.command
        if seq in refused:
            pass  # already an error; what it would do is unknown
        elif cmd not in NAVIGATOR_COMMANDS:
            walk.warn(seq, "command", f"command {cmd} is not executed by the firmware's "
                      "navigator: it skips it")
        elif cmd == JUMP:
            target, repeat = it.param1, it.param2
            if not (math.isfinite(target) and math.isfinite(repeat)):
                walk.error(seq, "target", "the jump target and repeat count must be numbers")
            elif not 0 <= int(target) < len(items):
                walk.error(seq, "target", f"jumps to item {int(target)}, the plan has items "
                           f"0..{len(items) - 1}")
            elif repeat < 0:
                walk.error(seq, "repeat", "repeats for ever: the mission never ends and the "
                           "battery runs out (the budget counts one pass)")
            else:
                done = jumps.get(seq, 0)
                if done < int(repeat):
                    jumps[seq] = done + 1
                    seq = int(target)
                    continue
        elif cmd == SPEED:
            _change_speed(walk, seq, it, s)
        elif cmd == CMD_SET_DOMAIN:
            _set_domain(walk, seq, it, s)
        elif cmd == TAKEOFF:
            _takeoff(walk, seq, it, s)
        elif cmd == LAND:
            _land(walk, seq, it, s)
        elif cmd == HOLD:
            _explicit_domain(walk, seq, s.domain)
            if walk.target(it) is not None:
                walk.warn(seq, "position", "the firmware holds where the vehicle is: the hold "
                          "position is ignored")
            _hold(walk, seq, it.param1, s, "seconds")
        elif cmd == RTL:
            _return_home(walk, seq, s)
            if seq + 1 < len(items):
                walk.warn(seq + 1, "command", "after the return to launch the mission is "
                          "over: this and the following items never run")
            return
        elif cmd == WAYPOINT:
            _waypoint(walk, seq, it, s)
        seq += 1


# ---------------------------------------------------------------------- entry points
def _fence_shapes(plan: Plan, world: World) -> tuple[FenceShape, ...]:
    def local(lat: float, lon: float) -> tuple[float, float]:
        north, east, _ = world.from_geodetic(lat, lon, 0.0)
        return east, north

    shapes = []
    for i, poly in enumerate(plan.fence.polygons):
        shapes.append(FenceShape(poly.inclusion, f"polygon {i}",
                                 polygon=tuple(local(*v) for v in poly.vertices)))
    for i, c in enumerate(plan.fence.circles):
        shapes.append(FenceShape(c.inclusion, f"circle {i}", centre=local(c.lat, c.lon),
                                 radius=c.radius_m))
    return tuple(shapes)


def _start_state(walk: _Walk, start: Start) -> _State:
    e, n, hup = walk.home
    east, north = e + start.east, n + start.north
    domain = Domain(start.domain)
    up = hup + start.up
    flying = False
    if domain in (Domain.LAND, Domain.SURFACE):
        up = walk.resting_up(east, north, up + 0.5)
        if domain == Domain.SURFACE:
            up = walk.float_up
    elif domain == Domain.AIR:
        state = VehicleState(domain, east, north, up)
        hag = height_above_ground(walk.world, state)
        flying = hag > walk.params["TRN_LIFTOFF_H"]
        if not flying:
            up = walk.resting_up(east, north, up + 0.5)
    else:
        up = min(up, walk.float_up)
    return _State(domain, east, north, up, flying)


def validate(plan: Plan, *, world: World | None = None,
             params: Mapping[str, float] | None = None, start: Start | None = None,
             airframe: Airframe = DEFAULT_AIRFRAME) -> Report:
    """Check `plan` and budget it; see the module docstring. Bad parameter values raise
    ValueError naming the parameter."""
    world = world if world is not None else (get_world(plan.world) if plan.world else lake())
    pset = params if isinstance(params, ParamSet) else make_params(params)
    table = performance_table(pset, airframe)
    start = start or Start()
    if plan.home is not None:
        north, east, _ = world.from_geodetic(plan.home.lat, plan.home.lon, 0.0)
    else:
        east = north = 0.0
    fl_up = floating_up(airframe)
    home = (east, north, resting_up(world, fl_up, east, north))
    walk = _Walk(plan, plan.mission_items(), world, pset, table, home,
                 _fence_shapes(plan, world), fl_up)
    state = _start_state(walk, start)
    if not walk.items:
        walk.warn(None, "items", "the plan has no mission items: nothing to fly")
    if world.wind_mps != (0.0, 0.0) or world.current_mps != (0.0, 0.0):
        walk.warn(None, "world", "the budget is for still air and water; this world has "
                  "wind or current")
    breach = fence_breach(walk.fence, state.pos, state.pos)
    if breach:
        walk.error(None, "start", f"geofence: the vehicle starts outside the fence ({breach})")
    _execute(walk, state)
    return _finish(walk, start, airframe)


def _finish(walk: _Walk, start: Start, airframe: Airframe) -> Report:
    pack = _Pack(airframe)
    full = pack.wh_at(1.0)
    battery_wh = full if start.battery_wh is None else min(max(start.battery_wh, 0.0), full)
    soc = pack.soc_at(battery_wh)
    crit, low = walk.params["BAT_CRIT_THR"], walk.params["BAT_LOW_THR"]
    per_domain: dict[str, dict[str, float]] = {}
    critical_at = low_at = None
    for leg in walk.legs:
        soc = pack.drain(soc, leg.energy_wh * 3600.0, leg.duration_s)
        if soc < crit and critical_at is None:
            critical_at = leg.item
        if soc < low and low_at is None:
            low_at = leg.item
        key = leg.domain.value
        row = per_domain.setdefault(key, {"duration_s": 0.0, "energy_wh": 0.0,
                                          "distance_m": 0.0})
        row["duration_s"] += leg.duration_s
        row["energy_wh"] += leg.energy_wh
        row["distance_m"] += leg.distance_m
    energy = sum(leg.energy_wh for leg in walk.legs)
    duration = sum(leg.duration_s for leg in walk.legs)
    reserve = pack.wh_at(soc) - pack.wh_at(crit)
    if critical_at is not None:
        walk.error(critical_at, "energy", f"energy shortfall: the battery reaches the critical "
                   f"level (BAT_CRIT_THR {crit * 100:.0f} %) here and the failsafe takes over; "
                   f"the plan needs {energy:.1f} Wh, {battery_wh - pack.wh_at(crit):.1f} Wh "
                   "are available above it")
    elif low_at is not None:
        walk.warn(low_at, "energy", f"the battery falls below BAT_LOW_THR ({low * 100:.0f} %) "
                  f"here; the plan ends at {soc * 100:.0f} %")
    return Report(tuple(walk.errors), tuple(walk.warnings), tuple(walk.legs), energy, duration,
                  battery_wh, reserve, per_domain, soc)


def validate_file(path: str | Path, *, world: World | None = None,
                  params: Mapping[str, float] | None = None, start: Start | None = None
                  ) -> Report:
    """Load and validate a plan file; a malformed file is a report with one error naming the
    file and line (MissionFileError's message), not an exception."""
    from missions.formats import MissionFileError, load

    try:
        plan = load(path)
    except MissionFileError as exc:
        return Report((Issue(exc.item, exc.field or "file", str(exc)),), (), (), 0.0, 0.0,
                      0.0, 0.0, {}, 1.0)
    return validate(plan, world=world, params=params, start=start)
