"""The plan model: typed mission items with a domain per leg, a geofence, rally points and a
home, and their exact conversion to and from MISSION_ITEM_INT lists.

A plan stays a plain MISSION_ITEM_INT list on the wire (DESIGN.md "Cross-domain missions"), so
every typed item here is one item there. `Plan.from_items` types an item only when the typed
item encodes back to exactly the same item (NaN params compare equal); anything else becomes a
`RawItem` that keeps the item as it came. Names and explicit leg domains live only in the model
(and in `.mission.yaml`); MAVLink has no place for them.

Positions are degrees (latitude, longitude); `alt_m` is metres relative to home in the frames
GLOBAL_RELATIVE_ALT (3) / GLOBAL_RELATIVE_ALT_INT (6), metres AMSL in GLOBAL (0) / GLOBAL_INT (5).
A NaN latitude/longitude means "here" and is sent as x = y = 0, as PX4 reads it. Under water a
negative `alt_m` is the depth below the surface.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, fields
from enum import StrEnum
from typing import TYPE_CHECKING, ClassVar

import pymap3d
from pymavlink.dialects.v20 import development as mavlink

from groundstation.protocols.missions import FENCE, MISSION, RALLY, Item

if TYPE_CHECKING:
    from sim_backend.world import World

M = mavlink
NAN = math.nan
CMD_SET_DOMAIN = 31010  # MAV_CMD_USER_1, WUKONG_CMD_SET_DOMAIN; param1 = Domain.code
FRAME_MISSION = M.MAV_FRAME_MISSION  # 2: no position (DO_ commands)
FRAME_RELATIVE_INT = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT  # 6: the default for positions
GLOBAL_FRAMES = frozenset({0, 3, 5, 6, 10, 11})  # x, y are degrees * 1e7
RELATIVE_FRAMES = frozenset({3, 6})
FENCE_FRAME = M.MAV_FRAME_GLOBAL  # as QGC and MAVSDK send fence vertices
RALLY_FRAME = M.MAV_FRAME_GLOBAL_RELATIVE_ALT  # as QGC and MAVSDK send rally points
POLY_IN = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLY_OUT = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_IN = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CIRCLE_OUT = M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
RALLY_POINT = M.MAV_CMD_NAV_RALLY_POINT


class Domain(StrEnum):
    """The robot's four domains; `code` is the firmware's number (custom_mode low byte,
    SET_DOMAIN param1)."""

    AIR = "air"
    LAND = "land"
    UNDERWATER = "underwater"
    SURFACE = "surface"

    @property
    def code(self) -> int:
        return _DOMAIN_CODES[self]

    @classmethod
    def from_code(cls, code: int) -> Domain:
        for domain, c in _DOMAIN_CODES.items():
            if c == code:
                return domain
        raise ValueError(f"unknown domain code {code!r} (0 air, 1 land, 2 underwater, "
                         f"3 surface)")


_DOMAIN_CODES = {Domain.AIR: 0, Domain.LAND: 1, Domain.UNDERWATER: 2, Domain.SURFACE: 3}


def _same(a: object, b: object) -> bool:
    """Equality that treats NaN as equal to NaN (NaN means "unset" in MAVLink params)."""
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


class _NanEq:
    """Value equality of a frozen dataclass in which NaN fields compare equal; fields typed
    float, int or Domain are coerced on construction (so 5 and 5.0 give the same item)."""

    def __post_init__(self) -> None:
        for f in fields(self):  # type: ignore[arg-type]
            value = getattr(self, f.name)
            kind = _COERCE.get(str(f.type))
            if kind is not None and value is not None and type(value) is not kind:
                if kind is int and not float(value).is_integer():
                    raise ValueError(f"{f.name}: must be a whole number, got {value!r}")
                object.__setattr__(self, f.name, kind(value))

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        return all(_same(a, b) for a, b in zip(self._values(), other._values(), strict=True))

    def __hash__(self) -> int:
        return hash(tuple("nan" if isinstance(v, float) and math.isnan(v) else v
                          for v in self._values()))

    def _values(self) -> tuple:
        # not astuple(): that copies nested dataclasses into tuples, where NaN != NaN again
        return tuple(getattr(self, f.name) for f in fields(self))  # type: ignore[arg-type]


_COERCE = {"float": float, "int": int, "Domain": Domain, "Domain | None": Domain}


def round_half_away(value: float) -> int:
    """Round to the nearest integer, halves away from zero (C's round(), as MAVSDK does)."""
    return int(math.copysign(math.floor(abs(value) + 0.5), value))


def _int_x(deg: float) -> int:
    return 0 if math.isnan(deg) else round_half_away(deg * 1e7)


def _on_earth(item: Item) -> bool:
    """A global frame and a latitude/longitude in range (else the item stays raw)."""
    return (item.frame in GLOBAL_FRAMES and abs(item.x) <= 900_000_000
            and abs(item.y) <= 1_800_000_000)


def _deg(x: int, optional: bool) -> float:
    return NAN if optional and x == 0 else x / 1e7


# ---------------------------------------------------------------------- items
@dataclass(frozen=True, eq=False)
class _Base(_NanEq):
    name: str = field(default="", kw_only=True)
    domain: Domain | None = field(default=None, kw_only=True)  # explicit leg domain; None = infer

    COMMAND: ClassVar[int] = 0

    @property
    def command(self) -> int:
        return self.COMMAND

    @property
    def has_position(self) -> bool:
        lat, lon = getattr(self, "lat", NAN), getattr(self, "lon", NAN)
        return not (math.isnan(lat) or math.isnan(lon))

    @property
    def depth_m(self) -> float | None:
        """Depth below the surface of an item with a negative relative altitude, else None."""
        alt = getattr(self, "alt_m", NAN)
        frame = getattr(self, "frame", FRAME_MISSION)
        return -alt if frame in RELATIVE_FRAMES and alt < 0 else None

    def to_item(self, seq: int = 0, current: int = 0) -> Item:
        raise NotImplementedError

    @classmethod
    def decode(cls, item: Item) -> _Base | None:
        """The typed item an Item may be (the caller checks it encodes back exactly)."""
        raise NotImplementedError


def _positioned(seq: int, current: int, frame: int, command: int, params: Sequence[float],
                lat: float, lon: float, alt: float) -> Item:
    return Item(seq, frame, command, current, 1, *params, _int_x(lat), _int_x(lon), alt)


def _plain(seq: int, current: int, frame: int, command: int, *params: float) -> Item:
    p = (*params, 0.0, 0.0, 0.0, 0.0)[:4]
    return Item(seq, frame, command, current, 1, *p, 0, 0, 0.0)


@dataclass(frozen=True, eq=False)
class Waypoint(_Base):
    """NAV_WAYPOINT (16): fly, drive, sail or swim there by the leg's domain."""

    lat: float
    lon: float
    alt_m: float = 0.0
    hold_s: float = 0.0
    acceptance_m: float = 0.0
    pass_m: float = 0.0
    yaw_deg: float = NAN  # NaN: keep the heading the vehicle chooses (as QGC writes it)
    frame: int = FRAME_RELATIVE_INT

    COMMAND: ClassVar[int] = M.MAV_CMD_NAV_WAYPOINT

    @classmethod
    def at_depth(cls, lat: float, lon: float, depth_m: float, **kw) -> Waypoint:
        """An underwater waypoint: depth in positive metres below the surface."""
        return cls(lat, lon, -depth_m, **kw)

    def to_item(self, seq: int = 0, current: int = 0) -> Item:
        return _positioned(seq, current, self.frame, self.COMMAND,
                           (self.hold_s, self.acceptance_m, self.pass_m, self.yaw_deg),
                           self.lat, self.lon, self.alt_m)

    @classmethod
    def decode(cls, item: Item) -> Waypoint | None:
        if not _on_earth(item):
            return None
        return cls(item.x / 1e7, item.y / 1e7, item.z, item.param1, item.param2, item.param3,
                   item.param4, item.frame)


@dataclass(frozen=True, eq=False)
class Takeoff(_Base):
    """NAV_TAKEOFF (22): climb to alt_m in the air domain (from land or water)."""

    alt_m: float
    lat: float = NAN
    lon: float = NAN
    pitch_deg: float = 0.0
    yaw_deg: float = NAN
    frame: int = FRAME_RELATIVE_INT

    COMMAND: ClassVar[int] = M.MAV_CMD_NAV_TAKEOFF

    def to_item(self, seq: int = 0, current: int = 0) -> Item:
        return _positioned(seq, current, self.frame, self.COMMAND,
                           (self.pitch_deg, 0.0, 0.0, self.yaw_deg), self.lat, self.lon,
                           self.alt_m)

    @classmethod
    def decode(cls, item: Item) -> Takeoff | None:
        if not _on_earth(item):
            return None
        optional = item.x == 0 and item.y == 0
        return cls(item.z, _deg(item.x, optional), _deg(item.y, optional), item.param1,
                   item.param4, item.frame)


@dataclass(frozen=True, eq=False)
class Land(_Base):
    """NAV_LAND (21): land onto land or onto water, here (NaN) or at lat/lon."""

    lat: float = NAN
    lon: float = NAN
    alt_m: float = 0.0
    abort_alt_m: float = 0.0
    land_mode: float = 0.0
    yaw_deg: float = NAN
    frame: int = FRAME_RELATIVE_INT

    COMMAND: ClassVar[int] = M.MAV_CMD_NAV_LAND

    def to_item(self, seq: int = 0, current: int = 0) -> Item:
        return _positioned(seq, current, self.frame, self.COMMAND,
                           (self.abort_alt_m, self.land_mode, 0.0, self.yaw_deg), self.lat,
                           self.lon, self.alt_m)

    @classmethod
    def decode(cls, item: Item) -> Land | None:
        if not _on_earth(item):
            return None
        optional = item.x == 0 and item.y == 0
        return cls(_deg(item.x, optional), _deg(item.y, optional), item.z, item.param1,
                   item.param2, item.param4, item.frame)


@dataclass(frozen=True, eq=False)
class Hold(_Base):
    """NAV_LOITER_TIME (19): hold for `seconds` in any domain (hover, stop, station-keep,
    depth hold), here (NaN position) or at lat/lon/alt."""

    seconds: float
    lat: float = NAN
    lon: float = NAN
    alt_m: float = NAN
    radius_m: float = 0.0
    xtrack: float = 0.0
    frame: int = FRAME_RELATIVE_INT

    COMMAND: ClassVar[int] = M.MAV_CMD_NAV_LOITER_TIME

    def to_item(self, seq: int = 0, current: int = 0) -> Item:
        return _positioned(seq, current, self.frame, self.COMMAND,
                           (self.seconds, 0.0, self.radius_m, self.xtrack), self.lat, self.lon,
                           self.alt_m)

    @classmethod
    def decode(cls, item: Item) -> Hold | None:
        if not _on_earth(item):
            return None
        optional = item.x == 0 and item.y == 0
        return cls(item.param1, _deg(item.x, optional), _deg(item.y, optional), item.z,
                   item.param3, item.param4, item.frame)


@dataclass(frozen=True, eq=False)
class ReturnHome(_Base):
    """NAV_RETURN_TO_LAUNCH (20)."""

    frame: int = FRAME_MISSION

    COMMAND: ClassVar[int] = M.MAV_CMD_NAV_RETURN_TO_LAUNCH

    def to_item(self, seq: int = 0, current: int = 0) -> Item:
        return _plain(seq, current, self.frame, self.COMMAND)

    @classmethod
    def decode(cls, item: Item) -> ReturnHome:
        return cls(item.frame)


@dataclass(frozen=True, eq=False)
class ChangeSpeed(_Base):
    """DO_CHANGE_SPEED (178): speed_type 0 airspeed, 1 ground speed (MAVLink SPEED_TYPE)."""

    speed_mps: float
    speed_type: float = 1.0
    throttle_pct: float = -1.0  # -1: no change
    frame: int = FRAME_MISSION

    COMMAND: ClassVar[int] = M.MAV_CMD_DO_CHANGE_SPEED

    def to_item(self, seq: int = 0, current: int = 0) -> Item:
        return _plain(seq, current, self.frame, self.COMMAND, self.speed_type, self.speed_mps,
                      self.throttle_pct)

    @classmethod
    def decode(cls, item: Item) -> ChangeSpeed:
        return cls(item.param2, item.param1, item.param3, item.frame)


@dataclass(frozen=True, eq=False)
class Jump(_Base):
    """DO_JUMP (177): go to item `target` (0-based index into Plan.items) `repeat` times
    (-1: for ever)."""

    target: int
    repeat: int = 1
    frame: int = FRAME_MISSION

    COMMAND: ClassVar[int] = M.MAV_CMD_DO_JUMP

    def to_item(self, seq: int = 0, current: int = 0) -> Item:
        return _plain(seq, current, self.frame, self.COMMAND, float(self.target),
                      float(self.repeat))

    @classmethod
    def decode(cls, item: Item) -> Jump | None:
        p1, p2 = item.param1, item.param2
        if not (math.isfinite(p1) and math.isfinite(p2) and p1.is_integer()
                and p2.is_integer()):
            return None
        return cls(int(p1), int(p2), item.frame)


@dataclass(frozen=True, eq=False)
class SetDomain(_Base):
    """WUKONG_CMD_SET_DOMAIN (31010): run the transition to `target` where the vehicle is."""

    target: Domain
    frame: int = FRAME_MISSION

    COMMAND: ClassVar[int] = CMD_SET_DOMAIN

    def to_item(self, seq: int = 0, current: int = 0) -> Item:
        return _plain(seq, current, self.frame, self.COMMAND, float(Domain(self.target).code))

    @classmethod
    def decode(cls, item: Item) -> SetDomain | None:
        p1 = item.param1
        if not (math.isfinite(p1) and p1.is_integer() and int(p1) in _DOMAIN_CODES.values()):
            return None
        return cls(Domain.from_code(int(p1)), item.frame)


@dataclass(frozen=True, eq=False)
class RawItem(_Base):
    """Any other item, kept exactly (seq and current are set by its place in the plan)."""

    item: Item

    @property
    def command(self) -> int:
        return self.item.command

    @property
    def has_position(self) -> bool:
        it = self.item
        return it.frame in GLOBAL_FRAMES and (it.x != 0 or it.y != 0)

    @property
    def depth_m(self) -> float | None:
        it = self.item
        return -it.z if it.frame in RELATIVE_FRAMES and it.z < 0 else None

    def to_item(self, seq: int = 0, current: int = 0) -> Item:
        it = self.item
        return Item(seq, it.frame, it.command, current, it.autocontinue, it.param1, it.param2,
                    it.param3, it.param4, it.x, it.y, it.z, MISSION)

    @classmethod
    def decode(cls, item: Item) -> RawItem:
        return cls(item)


MissionItem = (Waypoint | Takeoff | Land | Hold | ReturnHome | ChangeSpeed | Jump | SetDomain
               | RawItem)
TYPED: tuple[type[_Base], ...] = (Waypoint, Takeoff, Land, Hold, ReturnHome, ChangeSpeed, Jump,
                                  SetDomain)
_BY_COMMAND = {cls.COMMAND: cls for cls in TYPED}


def item_from_mavlink(item: Item) -> MissionItem:
    """The typed item for a MISSION_ITEM_INT if it encodes back exactly, else a RawItem."""
    cls = _BY_COMMAND.get(item.command)
    if cls is not None and item.autocontinue == 1 and item.mission_type == MISSION:
        typed = cls.decode(item)
        if typed is not None and typed.to_item(item.seq, item.current) == item:
            return typed  # type: ignore[return-value]
    return RawItem(item)


def position_of(item: MissionItem) -> tuple[float, float, float] | None:
    """(lat, lon, alt_m) of an item that has a position, else None (alt may be NaN)."""
    if isinstance(item, RawItem):
        it = item.item
        if not item.has_position:
            return None
        return it.x / 1e7, it.y / 1e7, it.z
    if not item.has_position:
        return None
    return item.lat, item.lon, getattr(item, "alt_m", NAN)  # type: ignore[union-attr]


# ---------------------------------------------------------------------- fence, rally, home
@dataclass(frozen=True, eq=False)
class FencePolygon(_NanEq):
    vertices: tuple[tuple[float, float], ...]  # (lat, lon)
    inclusion: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "vertices", tuple((float(a), float(b))
                                                   for a, b in self.vertices))


@dataclass(frozen=True, eq=False)
class FenceCircle(_NanEq):
    lat: float
    lon: float
    radius_m: float
    inclusion: bool = True


@dataclass(frozen=True, eq=False)
class Fence(_NanEq):
    polygons: tuple[FencePolygon, ...] = ()
    circles: tuple[FenceCircle, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "polygons", tuple(self.polygons))
        object.__setattr__(self, "circles", tuple(self.circles))

    def __bool__(self) -> bool:
        return bool(self.polygons or self.circles)


@dataclass(frozen=True, eq=False)
class RallyPoint(_NanEq):
    lat: float
    lon: float
    alt_m: float = 0.0  # relative to home


@dataclass(frozen=True, eq=False)
class Home(_NanEq):
    lat: float
    lon: float
    alt_amsl_m: float = 0.0


# ---------------------------------------------------------------------- plan
@dataclass
class Plan:
    """A mission plan. `current` is the index of the item flagged current in
    MISSION_ITEM_INT (QGC and MAVSDK flag item 0; None flags none)."""

    items: list[MissionItem] = field(default_factory=list)
    home: Home | None = None
    fence: Fence = field(default_factory=Fence)
    rally: list[RallyPoint] = field(default_factory=list)
    name: str = ""
    world: str = ""  # the world the plan is made for ("" = the default, lake)
    current: int | None = 0
    cruise_speed_mps: float | None = None  # QGC's planning speeds (.plan only)
    hover_speed_mps: float | None = None

    def mission_items(self) -> list[Item]:
        """The MISSION list: seq = index, `current` on item `self.current`."""
        return [it.to_item(i, int(i == self.current)) for i, it in enumerate(self.items)]

    def fence_items(self) -> list[Item]:
        """The FENCE list: polygons (one item per vertex, param1 = vertex count) then circles
        (param1 = radius), frame GLOBAL; first item current, autocontinue 0, exactly as
        MAVSDK's QGC-plan import makes them (vehicles ignore both flags here)."""
        out: list[tuple[int, float, float, float]] = []
        for poly in self.fence.polygons:
            cmd = POLY_IN if poly.inclusion else POLY_OUT
            out += [(cmd, float(len(poly.vertices)), lat, lon) for lat, lon in poly.vertices]
        for c in self.fence.circles:
            out.append((CIRCLE_IN if c.inclusion else CIRCLE_OUT, c.radius_m, c.lat, c.lon))
        return [Item(i, FENCE_FRAME, cmd, int(i == 0), 0, p1, 0.0, 0.0, 0.0, _int_x(lat),
                     _int_x(lon), 0.0, FENCE) for i, (cmd, p1, lat, lon) in enumerate(out)]

    def rally_items(self) -> list[Item]:
        """The RALLY list, frame GLOBAL_RELATIVE_ALT, flags as in `fence_items`."""
        return [Item(i, RALLY_FRAME, RALLY_POINT, int(i == 0), 0, 0.0, 0.0, 0.0, 0.0,
                     _int_x(r.lat), _int_x(r.lon), r.alt_m, RALLY)
                for i, r in enumerate(self.rally)]

    @classmethod
    def from_items(cls, mission: Iterable[Item], fence: Iterable[Item] = (),
                   rally: Iterable[Item] = (), home: Home | None = None) -> Plan:
        """A plan from MISSION, FENCE and RALLY lists; exact for the mission list:
        `Plan.from_items(p.mission_items()).mission_items() == p.mission_items()`.
        A fence or rally item this model cannot hold raises ValueError naming it."""
        mission = list(mission)
        for i, it in enumerate(mission):
            if it.mission_type != MISSION:
                raise ValueError(f"mission item {i}: mission_type {it.mission_type} is not "
                                 f"MISSION ({MISSION})")
        current = next((i for i, it in enumerate(mission) if it.current),
                       None if mission else 0)
        items = [item_from_mavlink(it) for it in mission]
        return cls(items=items, home=home, fence=fence_from_items(fence),
                   rally=rally_from_items(rally), current=current)

    def index_of(self, name: str) -> int:
        """The index of the item called `name` (ValueError if none)."""
        for i, it in enumerate(self.items):
            if it.name == name:
                return i
        raise ValueError(f"no item named {name!r}")


def fence_from_items(items: Iterable[Item]) -> Fence:
    items = list(items)
    polygons: list[FencePolygon] = []
    circles: list[FenceCircle] = []
    i = 0
    while i < len(items):
        it = items[i]
        if it.command in (CIRCLE_IN, CIRCLE_OUT):
            circles.append(FenceCircle(it.x / 1e7, it.y / 1e7, it.param1,
                                       it.command == CIRCLE_IN))
            i += 1
        elif it.command in (POLY_IN, POLY_OUT):
            count = int(it.param1) if math.isfinite(it.param1) else 0
            run = items[i:i + count]
            if count < 3 or len(run) < count or any(v.command != it.command for v in run):
                raise ValueError(f"fence item {i}: polygon of {it.param1:g} vertices is "
                                 f"incomplete or has fewer than 3 vertices")
            polygons.append(FencePolygon(tuple((v.x / 1e7, v.y / 1e7) for v in run),
                                         it.command == POLY_IN))
            i += count
        else:
            raise ValueError(f"fence item {i}: command {it.command} is not a fence polygon "
                             f"vertex or circle")
    return Fence(tuple(polygons), tuple(circles))


def rally_from_items(items: Iterable[Item]) -> list[RallyPoint]:
    out = []
    for i, it in enumerate(items):
        if it.command != RALLY_POINT:
            raise ValueError(f"rally item {i}: command {it.command} is not a rally point")
        out.append(RallyPoint(it.x / 1e7, it.y / 1e7, it.z))
    return out


# ---------------------------------------------------------------------- geodesy
Origin = tuple[float, float, float]  # lat, lon, alt AMSL


def origin_of(ref: Home | World | Origin) -> Origin:
    if isinstance(ref, Home):
        return ref.lat, ref.lon, ref.alt_amsl_m
    if isinstance(ref, tuple):
        return ref
    return ref.origin_lat_deg, ref.origin_lon_deg, ref.origin_alt_m


def local_to_geodetic(east: float, north: float, ref: Home | World | Origin
                      ) -> tuple[float, float]:
    """(east, north) metres on the tangent plane at the reference -> (lat, lon) degrees."""
    lat0, lon0, h0 = origin_of(ref)
    lat, lon, _ = pymap3d.enu2geodetic(east, north, 0.0, lat0, lon0, h0)
    return float(lat), float(lon)


def geodetic_to_local(lat: float, lon: float, ref: Home | World | Origin
                      ) -> tuple[float, float]:
    """The inverse of `local_to_geodetic`: the tangent-plane point whose ellipsoid normal goes
    through (lat, lon). A few Newton steps on the height make the round trip exact to
    rounding (a plane point is above the ellipsoid by about d^2 / 2R)."""
    lat0, lon0, h0 = origin_of(ref)
    h = h0
    for _ in range(4):
        east, north, up = pymap3d.geodetic2enu(lat, lon, h, lat0, lon0, h0)
        if abs(up) < 1e-9:
            break
        h -= float(up)
    return float(east), float(north)


# ---------------------------------------------------------------------- domains
def _default_world() -> World:
    from sim_backend.world import lake

    return lake()


def infer_domains(plan: Plan, start: Domain = Domain.LAND, world: World | None = None
                  ) -> list[Domain]:
    """The domain the vehicle is in while executing each item, in list order (jumps are not
    followed): SET_DOMAIN switches to its target; NAV_TAKEOFF is in the air; NAV_LAND lands
    on land or, where the world has water at the landing point, on the surface (the item's
    domain is where it ends); NAV_RETURN_TO_LAUNCH keeps its domain (a return flies home)
    and, from the air, the items after it start landed at home. Explicit `item.domain`s are
    not used here: validation checks them against this."""
    world = world or _default_world()
    ref: Home | World = plan.home or world
    domain = Domain(start)
    last: tuple[float, float] | None = None  # last known lat, lon

    def ground_at(lat_lon: tuple[float, float] | None) -> Domain:
        if lat_lon is None:
            east, north = geodetic_to_local(*local_to_geodetic(0.0, 0.0, ref), world)
        else:
            east, north = geodetic_to_local(*lat_lon, world)
        return Domain.SURFACE if world.is_water(east, north) else Domain.LAND

    out: list[Domain] = []
    after: Domain | None = None
    for item in plan.items:
        if after is not None:
            domain, after = after, None
        cmd = item.command
        pos = position_of(item)
        if pos is not None:
            last = (pos[0], pos[1])
        if cmd == CMD_SET_DOMAIN:
            if isinstance(item, SetDomain):
                domain = item.target
            elif item.item.param1 in (0.0, 1.0, 2.0, 3.0):
                domain = Domain.from_code(int(item.item.param1))
        elif cmd == M.MAV_CMD_NAV_TAKEOFF:
            domain = Domain.AIR
        elif cmd == M.MAV_CMD_NAV_LAND:
            domain = ground_at(last)
        elif cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH and domain is Domain.AIR:
            out.append(domain)
            after = ground_at(None)
            last = None
            continue
        out.append(domain)
    return out


def leg_domains(plan: Plan, start: Domain = Domain.LAND, world: World | None = None
                ) -> list[Domain]:
    """Each item's explicit domain where it has one, else the inferred one."""
    inferred = infer_domains(plan, start, world)
    return [it.domain or d for it, d in zip(plan.items, inferred, strict=True)]


def item_fields(item: MissionItem) -> dict[str, object]:
    """The dataclass fields of an item by name (for reports and the YAML writer)."""
    return {f.name: getattr(item, f.name) for f in fields(item)}
