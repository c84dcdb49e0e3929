"""The plan's geofence and rally points, and their FENCE and RALLY lists as QGC and MAVSDK
send them."""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from groundstation.dialect import mavlink as M
from groundstation.protocols.mission_raw import FENCE, RALLY, Item
from missions.items import NanEq, deg_to_e7

FENCE_FRAME = M.MAV_FRAME_GLOBAL  # as QGC and MAVSDK send fence vertices
RALLY_FRAME = M.MAV_FRAME_GLOBAL_RELATIVE_ALT  # as QGC and MAVSDK send rally points
POLY_IN = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLY_OUT = M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_IN = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CIRCLE_OUT = M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
RALLY_POINT = M.MAV_CMD_NAV_RALLY_POINT


@dataclass(frozen=True, eq=False)
class FencePolygon(NanEq):
    vertices: tuple[tuple[float, float], ...]  # (lat, lon)
    inclusion: bool = True

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "vertices", tuple((float(a), float(b))
                                                   for a, b in self.vertices))


@dataclass(frozen=True, eq=False)
class FenceCircle(NanEq):
    lat: float
    lon: float
    radius_m: float
    inclusion: bool = True


@dataclass(frozen=True, eq=False)
class Fence(NanEq):
    polygons: tuple[FencePolygon, ...] = ()
    circles: tuple[FenceCircle, ...] = ()

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "polygons", tuple(self.polygons))
        object.__setattr__(self, "circles", tuple(self.circles))

    def __bool__(self) -> bool:
        return bool(self.polygons or self.circles)


@dataclass(frozen=True, eq=False)
class RallyPoint(NanEq):
    lat: float
    lon: float
    alt_m: float = 0.0  # relative to home


def fence_to_items(fence: Fence) -> list[Item]:
    """The FENCE list: polygons (one item per vertex, param1 = vertex count) then circles
    (param1 = radius), frame GLOBAL; first item current, autocontinue 0, exactly as
    MAVSDK's QGC-plan import makes them (vehicles ignore both flags here)."""
    out: list[tuple[int, float, float, float]] = []
    for poly in fence.polygons:
        cmd = POLY_IN if poly.inclusion else POLY_OUT
        out += [(cmd, float(len(poly.vertices)), lat, lon) for lat, lon in poly.vertices]
    for c in fence.circles:
        out.append((CIRCLE_IN if c.inclusion else CIRCLE_OUT, c.radius_m, c.lat, c.lon))
    return [Item(i, FENCE_FRAME, cmd, int(i == 0), 0, p1, 0.0, 0.0, 0.0, deg_to_e7(lat),
                 deg_to_e7(lon), 0.0, FENCE) for i, (cmd, p1, lat, lon) in enumerate(out)]


def rally_to_items(rally: Iterable[RallyPoint]) -> list[Item]:
    """The RALLY list, frame GLOBAL_RELATIVE_ALT, flags as in `fence_to_items`."""
    return [Item(i, RALLY_FRAME, RALLY_POINT, int(i == 0), 0, 0.0, 0.0, 0.0, 0.0,
                 deg_to_e7(r.lat), deg_to_e7(r.lon), r.alt_m, RALLY)
            for i, r in enumerate(rally)]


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
