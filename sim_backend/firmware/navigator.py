"""Navigator: executes a cross-domain mission, one MISSION_ITEM_INT at a time.

Items (DESIGN.md "Cross-domain missions"): WUKONG_CMD_SET_DOMAIN (the dialect's) runs a transition
where the vehicle is; NAV_WAYPOINT flies, drives, sails or swims by the current domain (under
water a negative altitude is the depth below the surface, in metres); NAV_TAKEOFF and NAV_LAND
in the air; NAV_LOITER_TIME holds in any domain; NAV_RETURN_TO_LAUNCH, DO_CHANGE_SPEED and
DO_JUMP as MAVLink defines them. A refused or impossible item stops the mission with a reason.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from groundstation.dialect import CMD_SET_DOMAIN, Domain, mavlink
from sim_backend.vehicle import SimVehicle

WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT
TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
LAND = mavlink.MAV_CMD_NAV_LAND
LOITER_TIME = mavlink.MAV_CMD_NAV_LOITER_TIME
RTL = mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
CHANGE_SPEED = mavlink.MAV_CMD_DO_CHANGE_SPEED
JUMP = mavlink.MAV_CMD_DO_JUMP
RELATIVE_FRAMES = (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
GLOBAL_FRAMES = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT, *RELATIVE_FRAMES)
_DOMAIN_CODES = frozenset(d.code for d in Domain)
SUPPORTED = {CMD_SET_DOMAIN, WAYPOINT, TAKEOFF, LAND, LOITER_TIME, RTL, CHANGE_SPEED, JUMP}


@dataclass
class _Run:
    seq: int = 0
    phase: str = ""
    t_start: float = 0.0
    hold_until: float | None = None


class Navigator:
    def __init__(self, vehicle: SimVehicle, items: Callable[[], list], home_alt_amsl: float,
                 say: Callable[[int, str], None], reached: Callable[[int], None],
                 set_domain: Callable[[Domain], object], rtl: Callable[[], object]) -> None:
        self.v = vehicle
        self.items = items
        self.home_alt = home_alt_amsl
        self.say = say
        self.reached = reached
        self.set_domain = set_domain
        self.rtl = rtl
        self.active = False
        self.finished = False
        self.failed_reason = ""
        self.current = 0
        self.run = _Run()
        self.speed: dict[Domain, float | None] = {d: None for d in Domain}
        self._jumps: dict[int, int] = {}

    # ------------------------------------------------------------------ control
    def start(self) -> None:
        items = self.items()
        if not items:
            self.say(mavlink.MAV_SEVERITY_WARNING, "Mission start refused: no mission")
            return
        if self.current >= len(items) or self.finished:
            self.current = 0
            self._jumps.clear()
        self.active = True
        self.finished = False
        self.failed_reason = ""
        self._begin(self.current)

    def stop(self) -> None:
        self.active = False

    def set_current(self, seq: int) -> None:
        self.current = seq
        if self.active:
            self._begin(seq)

    def mission_state(self) -> int:
        if not self.items():
            return mavlink.MISSION_STATE_NO_MISSION
        if self.finished:
            return mavlink.MISSION_STATE_COMPLETE
        if self.active:
            return mavlink.MISSION_STATE_ACTIVE
        return mavlink.MISSION_STATE_PAUSED if self.current > 0 else (
            mavlink.MISSION_STATE_NOT_STARTED)

    # ------------------------------------------------------------------ geometry
    def target_ned(self, item) -> tuple[float, float, float]:
        """North, east, down of an item's position in the world's local frame."""
        lat, lon = item.x / 1e7, item.y / 1e7
        alt = self.home_alt + item.z if item.frame in RELATIVE_FRAMES else item.z
        return self.v.world.from_geodetic(lat, lon, alt)

    def _has_position(self, item) -> bool:
        return item.frame in GLOBAL_FRAMES and (item.x != 0 or item.y != 0)

    # ------------------------------------------------------------------ items
    def _begin(self, seq: int) -> None:
        items = self.items()
        if seq >= len(items):
            self._finish()
            return
        self.current = seq
        self.run = _Run(seq=seq, t_start=self.v.t)
        item = items[seq]
        v, est = self.v, self.v.est
        d = v.domain
        cmd = item.command
        if cmd not in SUPPORTED:
            self.say(mavlink.MAV_SEVERITY_WARNING, f"Mission item {seq}: command {cmd} "
                     "not supported, skipped")
            self._advance()
            return
        if cmd == CHANGE_SPEED:
            if item.param2 > 0:
                self.speed[d] = item.param2
            self._advance()
        elif cmd == JUMP:
            target, repeat = int(item.param1), int(item.param2)
            done = self._jumps.get(seq, 0)
            if repeat < 0 or done < repeat:
                self._jumps[seq] = done + 1
                self.reached(seq)
                self._begin(target)
            else:
                self._advance()
        elif cmd == CMD_SET_DOMAIN:
            code = int(item.param1)  # NaN raises: the item fails with that reason
            target = Domain.from_code(code) if code in _DOMAIN_CODES else None
            if target is None:
                self._fail(seq, f"unknown domain {item.param1:g}")
                return
            outcome = self.set_domain(target)
            if getattr(outcome, "result", 0) != mavlink.MAV_RESULT_ACCEPTED:
                self._fail(seq, f"domain switch refused: {getattr(outcome, 'reason', '')}")
                return
            self.run.phase = "transition"
        elif cmd == TAKEOFF:
            if d != Domain.AIR:
                self._fail(seq, f"take-off needs the air domain, vehicle is {d.name.lower()}")
                return
            alt = item.z if item.z > 0 else v.params["MIS_TAKEOFF_ALT"]
            if v.air.landed:
                v.air.takeoff(est, alt)
            self.run.phase = "takeoff"
        elif cmd == LAND:
            if d != Domain.AIR:
                self._fail(seq, f"landing needs the air domain, vehicle is {d.name.lower()}")
                return
            if self._has_position(item) and not v.air.landed:
                n, e, _ = self.target_ned(item)
                v.air.goto(est, n, e, est.down, self._speed(Domain.AIR))
                self.run.phase = "approach"
            else:
                v.air.land(est)
                self.run.phase = "land"
        elif cmd == LOITER_TIME:
            self._hold_here()
            self.run.hold_until = v.t + max(item.param1, 0.0)
            self.run.phase = "hold"
        elif cmd == RTL:
            self.rtl()
            self.active = False
            self.reached(seq)
            self.finished = True
        elif cmd == WAYPOINT:
            self._begin_waypoint(item)

    def _begin_waypoint(self, item) -> None:
        v, est = self.v, self.v.est
        d = v.domain
        if not self._has_position(item):
            self._advance()
            return
        n, e, down = self.target_ned(item)
        if d == Domain.AIR:
            if v.air.landed:
                self._fail(item.seq, "waypoint in air while landed: take off first")
                return
            v.air.goto(est, n, e, down, self._speed(d))
        elif d == Domain.LAND:
            v.land.drive_to(est, n, e, self._speed(d), start=(est.north, est.east))
        elif d == Domain.SURFACE:
            v.surface.sail_to(n, e, self._speed(d))
        else:
            depth = -item.z if item.z < 0 else max(est.depth, 0.0)
            v.underwater.swim_to(n, e, depth)
        self.run.phase = "goto"

    def _speed(self, d: Domain) -> float:
        if self.speed[d]:
            return float(self.speed[d])
        p = self.v.params
        return {Domain.AIR: p["MPC_XY_CRUISE"], Domain.LAND: p["GND_SPEED_TRIM"],
                Domain.SURFACE: p["SRF_SPEED_TRIM"], Domain.UNDERWATER: 0.0}[d]

    def _hold_here(self) -> None:
        v, est = self.v, self.v.est
        if v.domain == Domain.AIR and not v.air.landed:
            v.air.hold(est)
        elif v.domain == Domain.LAND:
            v.land.hold()
        elif v.domain == Domain.SURFACE:
            v.surface.hold()
        else:
            v.underwater.set_attitude(0.0, 0.0)

    # ------------------------------------------------------------------ progress
    def update(self) -> None:
        if not self.active:
            return
        items = self.items()
        if self.current >= len(items):
            self._finish()
            return
        item = items[self.current]
        v, est = self.v, self.v.est
        r = self.run
        done = False
        if r.phase == "transition":
            done = not v.transitioning and v.domain == Domain.from_code(int(item.param1))
            if done:
                self._hold_here()
        elif r.phase == "takeoff":
            done = v.air.sub == "position"
        elif r.phase == "approach":
            if v.air.arrived(est, v.params["NAV_ACC_RAD"]):
                v.air.land(est)
                r.phase = "land"
        elif r.phase == "land":
            done = v.air.landed
        elif r.phase == "hold":
            done = r.hold_until is not None and v.t >= r.hold_until
        elif r.phase == "goto":
            done = self._goto_done(item)
            if done and item.param1 > 0 and r.hold_until is None:
                self._hold_here()
                r.hold_until = v.t + item.param1
                r.phase = "hold"
                done = False
        if done:
            self._advance()

    def _goto_done(self, item) -> bool:
        v, est = self.v, self.v.est
        d = v.domain
        radius = item.param2 if item.param2 > 0 else None
        if d == Domain.AIR:
            return v.air.arrived(est, radius or v.params["NAV_ACC_RAD"])
        if d == Domain.LAND:
            return v.land.distance_to_target(est) < (radius or v.params["GND_ACC_RAD"])
        if d == Domain.SURFACE:
            return v.surface.distance_to_target(est) < (radius or 1.5)
        target = v.underwater.swim_target
        if target is None:
            return True
        near = math.hypot(est.north - target[0], est.east - target[1]) < (radius or 1.5)
        return near and abs(est.depth - v.underwater.depth_target) < 0.3

    def _advance(self) -> None:
        self.reached(self.current)
        self._begin(self.current + 1)

    def _finish(self) -> None:
        self.active = False
        self.finished = True
        self._hold_here()
        self.say(mavlink.MAV_SEVERITY_INFO, "Mission finished")

    def _fail(self, seq: int, reason: str) -> None:
        self.active = False
        self.failed_reason = f"mission item {seq}: {reason}"
        self._hold_here()
        self.say(mavlink.MAV_SEVERITY_CRITICAL, f"Mission stopped: {self.failed_reason}")
