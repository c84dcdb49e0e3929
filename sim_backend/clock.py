"""Pacing a simulated vehicle against the host clock: lockstep, real time, or N times real time.

The vehicle always advances in its own fixed 20 ms periods on the simulated clock; pacing only
decides how long to wait between periods. So the speed-up factor can never change a result.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from sim_backend.vehicle import SLOW_NS, SimVehicle


class Pacer:
    def __init__(self, vehicle: SimVehicle, speedup: float | None = 1.0,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        if speedup is not None and speedup <= 0:
            raise ValueError(f"speed-up must be positive, got {speedup}")
        self.vehicle = vehicle
        self.speedup = speedup  # None: lockstep, as fast as the host can
        self._clock = clock
        self._sleep = sleep
        self._wall0 = clock()
        self._sim0 = vehicle.t_ns

    def due_steps(self) -> int:
        """How many slow periods are due now to keep pace."""
        if self.speedup is None:
            return 1
        wall = (self._clock() - self._wall0) * self.speedup
        target_ns = self._sim0 + int(wall * 1e9)
        return max(0, (target_ns - self.vehicle.t_ns) // SLOW_NS)

    def run(self, seconds: float) -> None:
        end = self.vehicle.t_ns + int(round(seconds * 1e9))
        while self.vehicle.t_ns < end:
            due = self.due_steps()
            if due == 0:
                self._sleep(SLOW_NS * 1e-9 / (self.speedup or 1.0) / 2)
                continue
            for _ in range(min(due, (end - self.vehicle.t_ns) // SLOW_NS)):
                self.vehicle.step()
