"""Depth hold (50 Hz): PID on the Butterworth-filtered pressure depth -> body-z force."""

from __future__ import annotations

from sim_backend.control.butterworth import Butterworth2
from sim_backend.control.pid import PID


class DepthControl:
    def __init__(self, kp: float, ki: float, kd: float, cutoff_hz: float, rate_hz: float,
                 force_limit: float) -> None:
        self.filter = Butterworth2(cutoff_hz, rate_hz)
        self.pid = PID(kp, ki, kd, -force_limit, force_limit, int_lim=force_limit)
        self._prev: float | None = None
        self.filtered = 0.0

    def update(self, depth_measured: float, depth_sp: float, dt: float) -> float:
        """Downward force (N, body z) that holds depth_sp; depth positive down."""
        self.filtered = self.filter.update(depth_measured)
        rate = 0.0 if self._prev is None else (self.filtered - self._prev) / dt
        self._prev = self.filtered
        return self.pid.update(depth_sp, self.filtered, dt, d_meas=rate)
