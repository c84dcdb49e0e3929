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

The walk's state is in missions/walk.py, each item's check in missions/item_checks.py and the
battery in missions/budget.py.

Coordinates: Start's east, north and up are metres from home (as LOCAL_POSITION_NED gives
them); home is the plan's home, else the world's origin, where the vehicle stands (on land) or
floats (on water) at boot. The function is pure apart from the performance table's cache, so
it may run in a worker thread.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from groundstation.dialect import Domain
from missions.budget import budget_report
from missions.feasibility import FenceShape, PlannedState, fence_breach, height_above_ground
from missions.formats import MissionFileError, load
from missions.item_checks import execute
from missions.model import Plan
from missions.performance import floating_up, make_params, performance_table
from missions.report import Issue, Leg, Report
from missions.walk import Walk, WalkState, resting_up
from sim_backend.params import DEFAULT_AIRFRAME, Airframe, ParamSet
from sim_backend.world import World, get_world, lake

__all__ = ["Issue", "Leg", "Report", "Start", "validate", "validate_file"]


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


def _start_state(walk: Walk, start: Start) -> WalkState:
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
        state = PlannedState(domain, east, north, up)
        hag = height_above_ground(walk.world, state)
        flying = hag > walk.params["TRN_LIFTOFF_H"]
        if not flying:
            up = walk.resting_up(east, north, up + 0.5)
    else:
        up = min(up, walk.float_up)
    return WalkState(domain, east, north, up, flying)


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
    walk = Walk(plan, plan.mission_items(), world, pset, table, home,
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
    execute(walk, state)
    return budget_report(walk, start.battery_wh, airframe)


def validate_file(path: str | Path, *, world: World | None = None,
                  params: Mapping[str, float] | None = None, start: Start | None = None
                  ) -> Report:
    """Load and validate a plan file; a malformed file is a report with one error naming the
    file and line (MissionFileError's message), not an exception."""
    try:
        plan = load(path)
    except MissionFileError as exc:
        return Report((Issue(exc.item, exc.field or "file", str(exc)),), (), (), 0.0, 0.0,
                      0.0, 0.0, {}, 1.0)
    return validate(plan, world=world, params=params, start=start)
