"""Is a leg possible in its domain, in this world? And would the firmware accept a domain switch?

Path checks work on exact geometry, not on samples: a leg (a straight segment in local east,
north metres) is cut at every point where it crosses the edge of a world region or a fence
shape, and each piece is classified once at its middle, where nothing changes along it. So a
500-item plan costs a few thousand segment-edge tests.

`switch_refusal` applies the firmware's own interlock rule (`groundstation.dialect.switch_refusal`,
which `SimVehicle.domain_switch_refusal` applies to its estimate) to facts computed from the
world map and a planned vehicle state; tests/test_missions_validate.py checks the two agree on
real vehicle states.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from groundstation.dialect import Domain, SwitchFacts
from groundstation.dialect import switch_refusal as firmware_rule
from sim_backend.physics import layout as L
from sim_backend.world import Region, World, point_in_polygon

Point = tuple[float, float]  # (east, north) metres from the world's origin
# A submerged fraction above this counts as "in water" for the firmware (vehicle.py).
IN_WATER_FRACTION = 0.05
# The wheel-propellers hang below the centre in the water poses: the lowest point of the
# vehicle under water is the wheel rim (H_WHEEL_M below the centre, plus the 90 mm radius).
UNDERWATER_KEEL_M = L.H_WHEEL_M + 0.09
OBSTACLE_MARGIN_WARN_M = 0.5  # a flight clearing an obstacle top by less than this warns


@dataclass(frozen=True)
class PlannedState:
    """The vehicle as the plan predicts it, as the interlocks look at it: domain, centre
    position (up = m above the water level), whether an air vehicle is flying, and whether a
    transition is running."""

    domain: Domain
    east: float
    north: float
    up: float
    flying: bool = False
    transitioning: bool = False


@dataclass(frozen=True)
class Finding:
    field: str
    message: str
    warning: bool = False


def where(p: Point) -> str:
    return f"east {p[0]:.1f}, north {p[1]:.1f} m"


# ---------------------------------------------------------------------- the interlocks
def submerged_fraction(world: World, east: float, north: float, up: float) -> float:
    """The hull's submerged fraction as the physics computes it (water level 0 m)."""
    if not world.is_water(east, north):
        return 0.0
    f = (L.H_BOTTOM_M - up) / (L.H_BOTTOM_M + L.H_TOP_M)
    return min(max(f, 0.0), 1.0)


def in_water(world: World, state: PlannedState) -> bool:
    return submerged_fraction(world, state.east, state.north, state.up) > IN_WATER_FRACTION


def surface_up(world: World, east: float, north: float, up: float) -> float:
    """The solid surface or water below a vehicle whose centre is at `up`, as the firmware's
    height-above-ground estimate sees it."""
    ground = world.surface_below(east, north, up - L.H_BOTTOM_M + 0.05)
    return max(ground, 0.0) if world.is_water(east, north) else ground


def height_above_ground(world: World, state: PlannedState) -> float:
    return state.up - L.H_BOTTOM_M - surface_up(world, state.east, state.north, state.up)


def switch_facts(world: World, state: PlannedState) -> SwitchFacts:
    """What the firmware's interlocks would see of the planned state in this world."""
    return SwitchFacts(state.domain, state.transitioning, in_water(world, state),
                       world.is_water(state.east, state.north),
                       height_above_ground(world, state), state.flying)


def switch_refusal(world: World, params: Mapping[str, float], state: PlannedState,
                   target: Domain) -> str | None:
    """Why the firmware would refuse a switch to `target` in `state`, or None (its words)."""
    return firmware_rule(switch_facts(world, state), target, params["TRN_AIR_LAND_H"])


# ---------------------------------------------------------------------- segment geometry
def _edge_crossings(a: Point, b: Point, polygon: Sequence[Point]) -> list[float]:
    """Parameters t in (0, 1) where a -> b crosses an edge of the polygon."""
    out = []
    dx, dy = b[0] - a[0], b[1] - a[1]
    p1 = polygon[-1]
    for p2 in polygon:
        ex, ey = p2[0] - p1[0], p2[1] - p1[1]
        den = dx * ey - dy * ex
        if den != 0.0:
            wx, wy = p1[0] - a[0], p1[1] - a[1]
            t = (wx * ey - wy * ex) / den
            s = (wx * dy - wy * dx) / den
            if 0.0 < t < 1.0 and -1e-12 <= s <= 1.0 + 1e-12:
                out.append(t)
        p1 = p2
    return out


def _circle_crossings(a: Point, b: Point, centre: Point, radius: float) -> list[float]:
    dx, dy = b[0] - a[0], b[1] - a[1]
    fx, fy = a[0] - centre[0], a[1] - centre[1]
    qa = dx * dx + dy * dy
    if qa == 0.0:
        return []
    qb = 2.0 * (fx * dx + fy * dy)
    qc = fx * fx + fy * fy - radius * radius
    disc = qb * qb - 4.0 * qa * qc
    if disc <= 0.0:
        return []
    root = math.sqrt(disc)
    return [t for t in ((-qb - root) / (2 * qa), (-qb + root) / (2 * qa)) if 0.0 < t < 1.0]


def _bbox_hits(a: Point, b: Point, bbox: tuple[float, float, float, float]) -> bool:
    e0, n0, e1, n1 = bbox
    return not (max(a[0], b[0]) < e0 or min(a[0], b[0]) > e1 or max(a[1], b[1]) < n0
                or min(a[1], b[1]) > n1)


def pieces(a: Point, b: Point, cuts: Iterable[float]) -> list[tuple[float, float]]:
    """The parameter intervals between sorted cuts, zero-length ones dropped."""
    ts = sorted({0.0, 1.0, *cuts})
    return [(t0, t1) for t0, t1 in zip(ts, ts[1:], strict=False) if t1 - t0 > 1e-9]


def _at(a: Point, b: Point, t: float) -> Point:
    return a[0] + (b[0] - a[0]) * t, a[1] + (b[1] - a[1]) * t


def _region_cuts(world: World, a: Point, b: Point) -> list[float]:
    cuts: list[float] = []
    for r in world.regions:
        if _bbox_hits(a, b, r.bbox):
            cuts += _edge_crossings(a, b, r.polygon)
    return cuts


# ---------------------------------------------------------------------- leg paths
@dataclass(frozen=True)
class LegPath:
    """A leg as the vehicle's centre moves: from `a` to `b` (east, north), its height `up`
    changing from up_a to up_b over the first `vertical_run` of the leg's length (1 = all of
    it, the air line; under water the depth setpoint slews while the vehicle swims)."""

    domain: Domain
    a: Point
    b: Point
    up_a: float
    up_b: float
    vertical_run: float = 1.0

    def up_range(self, t0: float, t1: float) -> tuple[float, float]:
        def up(t: float) -> float:
            k = min(t / self.vertical_run, 1.0) if self.vertical_run > 0 else 1.0
            return self.up_a + (self.up_b - self.up_a) * k

        u0, u1 = up(t0), up(t1)
        return min(u0, u1), max(u0, u1)


def _obstacles_at(world: World, p: Point) -> list[Region]:
    return [r for r in world.regions if r.kind == "obstacle" and r.contains(*p)]


def _bridge_at(world: World, p: Point) -> Region | None:
    return next((r for r in world.regions if r.kind == "bridge" and r.contains(*p)), None)


def check_path(world: World, leg: LegPath, depth_limit: float) -> list[Finding]:
    """Every reason this leg cannot be travelled in its domain (first piece of each kind)."""
    found: dict[str, Finding] = {}

    def add(kind: str, finding: Finding) -> None:
        found.setdefault(kind, finding)

    a, b = leg.a, leg.b
    for t0, t1 in pieces(a, b, _region_cuts(world, a, b)):
        mid = _at(a, b, 0.5 * (t0 + t1))
        first = _at(a, b, t0)
        water = world.is_water(*mid)
        lo, hi = leg.up_range(t0, t1)
        if leg.domain == Domain.LAND:
            bridge = _bridge_at(world, mid)
            if water and bridge is None:
                add("terrain", Finding("position", f"drives into water at {where(first)}: a "
                                       "land leg must stay on land or the bridge"))
            ground = bridge.top_m if bridge is not None else world.bed_height(*mid)
            lo = hi = ground + L.H_STAND_M
        elif leg.domain in (Domain.SURFACE, Domain.UNDERWATER):
            if not water:
                kind = "sails" if leg.domain == Domain.SURFACE else "swims"
                add("terrain", Finding("position", f"{kind} onto land at {where(first)}: "
                                       f"{'a surface' if kind == 'sails' else 'an underwater'}"
                                       " leg must stay on water"))
            elif leg.domain == Domain.UNDERWATER:
                depth_here = world.water_depth(*mid)
                deepest = -lo
                if deepest + UNDERWATER_KEEL_M > depth_here:
                    add("depth", Finding("alt_m", f"depth {deepest:.1f} m does not fit the "
                                         f"{depth_here:.1f} m deep water at {where(first)} "
                                         f"(the wheels reach {UNDERWATER_KEEL_M:.2f} m "
                                         "below the centre)"))
        else:  # air: above the ground, the water and the bridge deck
            ground = max(world.bed_height(*mid), 0.0 if water else -math.inf)
            bridge = _bridge_at(world, mid)
            if bridge is not None and lo >= bridge.top_m:
                ground = max(ground, bridge.top_m)
            if lo - L.H_BOTTOM_M < ground - 1e-6:
                add("terrain", Finding("alt_m", f"flies into the "
                                       f"{'water' if water else 'ground'} at {where(first)}"))
        for r in _obstacles_at(world, mid):
            if lo < r.top_m and hi >= r.bottom_m:
                add("obstacle", Finding("position", f"runs into obstacle "
                                        f"{r.name or 'unnamed'!r} at {where(first)} (it stands "
                                        f"from {r.bottom_m:+.1f} to {r.top_m:+.1f} m)"))
            elif leg.domain == Domain.AIR and 0 <= lo - r.top_m < OBSTACLE_MARGIN_WARN_M:
                add("clearance", Finding("alt_m", f"clears obstacle {r.name or 'unnamed'!r} "
                                         f"by only {lo - r.top_m:.2f} m at {where(first)}",
                                         warning=True))
    if leg.domain == Domain.UNDERWATER:
        deepest = max(-leg.up_a, -leg.up_b)
        if deepest > depth_limit:
            add("depth_limit", Finding("alt_m", f"depth {deepest:.1f} m is deeper than "
                                       f"UW_DEPTH_MAX {depth_limit:.1f} m"))
    return list(found.values())


# ---------------------------------------------------------------------- the fence
@dataclass(frozen=True)
class FenceShape:
    """One fence shape in local metres: a polygon of (east, north) or a circle."""

    inclusion: bool
    label: str
    polygon: tuple[Point, ...] = ()
    centre: Point = (0.0, 0.0)
    radius: float = 0.0

    def contains(self, p: Point) -> bool:
        if self.polygon:
            return point_in_polygon(p[0], p[1], self.polygon)
        return math.hypot(p[0] - self.centre[0], p[1] - self.centre[1]) <= self.radius

    def cuts(self, a: Point, b: Point) -> list[float]:
        if self.polygon:
            return _edge_crossings(a, b, self.polygon)
        return _circle_crossings(a, b, self.centre, self.radius)


def fence_breach(shapes: Sequence[FenceShape], a: Point, b: Point) -> str | None:
    """Where the leg a -> b first leaves every inclusion shape or enters an exclusion one, as
    the firmware's geofence judges a position (inside any inclusion, inside no exclusion)."""
    if not shapes:
        return None
    inclusions = [s for s in shapes if s.inclusion]
    exclusions = [s for s in shapes if not s.inclusion]
    cuts = [t for s in shapes for t in s.cuts(a, b)]
    # Probe each piece at its middle (nothing changes inside a piece) and report the point
    # where it begins: the crossing. The end points are probed too (a leg of zero length).
    probes = [(0.0, 0.0)] + [(0.5 * (t0 + t1), t0) for t0, t1 in pieces(a, b, cuts)]
    probes.append((1.0, 1.0))
    for t, t_report in probes:
        p = _at(a, b, t)
        if inclusions and not any(s.contains(p) for s in inclusions):
            return f"leaves the inclusion fence at {where(_at(a, b, t_report))}"
        for s in exclusions:
            if s.contains(p):
                return f"enters exclusion {s.label} at {where(_at(a, b, t_report))}"
    return None
