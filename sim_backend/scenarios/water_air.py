"""Section 6.1.1: surface run, dive to 1.2 m, hover, then water-to-air transition to flight."""

from __future__ import annotations

import numpy as np

from groundstation.dialect import Domain
from sim_backend.scenarios import steps
from sim_backend.scenarios.base import COMMON, C, Recorder, Result, Setting, make_vehicle
from sim_backend.scenarios.metrics import first_time, rmse
from sim_backend.world import World

SETTINGS = {**COMMON,
            "depth": Setting(1.2, 0.5, 4.0, "hover depth before the transition"),
            "altitude_m": Setting(10.0, 1.0, 20.0, "flight altitude above the water"),
            "surface_speed_mps": Setting(1.5, 0.3, 3.0, "speed of the surface run")}
PAPER = {"transition_s": 6.5, "stable_flight_s": 9.3, "roll_rmse_deg": 1.54,
         "pitch_rmse_deg": 1.86, "max_surface_power_w": 220, "stable_flight_power_w": 860}


def stable_since(a: np.ndarray, t_from: float, target_down: float, hold_s: float = 1.0) -> float:
    """Start of the first window of hold_s in which altitude, climb rate and tilt are settled."""
    t = a[:, C["t"]]
    ok = ((t >= t_from) & (np.abs(a[:, C["d"]] - target_down) < 0.3)
          & (np.abs(a[:, C["vd"]]) < 0.3) & (np.abs(np.degrees(a[:, C["roll"]])) < 3.0)
          & (np.abs(np.degrees(a[:, C["pitch"]])) < 3.0))
    n = int(round(hold_s * 50))
    run = 0
    for i, good in enumerate(ok):
        run = run + 1 if good else 0
        if run >= n:
            return float(t[i - n + 1])
    return float("nan")


def run(s: dict[str, float], world: World | None = None) -> Result:
    v = make_vehicle(s, world=world, domain=Domain.SURFACE, start_ne=(0.0, 60.0), start_down=0.02)
    rec = Recorder(v)
    v.arm()
    v.run(3.0)
    t_s0 = v.t
    steps.sail_to(v, 0.0, 75.0, s["surface_speed_mps"])
    t_s1 = v.t
    steps.switch(v, Domain.UNDERWATER)
    steps.set_depth(v, s["depth"])
    v.run(5.0)
    t0 = steps.switch(v, Domain.AIR)
    down = -s["altitude_m"]
    v.air.takeoff(v.est, 0.0)
    v.air.target = (v.est.north, v.est.east, down)
    v.run(25.0)
    a = rec.array()
    t = a[:, C["t"]]
    t_lift = first_time(t, (t > t0) & (a[:, C["hag"]] > v.params["TRN_LIFTOFF_H"]))
    t_stable = stable_since(a, t_lift, down)
    fly = (t >= t_lift) & (t <= t_stable + 3.0) & (a[:, C["attitude_on"]] > 0)
    surface = (t >= t_s0) & (t <= t_s1)
    after = (t >= t_stable) & (t <= t_stable + 5.0)
    metrics = {"transition_s": t_lift - t0, "stable_flight_s": t_stable - t_lift,
               "roll_rmse_deg": rmse(np.degrees(a[fly, C["roll"]] - a[fly, C["roll_sp"]])),
               "pitch_rmse_deg": rmse(np.degrees(a[fly, C["pitch"]] - a[fly, C["pitch_sp"]])),
               "max_surface_power_w": float(a[surface, C["power"]].max()),
               "stable_flight_power_w": float(np.mean(a[after, C["power"]]))}
    return Result("water-air", metrics, PAPER, s)
