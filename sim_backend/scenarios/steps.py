"""Blocking building blocks of the experiments: switch domain, take off, fly, land, drive, swim.

Each runs the simulated vehicle until the step is done and raises RuntimeError with what and
when if it is refused or does not finish.
"""

from __future__ import annotations

import math

from groundstation.dialect import Domain
from sim_backend.scenarios.base import run_until
from sim_backend.vehicle import SimVehicle


def switch(v: SimVehicle, target: Domain, timeout: float = 30.0) -> float:
    """Run a domain transition to completion; returns the time it was commanded."""
    t0 = v.t
    reason = v.set_domain(target)
    if reason is not None:
        raise RuntimeError(f"switch to {target.name} refused at t={v.t:.1f} s: {reason}")
    run_until(v, lambda veh: not veh.transitioning, timeout, f"transition to {target.name}")
    return t0


def take_off(v: SimVehicle, down: float, timeout: float = 60.0) -> None:
    v.air.takeoff(v.est, v.est.down - down)
    run_until(v, lambda veh: veh.air.sub == "position", timeout, "take-off")


def fly_to(v: SimVehicle, n: float, e: float, down: float, speed: float = 5.0,
           timeout: float = 120.0) -> None:
    v.air.goto(v.est, n, e, down, speed)
    run_until(v, lambda veh: veh.air.arrived(veh.est, veh.params["NAV_ACC_RAD"]), timeout,
              f"fly to ({n:.0f}, {e:.0f})")


def land(v: SimVehicle, timeout: float = 60.0) -> None:
    v.air.land(v.est)
    run_until(v, lambda veh: veh.air.landed, timeout, "landing")


def drive_to(v: SimVehicle, n: float, e: float, speed: float = 1.0, timeout: float = 300.0
             ) -> None:
    v.land.drive_to(v.est, n, e, speed, start=(v.est.north, v.est.east))
    run_until(v, lambda veh: veh.land.distance_to_target(veh.est) < veh.params["GND_ACC_RAD"],
              timeout, f"drive to ({n:.0f}, {e:.0f})")
    v.land.hold()
    v.run(1.5)


def swim_to(v: SimVehicle, n: float, e: float, depth: float, timeout: float = 300.0) -> None:
    v.underwater.swim_to(n, e, depth)
    run_until(v, lambda veh: math.hypot(veh.est.north - n, veh.est.east - e) < 1.5, timeout,
              f"swim to ({n:.0f}, {e:.0f})")
    v.underwater.set_attitude(0.0, 0.0)


def set_depth(v: SimVehicle, depth: float, timeout: float = 60.0) -> None:
    v.underwater.set_depth(depth)
    run_until(v, lambda veh: abs(veh.est.depth - depth) < 0.08, timeout, f"depth {depth} m")


def sail_to(v: SimVehicle, n: float, e: float, speed: float, timeout: float = 300.0) -> None:
    v.surface.sail_to(n, e, speed)
    run_until(v, lambda veh: veh.surface.distance_to_target(veh.est) < 1.5, timeout,
              f"sail to ({n:.0f}, {e:.0f})")
    v.surface.hold()
