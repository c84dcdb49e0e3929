"""The trial missions that measure the performance table on the simulated vehicle
(`build_table`, a few seconds): labelled scripts of items, run with `runner.run_items`, and the
cost of each labelled item.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

from groundstation.dialect import Domain
from groundstation.protocols.mission_raw import Item
from missions.performance.runner import (
    HOLD,
    LAND,
    SET_DOMAIN,
    SPEED,
    TAKEOFF,
    WAYPOINT,
    Mark,
    Trace,
    floating_up,
    local_item,
    run_items,
)
from missions.performance.table import Cost, PerformanceTable, TravelPoint, _linear_cost
from sim_backend.params import DEFAULT_AIRFRAME, PARAMS_BY_NAME, Airframe, ParamSet
from sim_backend.world import World, lake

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

    def switch(self, label: str, target: Domain) -> None:
        """A SET_DOMAIN item (param1 the domain's code) where the vehicle is."""
        self.add(label, SET_DOMAIN, p1=float(target.code))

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
    travel: dict[str, list[TravelPoint]] = {d.value: [] for d in Domain}
    trim = {"land": params["GND_SPEED_TRIM"], "surface": params["SRF_SPEED_TRIM"]}

    # Land at its trim speed, then land <-> air, take-offs and landings on land, hover, climb.
    s = _Script(world, 0.0, 0.0)
    s.travel_block("land")
    s.switch("t.land>air", Domain.AIR)
    s.add("to.land.low", TAKEOFF, z=TAKEOFF_LOW)
    s.add("", HOLD, p1=SETTLE_S)  # a landing begins from a hover, as after a waypoint
    s.add("ld.land.low", LAND)
    s.add("to.land.high", TAKEOFF, z=TAKEOFF_HIGH)
    s.add("air.hover", HOLD, p1=TRIAL_HOLD_S)
    s.add("ld.land.high", LAND)
    s.switch("t.air>land", Domain.LAND)
    land_main = run(s)
    travel["land"].append(_travel_point(land_main, "land", trim["land"]))

    # Water: surface legs, dive, underwater legs, and every transition on the water.
    s = _Script(world, -55.0, 100.0)
    s.travel_block("surface")
    s.switch("t.surface>underwater", Domain.UNDERWATER)
    s.add("uw.dive", WAYPOINT, at=s.here(), z=-TRIAL_DEPTH)
    s.travel_block("underwater", z=-TRIAL_DEPTH)
    s.switch("t.underwater>surface", Domain.SURFACE)
    s.add("", HOLD, p1=5.0)
    s.switch("t.surface>air", Domain.AIR)
    s.add("to.water.low", TAKEOFF, z=TAKEOFF_LOW)
    s.add("", HOLD, p1=SETTLE_S)
    s.add("ld.water.low", LAND)
    s.add("to.water.high", TAKEOFF, z=TAKEOFF_HIGH)
    s.add("", HOLD, p1=SETTLE_S)
    s.add("ld.water.high", LAND)
    s.switch("t.air>underwater", Domain.UNDERWATER)
    s.switch("t.underwater>air", Domain.AIR)
    s.switch("t.air>surface", Domain.SURFACE)
    water_main = run(s, start_ne=(-55.0, 100.0), domain=Domain.SURFACE,
                     start_down=floating_down)
    travel["surface"].append(_travel_point(water_main, "surface", trim["surface"]))
    travel["underwater"].append(_travel_point(water_main, "underwater", 0.0))

    # Other speeds on land and on the surface.
    for domain, name, start, fw in (("land", "GND_SPEED_TRIM", (0.0, 0.0), Domain.LAND),
                                    ("surface", "SRF_SPEED_TRIM", (-55.0, 100.0),
                                     Domain.SURFACE)):
        for speed in _speeds(trim[domain], SPEED_FACTORS, name):
            if abs(speed - trim[domain]) < 1e-6:
                continue
            s = _Script(world, *start)
            s.travel_block(domain, speed=speed)
            kw = {"start_down": floating_down} if fw == Domain.SURFACE else {}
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
        measured = run(s, domain=Domain.AIR)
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
