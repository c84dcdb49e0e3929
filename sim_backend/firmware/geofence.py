"""Geofence from the uploaded FENCE mission: inclusion and exclusion polygons and circles."""

from __future__ import annotations

import math

from groundstation.dialect import mavlink
from sim_backend.world import World, point_in_polygon

POLY_IN = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLY_OUT = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_IN = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CIRCLE_OUT = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION


class Geofence:
    def __init__(self, world: World) -> None:
        self.world = world
        self.inclusions: list[tuple[str, object]] = []
        self.exclusions: list[tuple[str, object]] = []

    @property
    def active(self) -> bool:
        return bool(self.inclusions or self.exclusions)

    def load(self, items: list) -> None:
        """Polygons are runs of vertex items whose param1 is the vertex count."""
        self.inclusions, self.exclusions = [], []
        i = 0
        while i < len(items):
            item = items[i]
            north, east, _ = self.world.from_geodetic(item.x / 1e7, item.y / 1e7, 0.0)
            if item.command in (CIRCLE_IN, CIRCLE_OUT):
                target = self.inclusions if item.command == CIRCLE_IN else self.exclusions
                target.append(("circle", (east, north, item.param1)))
                i += 1
            elif item.command in (POLY_IN, POLY_OUT):
                count = max(int(item.param1), 3)
                poly = []
                for vertex in items[i:i + count]:
                    n, e, _ = self.world.from_geodetic(vertex.x / 1e7, vertex.y / 1e7, 0.0)
                    poly.append((e, n))
                target = self.inclusions if item.command == POLY_IN else self.exclusions
                target.append(("polygon", tuple(poly)))
                i += count
            else:
                i += 1

    @staticmethod
    def _inside(shape: tuple[str, object], east: float, north: float) -> bool:
        kind, data = shape
        if kind == "circle":
            ce, cn, radius = data  # type: ignore[misc]
            return math.hypot(east - ce, north - cn) <= radius
        return point_in_polygon(east, north, data)  # type: ignore[arg-type]

    def breach(self, north: float, east: float) -> str | None:
        """A short description of the breach, or None inside the fence."""
        if self.inclusions and not any(self._inside(s, east, north) for s in self.inclusions):
            return "outside the inclusion fence"
        for shape in self.exclusions:
            if self._inside(shape, east, north):
                return "inside an exclusion zone"
        return None
