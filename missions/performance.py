"""The vehicle's performance table, measured on the simulated vehicle, and the cost of a leg.

Nothing here is fitted by hand: `build_table` runs short trial missions through the firmware's
own navigator and commander on `sim_backend`'s SimVehicle (holds in every domain, straight and
turning legs at several commanded speeds, take-offs and landings on land and on water, climbs,
dives and every domain transition the interlocks allow) and records the battery model's energy
and the time of every item. A plan's budget is then a sum over its legs of these measured
costs (missions/validate.py). Change a firmware parameter (say MPC_XY_CRUISE) and the table is
measured again, so the budget follows the vehicle, not a constant.

Building takes a few seconds; tables are cached on disk under the platformdirs user cache
directory, keyed by a hash of the airframe, the parameters at float32 and the source of
sim_backend and this module, and in memory per process (thread-safe).
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import struct
import threading
import time
from collections.abc import Mapping, Sequence
from dataclasses import asdict, astuple, dataclass, field, fields, replace
from pathlib import Path

import platformdirs

from groundstation.protocols.missions import Item
from sim_backend.firmware import px4_modes as pm
from sim_backend.firmware.commander import Commander
from sim_backend.firmware.navigator import Navigator
from sim_backend.firmware.sequencer import Domain as FwDomain
from sim_backend.params import DEFAULT_AIRFRAME, PARAMS_BY_NAME, Airframe, ParamSet
from sim_backend.physics import layout as L
from sim_backend.vehicle import SimVehicle
from sim_backend.world import World, lake

TABLE_VERSION = 2
CACHE_ENV = "WUKONG_GCS_CACHE_DIR"  # overrides the cache directory (tests, CI)
FRAME_MISSION = 2
FRAME_RELATIVE_INT = 6
WAYPOINT, HOLD, TAKEOFF, LAND, SPEED, SET_DOMAIN = 16, 19, 22, 21, 178, 31010
DOMAINS = ("air", "land", "underwater", "surface")
# Trial leg lengths (m): a tiny, a short and a long straight leg, then two turning legs. In
# the air the long leg is longer: at 5 m/s with MPC_ACC_HOR 3 m/s^2 a 20 m leg is mostly
# acceleration and braking, and its slope would not be the cruise.
D_TINY, D_SHORT, D_LONG = 3.0, 8.0, 20.0
D_LONG_AIR = 50.0
TRIAL_HOLD_S = 3.0
SETTLE_S = 2.0  # hover before a trial landing
VERTICAL_M = (5.0, 15.0)  # the air climb and descent legs
APPROACH_M = 10.0  # a landing with a position: the flight there, then the descent
TRIAL_AIR_ALT = 5.0  # m above home for the air legs
TRIAL_DEPTH = 1.5  # m for the underwater legs
TAKEOFF_LOW, TAKEOFF_HIGH = 3.0, 10.0  # m climbed by the two take-off trials
SPEED_FACTORS = (0.7, 1.0, 1.8)  # of the trim speed, land and surface (and the range's top)
AIR_SPEED_FACTORS = (0.5, 1.0)  # of MPC_XY_CRUISE (plus MPC_XY_VEL_MAX when faster)


# ---------------------------------------------------------------------- running items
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
    domain: int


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
    if v.domain == FwDomain.AIR:
        return com.rtl_phase == "land" and v.air.landed
    if v.domain == FwDomain.UNDERWATER:
        return v.est.depth < 0.15 and abs(v.est.vd) < 0.1
    return com.rtl_phase == "done"


def run_items(items: Sequence[Item], *, params: ParamSet | None = None,
              airframe: Airframe = DEFAULT_AIRFRAME, world: World | None = None,
              start_ne: tuple[float, float] = (0.0, 0.0), heading: float = 0.0,
              domain: FwDomain = FwDomain.LAND, start_down: float | None = None,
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
                          float(v.est.depth), int(v.domain)))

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


# ---------------------------------------------------------------------- the table
@dataclass(frozen=True)
class TravelPoint:
    """Legs of one domain at one commanded speed. Straight legs from a moving start of three
    lengths (x_* m from where the vehicle really was to the waypoint, t_* s), the extra time
    of a start at rest and of a turn of 90 and 180 degrees, the mean power, and how far short
    of a waypoint the vehicle is when the firmware counts it reached (its acceptance)."""

    speed_cmd: float
    x_tiny: float
    t_tiny: float
    x_short: float
    t_short: float
    x_long: float
    t_long: float
    rest_s: float
    turn90_s: float
    turn180_s: float
    power_w: float
    arrive_m: float
    cruise_w: float  # power at cruise: between the short and the long leg

    @property
    def cruise_mps(self) -> float:
        return (self.x_long - self.x_short) / max(self.t_long - self.t_short, 1e-6)

    def moving_s(self, distance: float) -> float:
        """Through the measured legs; beyond the long one at the cruise, which is no faster
        than the commanded speed (the short legs never reach it and bend the slope)."""
        if distance > self.x_long:
            cruise = self.cruise_mps
            if self.speed_cmd > 0:
                cruise = min(cruise, self.speed_cmd)
            return self.t_long + (distance - self.x_long) / cruise
        return _piecewise(distance, ((0.0, 0.0), (self.x_tiny, self.t_tiny),
                                     (self.x_short, self.t_short), (self.x_long, self.t_long)))

    def cost(self, distance: float, from_rest: bool, turn_rad: float) -> Cost:
        """A leg of `distance` m from where the vehicle is, turning by `turn_rad` first: the
        measured legs' mean power, and beyond the long leg the power at cruise."""
        seconds = self.moving_s(min(distance, self.x_long))
        beyond = self.moving_s(distance) - seconds if distance > self.x_long else 0.0
        turn = abs(turn_rad)
        if turn <= math.pi / 2:
            seconds += self.turn90_s * turn / (math.pi / 2)
        else:
            seconds += self.turn90_s + (self.turn180_s - self.turn90_s) * (
                turn - math.pi / 2) / (math.pi / 2)
        if from_rest:
            seconds += self.rest_s
        seconds = max(seconds, 0.02)
        return Cost(seconds + beyond, self.power_w * seconds + self.cruise_w * beyond)


@dataclass(frozen=True)
class Cost:
    seconds: float
    joules: float


@dataclass(frozen=True)
class PerformanceTable:
    key: str
    travel: dict[str, tuple[TravelPoint, ...]]
    hold_w: dict[str, float]
    takeoff: dict[str, tuple[tuple[float, float, float], ...]]  # kind -> (climb m, s, J)
    landing: dict[str, tuple[tuple[float, float, float], ...]]  # kind -> (height m, s, J)
    transitions: dict[str, Cost]  # "air>land"
    climb: tuple[tuple[float, float, float], ...]  # (m up, s, J) of vertical air legs
    descent: tuple[tuple[float, float, float], ...]
    approach_s: float  # extra time of a landing that flies to its position first
    dive: tuple[float, float, float]  # (depth change m, s, J) in place
    dive_rate_mps: float
    trim_mps: dict[str, float]  # the speed a leg runs at without DO_CHANGE_SPEED
    build_s: float = 0.0
    sim_s: float = 0.0
    trial_sim_s: tuple[float, ...] = ()  # simulated seconds of each trial mission

    # ------------------------------------------------------------------ queries
    def travel_point(self, domain: str, speed: float | None) -> TravelPoint:
        """The legs at a commanded speed, interpolated between the measured speeds (clamped
        to their range; None = the trim speed the trials were run at with factor 1)."""
        points = self.travel[domain]
        speed = self.trim_mps[domain] if speed is None else speed
        if len(points) == 1:
            return points[0]
        if speed < points[0].speed_cmd:
            # Slower than measured: a leg's time goes with the pace, which extrapolates; the
            # power is taken from the slowest measurement.
            slow = _between(points[0], points[1], max(speed, 0.05))
            return replace(slow, power_w=points[0].power_w, arrive_m=points[0].arrive_m,
                           cruise_w=points[0].cruise_w)
        if speed >= points[-1].speed_cmd:
            return points[-1]  # faster than measured: maybe faster than the vehicle can
        for lo, hi in zip(points, points[1:], strict=False):
            if lo.speed_cmd <= speed <= hi.speed_cmd:
                return _between(lo, hi, speed)
        return points[-1]

    def speed_range(self, domain: str) -> tuple[float, float]:
        points = self.travel[domain]
        return points[0].speed_cmd, points[-1].speed_cmd

    def leg(self, domain: str, speed: float | None, distance: float, from_rest: bool,
            turn_rad: float) -> Cost:
        """Time and energy of a leg of `distance` metres."""
        return self.travel_point(domain, speed).cost(distance, from_rest, turn_rad)

    def hold(self, domain: str, seconds: float) -> Cost:
        return Cost(seconds, self.hold_w[domain] * seconds)

    def takeoff_cost(self, kind: str, climb_m: float) -> Cost:
        return _linear_cost(self.takeoff[kind], climb_m)

    def landing_cost(self, kind: str, height_m: float) -> Cost:
        return _linear_cost(self.landing[kind], height_m)

    def transition(self, source: str, target: str) -> Cost | None:
        return self.transitions.get(f"{source}>{target}")

    def vertical(self, dz: float) -> Cost:
        """An air leg straight up (dz > 0) or down, between and beyond the measured ones."""
        points = self.climb if dz >= 0 else self.descent
        seconds = _piecewise(abs(dz), ((0.0, 0.0), *((m, s) for m, s, _ in points)))
        joules = _piecewise(abs(dz), ((0.0, 0.0), *((m, j) for m, _, j in points)))
        return Cost(max(seconds, 0.02), max(joules, 0.0))

    def depth_change(self, ddepth: float) -> Cost:
        """Time and energy to change depth in place (the depth setpoint slews at
        UW_DIVE_RATE; the item is done within 0.3 m)."""
        m, s, j = self.dive
        seconds = max(s + (abs(ddepth) - m) / self.dive_rate_mps, 0.02)
        return Cost(seconds, j / s * seconds)

    # ------------------------------------------------------------------ storage
    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, doc: dict) -> PerformanceTable:
        return cls(
            key=doc["key"],
            travel={d: tuple(TravelPoint(**p) for p in pts) for d, pts in doc["travel"].items()},
            hold_w=dict(doc["hold_w"]),
            takeoff={k: tuple(tuple(x) for x in v) for k, v in doc["takeoff"].items()},
            landing={k: tuple(tuple(x) for x in v) for k, v in doc["landing"].items()},
            transitions={k: Cost(**c) for k, c in doc["transitions"].items()},
            climb=tuple(tuple(x) for x in doc["climb"]),
            descent=tuple(tuple(x) for x in doc["descent"]), approach_s=doc["approach_s"],
            dive=tuple(doc["dive"]),
            dive_rate_mps=doc["dive_rate_mps"], trim_mps=dict(doc["trim_mps"]),
            build_s=doc.get("build_s", 0.0),
            sim_s=doc.get("sim_s", 0.0), trial_sim_s=tuple(doc.get("trial_sim_s", ())))


_PACED = frozenset({"t_tiny", "t_short", "t_long", "rest_s", "turn90_s", "turn180_s"})


def _between(lo: TravelPoint, hi: TravelPoint, speed: float) -> TravelPoint:
    """Interpolate two measured speeds: times linearly in the pace (1/speed), as a leg's time
    goes, the rest (distances, power) linearly in the speed; outside them, extrapolate."""
    k_speed = (speed - lo.speed_cmd) / (hi.speed_cmd - lo.speed_cmd)
    k_pace = (1 / speed - 1 / lo.speed_cmd) / (1 / hi.speed_cmd - 1 / lo.speed_cmd)
    values = {}
    for f in fields(TravelPoint):
        a, b = getattr(lo, f.name), getattr(hi, f.name)
        k = k_pace if f.name in _PACED else k_speed
        values[f.name] = a + (b - a) * k
    values["speed_cmd"] = speed
    return TravelPoint(**values)


def _piecewise(x: float, pts: Sequence[tuple[float, float]]) -> float:
    for (x0, y0), (x1, y1) in zip(pts, pts[1:], strict=False):
        if x <= x1:
            return y0 + (y1 - y0) * (x - x0) / (x1 - x0)
    (x0, y0), (x1, y1) = pts[-2], pts[-1]
    return y1 + (y1 - y0) * (x - x1) / (x1 - x0)


def _linear_cost(points: Sequence[tuple[float, float, float]], x: float) -> Cost:
    (x0, s0, j0), (x1, s1, j1) = points[0], points[-1]
    k = (x - x0) / (x1 - x0) if x1 != x0 else 0.0
    seconds = max(s0 + (s1 - s0) * k, 0.1)
    joules = max(j0 + (j1 - j0) * k, 0.0)
    return Cost(seconds, joules)


# ---------------------------------------------------------------------- trials
class _Script:
    """A trial mission in local metres, with a label on the items whose cost we want."""

    def __init__(self, world: World, north: float, east: float) -> None:
        self.world = world
        self.items: list[Item] = []
        self.labels: list[str] = []
        self.targets: list[tuple[float, float] | None] = []
        self.n, self.e = north, east

    def add(self, label: str, command: int, *, at: tuple[float, float] | None = None,
            z: float = 0.0, p1: float = 0.0, p2: float = 0.0) -> None:
        seq = len(self.items)
        if at is None:
            self.items.append(local_item(self.world, seq, command, z=z, p1=p1, p2=p2))
        else:
            self.n, self.e = at
            self.items.append(local_item(self.world, seq, command, at[0], at[1], z, p1, p2))
        self.labels.append(label)
        self.targets.append(at)

    def here(self) -> tuple[float, float]:
        return self.n, self.e

    def travel_block(self, prefix: str, z: float = 0.0, speed: float | None = None,
                     long_m: float = D_LONG) -> None:
        """Hold, then straight legs north (rest, long, short, tiny), a right turn and a
        reversal: the six legs TravelPoint is made of."""
        if speed is not None:
            self.add("", SPEED, p1=1.0, p2=speed)
        self.add(f"{prefix}.hold", HOLD, p1=TRIAL_HOLD_S)
        for label, dn, de in (("rest", D_SHORT, 0.0), ("long", long_m, 0.0),
                              ("short", D_SHORT, 0.0), ("tiny", D_TINY, 0.0),
                              ("turn90", 0.0, D_SHORT), ("turn180", 0.0, -D_SHORT)):
            self.add(f"{prefix}.{label}", WAYPOINT, at=(self.n + dn, self.e + de), z=z)


@dataclass(frozen=True)
class _Measured:
    seconds: float
    joules: float
    before: Mark
    after: Mark
    target: tuple[float, float] | None

    def distance(self) -> float:
        """From where the vehicle was when the item began to the item's target."""
        assert self.target is not None
        return math.hypot(self.target[0] - self.before.north, self.target[1] - self.before.east)

    def short_of_target(self) -> float:
        assert self.target is not None
        return math.hypot(self.target[0] - self.after.north, self.target[1] - self.after.east)


def _costs(script: _Script, trace: Trace) -> dict[str, _Measured]:
    """label -> what the labelled item cost."""
    if not trace.finished or trace.failed_reason:
        raise RuntimeError(f"performance trial failed: {trace.failed_reason or 'timed out'} "
                           f"at t = {trace.t_end:.1f} s")
    out: dict[str, _Measured] = {}
    for prev, cur in zip(trace.marks, trace.marks[1:], strict=False):
        label = script.labels[cur.seq]
        if label:
            out[label] = _Measured(cur.t - prev.t, cur.energy_j - prev.energy_j, prev, cur,
                                   script.targets[cur.seq])
    return out


def _travel_point(c: dict[str, _Measured], prefix: str, speed: float) -> TravelPoint:
    m = {name: c[f"{prefix}.{name}"] for name in ("rest", "long", "short", "tiny", "turn90",
                                                   "turn180")}
    x = {name: leg.distance() for name, leg in m.items()}
    t = {name: leg.seconds for name, leg in m.items()}
    straight = TravelPoint(speed, x["tiny"], t["tiny"], x["short"], t["short"], x["long"],
                           t["long"], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def extra(name: str) -> float:
        return t[name] - straight.moving_s(x[name])

    seconds = sum(t.values())
    joules = sum(leg.joules for leg in m.values())
    arrive = sum(leg.short_of_target() for leg in m.values()) / len(m)
    cruise_w = (m["long"].joules - m["short"].joules) / (t["long"] - t["short"])
    return TravelPoint(speed, x["tiny"], t["tiny"], x["short"], t["short"], x["long"],
                       t["long"], extra("rest"), extra("turn90"), extra("turn180"),
                       joules / seconds, arrive, cruise_w)


def _speeds(trim: float, factors: Sequence[float], name: str) -> list[float]:
    """The speeds measured around the trim, and the top of the declared range (validation
    refuses faster), so that every speed a plan may ask for lies inside the table."""
    decl = PARAMS_BY_NAME[name]
    return sorted({round(min(max(trim * f, decl.min), decl.max), 3) for f in factors}
                  | {decl.max})


def build_table(params: ParamSet | None = None, airframe: Airframe = DEFAULT_AIRFRAME,
                key: str = "") -> PerformanceTable:
    """Run the trial missions on the simulated vehicle and measure the table (a few s)."""
    params = params if params is not None else ParamSet()
    world = lake()
    started = time.perf_counter()
    sim_s = 0.0
    runs: list[float] = []

    def run(script: _Script, **kw) -> dict:
        nonlocal sim_s
        trace = run_items(script.items, params=params, airframe=airframe, world=world, **kw)
        sim_s += trace.t_end
        runs.append(round(trace.t_end, 1))
        return _costs(script, trace)

    floating_down = -floating_up(airframe)
    travel: dict[str, list[TravelPoint]] = {d: [] for d in DOMAINS}
    trim = {"land": params["GND_SPEED_TRIM"], "surface": params["SRF_SPEED_TRIM"]}

    # Land at its trim speed, then land <-> air, take-offs and landings on land, hover, climb.
    s = _Script(world, 0.0, 0.0)
    s.travel_block("land")
    s.add("t.land>air", SET_DOMAIN, p1=0.0)
    s.add("to.land.low", TAKEOFF, z=TAKEOFF_LOW)
    s.add("", HOLD, p1=SETTLE_S)  # a landing begins from a hover, as after a waypoint
    s.add("ld.land.low", LAND)
    s.add("to.land.high", TAKEOFF, z=TAKEOFF_HIGH)
    s.add("air.hover", HOLD, p1=TRIAL_HOLD_S)
    s.add("ld.land.high", LAND)
    s.add("t.air>land", SET_DOMAIN, p1=1.0)
    land_main = run(s)
    travel["land"].append(_travel_point(land_main, "land", trim["land"]))

    # Water: surface legs, dive, underwater legs, and every transition on the water.
    s = _Script(world, -55.0, 100.0)
    s.travel_block("surface")
    s.add("t.surface>underwater", SET_DOMAIN, p1=2.0)
    s.add("uw.dive", WAYPOINT, at=s.here(), z=-TRIAL_DEPTH)
    s.travel_block("underwater", z=-TRIAL_DEPTH)
    s.add("t.underwater>surface", SET_DOMAIN, p1=3.0)
    s.add("", HOLD, p1=5.0)
    s.add("t.surface>air", SET_DOMAIN, p1=0.0)
    s.add("to.water.low", TAKEOFF, z=TAKEOFF_LOW)
    s.add("", HOLD, p1=SETTLE_S)
    s.add("ld.water.low", LAND)
    s.add("to.water.high", TAKEOFF, z=TAKEOFF_HIGH)
    s.add("", HOLD, p1=SETTLE_S)
    s.add("ld.water.high", LAND)
    s.add("t.air>underwater", SET_DOMAIN, p1=2.0)
    s.add("t.underwater>air", SET_DOMAIN, p1=0.0)
    s.add("t.air>surface", SET_DOMAIN, p1=3.0)
    water_main = run(s, start_ne=(-55.0, 100.0), domain=FwDomain.SURFACE,
                     start_down=floating_down)
    travel["surface"].append(_travel_point(water_main, "surface", trim["surface"]))
    travel["underwater"].append(_travel_point(water_main, "underwater", 0.0))

    # Other speeds on land and on the surface.
    for domain, name, start, fw in (("land", "GND_SPEED_TRIM", (0.0, 0.0), FwDomain.LAND),
                                    ("surface", "SRF_SPEED_TRIM", (-55.0, 100.0),
                                     FwDomain.SURFACE)):
        for speed in _speeds(trim[domain], SPEED_FACTORS, name):
            if abs(speed - trim[domain]) < 1e-6:
                continue
            s = _Script(world, *start)
            s.travel_block(domain, speed=speed)
            kw = {"start_down": floating_down} if fw == FwDomain.SURFACE else {}
            travel[domain].append(_travel_point(run(s, start_ne=start, domain=fw, **kw),
                                                domain, speed))

    # Air legs at several speeds.
    cruise, vmax = params["MPC_XY_CRUISE"], params["MPC_XY_VEL_MAX"]
    vertical: dict[str, _Measured] = {}
    air_speeds = sorted({round(min(cruise * f, vmax), 3) for f in AIR_SPEED_FACTORS}
                        | ({round(vmax, 3)} if vmax > cruise + 1e-6 else set()))
    for speed in air_speeds:
        s = _Script(world, 0.0, 0.0)
        s.add("", TAKEOFF, z=TRIAL_AIR_ALT)
        s.travel_block("air", z=TRIAL_AIR_ALT, speed=speed, long_m=D_LONG_AIR)
        if abs(speed - cruise) < 1e-6:  # the vertical legs once, at the cruise speed
            low, high = VERTICAL_M
            # A hover between them: the firmware counts an air waypoint reached on the
            # horizontal speed alone, so a vertical leg would start still climbing.
            for label, z in (("climb.low", low), ("climb.high", low + high),
                             ("descent.high", low), ("descent.low", 0.0)):
                s.add(f"air.{label}", WAYPOINT, at=s.here(), z=TRIAL_AIR_ALT + z)
                s.add("", HOLD, p1=SETTLE_S)
            s.add("air.approach", LAND, at=(s.n, s.e + APPROACH_M))
        else:
            s.add("", LAND)
        measured = run(s, domain=FwDomain.AIR)
        travel["air"].append(_travel_point(measured, "air", speed))
        vertical.update({k: v for k, v in measured.items() if k.startswith("air.")})

    c = {**land_main, **water_main, **vertical}
    transitions = {k[2:]: Cost(v.seconds, v.joules) for k, v in c.items()
                   if k.startswith("t.")}

    def points(prefix: str, landing: bool) -> tuple[tuple[float, float, float], ...]:
        # A take-off against the climb it was commanded (validation knows only that), a
        # landing against the height the vehicle really had when it began.
        out = []
        for name, climb in (("low", TAKEOFF_LOW), ("high", TAKEOFF_HIGH)):
            m = c[f"{prefix}.{name}"]
            out.append((m.before.height_above_ground if landing else climb, m.seconds,
                        m.joules))
        return tuple(out)

    takeoff = {kind: points(f"to.{kind}", False) for kind in ("land", "water")}
    landing = {kind: points(f"ld.{kind}", True) for kind in ("land", "water")}
    dive = c["uw.dive"]
    vert = {f"{way}.{size}": (m, c[f"air.{way}.{size}"].seconds, c[f"air.{way}.{size}"].joules)
            for way in ("climb", "descent") for size, m in zip(("low", "high"), VERTICAL_M,
                                                                strict=True)}
    approach = c["air.approach"]
    at_cruise = next(p for p in travel["air"] if abs(p.speed_cmd - cruise) < 1e-6)
    flight = at_cruise.cost(approach.distance(), from_rest=False, turn_rad=0.0)
    landing_at = _linear_cost(landing["land"], approach.before.height_above_ground)
    approach_s = approach.seconds - flight.seconds - landing_at.seconds
    hold_w = {d: c[f"{d}.hold"].joules / c[f"{d}.hold"].seconds
              for d in ("land", "surface", "underwater")}
    hold_w["air"] = c["air.hover"].joules / c["air.hover"].seconds
    return PerformanceTable(
        key=key,
        travel={d: tuple(sorted(p, key=lambda tp: tp.speed_cmd)) for d, p in travel.items()},
        hold_w=hold_w, takeoff=takeoff, landing=landing, transitions=transitions,
        climb=(vert["climb.low"], vert["climb.high"]),
        descent=(vert["descent.low"], vert["descent.high"]), approach_s=approach_s,
        dive=(TRIAL_DEPTH, dive.seconds, dive.joules), dive_rate_mps=params["UW_DIVE_RATE"],
        trim_mps={"air": cruise, "land": trim["land"], "surface": trim["surface"],
                  "underwater": 0.0}, build_s=time.perf_counter() - started,
        sim_s=sim_s, trial_sim_s=tuple(runs))


# ---------------------------------------------------------------------- cache
def _source_hash() -> str:
    """Hash of the code the measurements depend on: sim_backend and this module."""
    h = hashlib.sha256()
    root = Path(__file__).resolve().parent.parent / "sim_backend"
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode())
        h.update(path.read_bytes())
    h.update(Path(__file__).read_bytes())
    return h.hexdigest()


def _float32(value: float) -> bytes:
    return struct.pack("<f", value)


# Limits and failsafe thresholds the trials never reach: validation reads them itself, so a
# change of one of them does not need a new measurement.
NOT_MEASURED = frozenset({"NAV_MAX_ALT", "BAT_LOW_THR", "BAT_CRIT_THR", "COM_DL_LOSS_T"})


def table_key(params: ParamSet, airframe: Airframe, source_hash: str) -> str:
    """Hash of what the measurements depend on: the airframe, the parameters as the vehicle
    stores them (float32) and the code."""
    h = hashlib.sha256()
    h.update(f"v{TABLE_VERSION}".encode())
    h.update(repr(astuple(airframe)).encode())
    for name in sorted(set(params) - NOT_MEASURED):
        h.update(name.encode())
        h.update(_float32(params[name]))
    h.update(source_hash.encode())
    return h.hexdigest()[:32]


def cache_dir() -> Path:
    env = os.environ.get(CACHE_ENV)
    return Path(env) if env else Path(platformdirs.user_cache_dir("wukong-gcs")) / "performance"


@dataclass
class TableCache:
    """Tables in memory and on disk; safe to share between threads."""

    directory: Path | None = None
    _tables: dict[str, PerformanceTable] = field(default_factory=dict)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _sources: str | None = None
    builds: int = 0

    def get(self, params: Mapping[str, float] | None = None,
            airframe: Airframe = DEFAULT_AIRFRAME) -> PerformanceTable:
        pset = params if isinstance(params, ParamSet) else make_params(params)
        with self._lock:
            if self._sources is None:
                self._sources = _source_hash()
            key = table_key(pset, airframe, self._sources)
            table = self._tables.get(key)
            if table is None:
                table = self._load(key)
            if table is None:
                table = build_table(pset, airframe, key)
                self.builds += 1
                self._store(table)
            self._tables[key] = table
            return table

    def put(self, table: PerformanceTable) -> None:
        """Keep a table measured elsewhere, in memory and on disk."""
        with self._lock:
            self._tables[table.key] = table
            self._store(table)

    def _path(self, key: str) -> Path:
        return (self.directory or cache_dir()) / f"table-{key}.json"

    def _load(self, key: str) -> PerformanceTable | None:
        path = self._path(key)
        try:
            doc = json.loads(path.read_text())
            table = PerformanceTable.from_json(doc)
        except (OSError, ValueError, KeyError, TypeError):
            return None  # missing or unreadable: measure again
        return table if table.key == key else None

    def _store(self, table: PerformanceTable) -> None:
        path = self._path(table.key)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".{os.getpid()}.{threading.get_ident()}.tmp")
            tmp.write_text(json.dumps(table.to_json()))
            os.replace(tmp, path)
        except OSError:
            pass  # a read-only cache only costs a rebuild next time


_DEFAULT_CACHE = TableCache()


def performance_table(params: Mapping[str, float] | None = None,
                      airframe: Airframe = DEFAULT_AIRFRAME,
                      cache: TableCache | None = None) -> PerformanceTable:
    """The table for these parameters (declared defaults overlaid), measured or cached."""
    return (cache or _DEFAULT_CACHE).get(params, airframe)
