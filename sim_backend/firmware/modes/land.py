"""Land modes: hold (stopped) and mission (L1 along waypoint segments at the trim speed)."""

from __future__ import annotations

import math

from sim_backend.control.l1 import L1Guidance, ackermann_steering
from sim_backend.control.pid import PID
from sim_backend.firmware.modes import Estimate, Output


class LandModes:
    def __init__(self, params, wheel_radius: float) -> None:
        self.p = params
        self.l1 = L1Guidance(params["NAV_L1_DAMPING"], params["NAV_L1_PERIOD"])
        self.speed_pid = PID(params["GND_SPEED_P"], params["GND_SPEED_I"], 0.0, -40.0, 40.0,
                             int_lim=20.0)
        self.wheel_radius = wheel_radius
        self.sub = "hold"
        self.a = (0.0, 0.0)
        self.b = (0.0, 0.0)
        self.speed = params["GND_SPEED_TRIM"]
        self.last_l1 = None
        self._speed_sp = 0.0
        self._manual = (0.0, 0.0)

    def manual(self, speed: float, steer: float) -> None:
        """Land Manual: a speed setpoint (negative = reverse) and a steering angle."""
        if self.sub != "manual":
            self.speed_pid.reset()
            self._speed_sp = 0.0
        self.sub = "manual"
        self._manual = (speed, steer)

    def drive_to(self, est: Estimate, north: float, east: float, speed: float,
                 start: tuple[float, float] | None = None) -> None:
        self.a = start if start is not None else (
            self.b if self.sub == "mission" else (est.north, est.east))
        self.b = (north, east)
        self.speed = speed
        self.sub = "mission"

    def hold(self) -> None:
        self.sub = "hold"
        self.speed_pid.reset()
        self._speed_sp = 0.0

    def distance_to_target(self, est: Estimate) -> float:
        return math.hypot(self.b[0] - est.north, self.b[1] - est.east)

    def update(self, est: Estimate, dt: float) -> Output:
        speed = est.vn * math.cos(est.yaw) + est.ve * math.sin(est.yaw)
        if self.sub == "hold":
            return Output(attitude=False, rpm=[0.0] * 4, tilt=[0.0] * 4, yaw_sp=est.yaw,
                          course_sp=est.yaw)
        if self.sub == "manual":
            return self._manual_output(est, speed, dt)
        vel = (est.vn, est.ve)
        if math.hypot(*vel) < 0.2:
            vel = (0.2 * math.cos(est.yaw), 0.2 * math.sin(est.yaw))
        out = self.l1.update((est.north, est.east), vel, self.a, self.b)
        self.last_l1 = out
        steer = ackermann_steering(out.lateral_accel, max(speed, 0.2), self.p["GND_WHEEL_BASE"],
                                   math.radians(self.p["GND_MAX_ANG"]))
        dist = self.distance_to_target(est)
        target = min(self.speed, max(0.3, 0.8 * dist))
        # Ramp the speed setpoint at the acceleration limit (PX4 rovers do the same).
        self._speed_sp = min(target, self._speed_sp + self.p["GND_ACC_MAX"] * dt)
        speed_sp = self._speed_sp
        force = self.speed_pid.update(speed_sp, speed, dt)
        # Wheel speed command: the trim speed plus the PI's correction, front wheels forward.
        w = (speed_sp + force / self.p["GND_SPEED_P"]) / self.wheel_radius * 60.0 / (2 * math.pi)
        rpm = [max(w, 0.0), 0.0, max(w, 0.0), 0.0]
        tilt = [steer, 0.0, -steer, 0.0]
        return Output(attitude=False, rpm=rpm, tilt=tilt, yaw_sp=out.desired_course,
                      course_sp=out.desired_course)

    def _manual_output(self, est: Estimate, speed: float, dt: float) -> Output:
        target, steer = self._manual
        step = self.p["GND_ACC_MAX"] * dt
        self._speed_sp += max(-step, min(target - self._speed_sp, step))
        sp = self._speed_sp
        if target == 0.0 and sp == 0.0:  # stick centred and ramped down: coast to a stop
            self.speed_pid.reset()
            return Output(attitude=False, rpm=[0.0] * 4, tilt=[steer, 0.0, -steer, 0.0],
                          yaw_sp=est.yaw, course_sp=est.yaw)
        force = self.speed_pid.update(sp, speed, dt)
        w = (sp + force / self.p["GND_SPEED_P"]) / self.wheel_radius * 60.0 / (2 * math.pi)
        if sp >= 0.0:  # forward: the front wheels drive and steer
            rpm, tilt = [max(w, 0.0), 0.0, max(w, 0.0), 0.0], [steer, 0.0, -steer, 0.0]
        else:  # reverse: the rear wheels, steered so the stick turns the car as a driver expects
            rpm, tilt = [0.0, min(w, 0.0), 0.0, min(w, 0.0)], [0.0, steer, 0.0, -steer]
        return Output(attitude=False, rpm=rpm, tilt=tilt, yaw_sp=est.yaw, course_sp=est.yaw)
