"""The performance table: measured legs per domain and speed (`TravelPoint`), holds, take-offs,
landings, transitions and vertical legs, and the interpolation that gives a leg's `Cost`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, fields, replace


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
