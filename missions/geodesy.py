"""Plan positions on the world's tangent plane: degrees <-> (east, north) metres around a
reference (the plan's home, a world's origin, or a (lat, lon, alt AMSL) tuple)."""

from __future__ import annotations

from dataclasses import dataclass

import pymap3d

from missions.items import NanEq
from sim_backend.world import World


@dataclass(frozen=True, eq=False)
class Home(NanEq):
    lat: float
    lon: float
    alt_amsl_m: float = 0.0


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

