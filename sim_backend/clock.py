"""Pacing a simulated vehicle against the host clock: lockstep, real time, or N times real time.

The vehicle always advances in its own fixed 20 ms periods on the simulated clock; pacing only
decides how many periods are due now and how long to wait when none is. So the speed-up
factor can never change a result. `Pacer` is the one pacer: `sim serve`, the in-process
`sim://` link and `run_paced` all use it.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from sim_backend.vehicle import SLOW_NS, SimVehicle

MAX_BURST = 25  # periods run back to back at most before I/O is served again


class Pacer:
    """How many slow periods are due at `speedup` times the host clock (None: lockstep, one
    period each time it is asked). When the host falls more than `max_burst` periods behind,
    the pacer runs one burst and then slips (re-anchors when next asked, after the burst)
    instead of spiralling into ever longer bursts."""

    def __init__(self, speedup: float | None, start_ns: int,
                 clock: Callable[[], float] = time.monotonic, max_burst: int = MAX_BURST,
                 period_ns: int = SLOW_NS) -> None:
        if speedup is not None and not speedup > 0:
            raise ValueError(f"speed-up must be positive, got {speedup}")
        self.speedup = speedup
        self.max_burst = max_burst
        self.period_ns = period_ns
        self._clock = clock
        self._wall0 = clock()
        self._sim0 = start_ns
        self._slipped = False

    def due(self, sim_ns: int) -> int:
        """Periods to run now, 0 to max_burst, given the simulated clock `sim_ns`."""
        if self.speedup is None:
            return 1
        now = self._clock()
        if self._slipped:  # after the burst: its own wall time is not owed either
            self._wall0, self._sim0, self._slipped = now, sim_ns, False
        target_ns = self._sim0 + int((now - self._wall0) * self.speedup * 1e9)
        due = (target_ns - sim_ns) // self.period_ns
        if due > self.max_burst:  # the host cannot keep up: slip
            self._slipped = True
            return self.max_burst
        return max(0, int(due))

    def idle_s(self) -> float:
        """How long to wait when no period is due: one period of host time (a shorter wait
        only spins the loop; the next due() catches up whatever the wait overshot)."""
        return 0.0 if self.speedup is None else self.period_ns * 1e-9 / self.speedup


def run_paced(vehicle: SimVehicle, seconds: float, speedup: float | None = 1.0,
              clock: Callable[[], float] = time.monotonic,
              sleep: Callable[[float], None] = time.sleep) -> None:
    """Step `vehicle` for `seconds` of simulated time at the speed-up."""
    pacer = Pacer(speedup, vehicle.t_ns, clock)
    end = vehicle.t_ns + int(round(seconds * 1e9))
    while vehicle.t_ns < end:
        due = min(pacer.due(vehicle.t_ns), (end - vehicle.t_ns) // SLOW_NS)
        if due <= 0:
            sleep(pacer.idle_s())
            continue
        for _ in range(due):
            vehicle.step()
