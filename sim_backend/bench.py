"""Real-time factor of the whole simulated vehicle (physics, every controller, sensors and the
sequencer at their rates) in each domain, on one core."""

from __future__ import annotations

import math
import time

from sim_backend.firmware.sequencer import Domain
from sim_backend.vehicle import SimVehicle


def _vehicle(domain: Domain) -> SimVehicle:
    if domain == Domain.AIR:
        v = SimVehicle(domain=Domain.AIR, start_ne=(0.0, -8.0))
        v.arm()
        v.air.takeoff(v.est, 10.0)
    elif domain == Domain.LAND:
        v = SimVehicle()
        v.arm()
        v.land.drive_to(v.est, 30.0, -5.0, 1.0)
    elif domain == Domain.UNDERWATER:
        v = SimVehicle(domain=Domain.UNDERWATER, start_ne=(0.0, 70.0), start_down=0.07)
        v.arm()
        v.underwater.start(v.est)
        v.underwater.set_attitude(0.0, 0.0, yaw_rate=math.radians(20.0))
        v.underwater.set_depth(1.2)
    else:
        v = SimVehicle(domain=Domain.SURFACE, start_ne=(0.0, 60.0), start_down=0.02)
        v.arm()
        v.surface.sail_to(20.0, 80.0, 1.0)
    return v


def real_time_factor(domain: Domain, seconds: float, repeats: int = 3) -> float:
    """Median over repeats of simulated seconds per wall-clock second."""
    warm = _vehicle(domain)
    warm.run(0.5)  # compile and warm caches outside the timing
    rates = []
    for _ in range(repeats):
        v = _vehicle(domain)
        start = time.perf_counter()
        v.run(seconds)
        rates.append(seconds / (time.perf_counter() - start))
    rates.sort()
    return rates[len(rates) // 2]


def run_bench(seconds: float = 20.0) -> dict:
    rtf = {d.name.lower(): round(real_time_factor(d, seconds), 1) for d in Domain}
    return {"rtf": rtf, "min_rtf": min(rtf.values())}
