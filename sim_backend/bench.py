"""Real-time factor of the whole simulated vehicle (physics, every controller, sensors and the
sequencer at their rates) in each domain, on one core."""

from __future__ import annotations

import math
import time

from groundstation.dialect import Domain
from sim_backend.firmware.runtime import Firmware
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


def _firmware_runner(v: SimVehicle):
    """The vehicle behind the MAVLink endpoint, every stream encoded at its default rate."""
    fw = Firmware(v)
    steps = [0]

    def run(seconds: float) -> None:
        for _ in range(int(round(seconds * 50))):
            fw.step()
            steps[0] += len(fw.take_output())

    return run


def real_time_factor(domain: Domain, seconds: float, repeats: int = 3,
                     firmware: bool = False) -> float:
    """Median over repeats of simulated seconds per wall-clock second."""
    def runner():
        v = _vehicle(domain)
        return _firmware_runner(v) if firmware else v.run

    runner()(0.5)  # compile and warm caches outside the timing
    rates = []
    for _ in range(repeats):
        run = runner()
        start = time.perf_counter()
        run(seconds)
        rates.append(seconds / (time.perf_counter() - start))
    rates.sort()
    return rates[len(rates) // 2]


def run_bench(seconds: float = 20.0, firmware: bool = True) -> dict:
    rtf = {d.name.lower(): round(real_time_factor(d, seconds), 1) for d in Domain}
    out: dict = {"rtf": rtf, "min_rtf": min(rtf.values())}
    if firmware:
        fw = {d.name.lower(): round(real_time_factor(d, seconds, firmware=True), 1)
              for d in Domain}
        out["firmware_rtf"] = fw
        out["firmware_min_rtf"] = min(fw.values())
    return out
