"""Scalar PID for the 50 Hz loops (velocity, depth, speed) with clamping anti-windup."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class PID:
    kp: float
    ki: float
    kd: float
    out_min: float = float("-inf")
    out_max: float = float("inf")
    int_lim: float = float("inf")
    integral: float = 0.0
    _prev_meas: float | None = None

    def reset(self, integral: float = 0.0) -> None:
        self.integral = integral
        self._prev_meas = None

    def update(self, setpoint: float, measured: float, dt: float, ff: float = 0.0,
               d_meas: float | None = None) -> float:
        """Output = ff + P e + I + D; the integrator holds while the output is saturated in the
        direction the error pushes (anti-windup). d_meas, if given, is the measured rate."""
        err = setpoint - measured
        if d_meas is None:
            d_meas = 0.0 if self._prev_meas is None else (measured - self._prev_meas) / dt
        self._prev_meas = measured
        unsat = ff + self.kp * err + self.integral - self.kd * d_meas
        pushing_high = unsat >= self.out_max and err > 0.0
        pushing_low = unsat <= self.out_min and err < 0.0
        if not (pushing_high or pushing_low):
            self.integral = min(max(self.integral + self.ki * err * dt, -self.int_lim),
                                self.int_lim)
        out = ff + self.kp * err + self.integral - self.kd * d_meas
        return min(max(out, self.out_min), self.out_max)
