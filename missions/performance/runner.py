"""Trial items run through the firmware's navigator and commander on a SimVehicle, with a mark
of the vehicle (time, energy, position, domain) whenever an item is reached.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from groundstation.dialect import CMD_SET_DOMAIN, Domain, mavlink
from groundstation.protocols.mission_raw import Item
from sim_backend.firmware import px4_modes as pm
from sim_backend.firmware.commander import Commander
from sim_backend.firmware.navigator import Navigator
from sim_backend.params import DEFAULT_AIRFRAME, PARAMS_BY_NAME, Airframe, ParamSet
from sim_backend.physics import layout as L
from sim_backend.vehicle import SimVehicle
from sim_backend.world import World, lake

FRAME_MISSION = mavlink.MAV_FRAME_MISSION
FRAME_RELATIVE_INT = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT
HOLD = mavlink.MAV_CMD_NAV_LOITER_TIME
TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
LAND = mavlink.MAV_CMD_NAV_LAND
SPEED = mavlink.MAV_CMD_DO_CHANGE_SPEED
SET_DOMAIN = CMD_SET_DOMAIN


@dataclass(frozen=True)
class Mark:
    """The vehicle when an item finished (seq -1: at the start)."""

    seq: int
    t: float
    energy_j: float
    north: float
    east: float
    up: float
    height_above_ground: float
    depth: float
    domain: int  # the WUKONG_DOMAIN code


@dataclass(frozen=True)
class Trace:
    marks: tuple[Mark, ...]
    finished: bool
    failed_reason: str
    t_end: float
    energy_end_j: float

    @property
    def energy_wh(self) -> float:
        return self.energy_end_j / 3600.0


def floating_up(airframe: Airframe = DEFAULT_AIRFRAME) -> float:
    """Height of the centre of gravity above the water level when floating at rest: the hull
    is submerged by the fraction whose buoyancy carries the weight."""
    height = L.H_BOTTOM_M + L.H_TOP_M
    fraction = min(airframe.weight_n / (airframe.rho_water * airframe.gravity
                                        * airframe.volume_m3), 1.0)
    return L.H_BOTTOM_M - fraction * height


def make_params(values: Mapping[str, float] | None) -> ParamSet:
    """Declared defaults overlaid with `values`. Names the firmware does not declare are
    ignored (a real vehicle's .params file holds many); a bad value raises ValueError."""
    params = ParamSet()
    for name, value in (values or {}).items():
        if name in PARAMS_BY_NAME:
            params.set(name, float(value))
    return params


def local_item(world: World, seq: int, command: int, north: float | None = None,
               east: float | None = None, z: float = 0.0, p1: float = 0.0,
               p2: float = 0.0) -> Item:
    """A MISSION_ITEM_INT at local (north, east) metres, or one without a position."""
    if north is None or east is None:
        frame = FRAME_MISSION if command in (SPEED, SET_DOMAIN) else FRAME_RELATIVE_INT
        return Item(seq, frame, command, int(seq == 0), 1, p1, p2, 0.0, 0.0, 0, 0, z)
    lat, lon, _ = world.to_geodetic(north, east, 0.0)
    return Item(seq, FRAME_RELATIVE_INT, command, int(seq == 0), 1, p1, p2, 0.0, 0.0,
                round(lat * 1e7), round(lon * 1e7), z)


def _rtl_done(com: Commander, v: SimVehicle) -> bool:
    if (com.main, com.sub) != (pm.AUTO, pm.AUTO_RTL):
        return True
    if v.domain == Domain.AIR:
        return com.rtl_phase == "land" and v.air.landed
    if v.domain == Domain.UNDERWATER:
        return v.est.depth < 0.15 and abs(v.est.vd) < 0.1
    return com.rtl_phase == "done"


def run_items(items: Sequence[Item], *, params: ParamSet | None = None,
              airframe: Airframe = DEFAULT_AIRFRAME, world: World | None = None,
              start_ne: tuple[float, float] = (0.0, 0.0), heading: float = 0.0,
              domain: Domain = Domain.LAND, start_down: float | None = None,
              seed: int = 0, limit_s: float = 3600.0) -> Trace:
    """Arm and execute `items` with the firmware's navigator and commander on a SimVehicle
    until the mission finishes or fails; after a return-to-launch item, until the return is
    complete. A mark is recorded whenever an item is reached."""
    world = world if world is not None else lake()
    v = SimVehicle(world=world, airframe=airframe, params=params, seed=seed, start_ne=start_ne,
                   heading=heading, domain=domain, start_down=start_down)
    items = list(items)
    marks: list[Mark] = []

    def mark(seq: int) -> None:
        x = v.x
        marks.append(Mark(seq, v.t, float(x[L.ENERGY_J]), float(x[L.PN]), float(x[L.PE]),
                          float(-x[L.PD]), float(v.est.height_above_ground),
                          float(v.est.depth), v.domain.code))

    def say(_severity: int, _text: str) -> None:
        return None

    com = Commander(v, say, lambda: v.t)
    hn, he, hd = com.home_ned
    home_alt = world.to_geodetic(hn, he, hd)[2]
    nav = Navigator(v, lambda: items, home_alt, say, mark, com.set_domain, com.rtl)
    com.on_mission_start = nav.start
    com.on_mission_stop = nav.stop
    v.arm()
    mark(-1)
    com.main, com.sub = pm.AUTO, pm.AUTO_MISSION
    nav.start()
    while v.t < limit_s:
        if not nav.active and _rtl_done(com, v):
            break
        v.step()
        com.update()
        nav.update()
    return Trace(tuple(marks), nav.finished, nav.failed_reason, v.t, float(v.x[L.ENERGY_J]))
