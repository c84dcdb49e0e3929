"""Section 6.2.2: the 16 x 16 m waypoint square at 10 m, cruise limited to 5 m/s."""

from __future__ import annotations

import numpy as np

from groundstation.dialect import Domain
from sim_backend.scenarios.base import COMMON, C, Recorder, Result, Setting, make_vehicle, run_until
from sim_backend.scenarios.metrics import distance_to_polyline, mean_abs, rmse
from sim_backend.world import World

SETTINGS = {**COMMON,
            "side_m": Setting(16.0, 4.0, 60.0, "side of the square"),
            "altitude_m": Setting(10.0, 2.0, 50.0, "flight altitude above home"),
            "speed_mps": Setting(5.0, 1.0, 10.0, "cruise speed (MPC_XY_CRUISE)")}
PAPER = {"traj_mean_err_m": 0.31, "traj_rmse_m": 0.35, "max_speed_mps": 4.86, "avg_power_w": 942}


def fly_to(v, n: float, e: float, down: float, speed: float, timeout: float = 120.0) -> None:
    v.air.goto(v.est, n, e, down, speed)
    run_until(v, lambda veh: veh.air.arrived(veh.est, veh.params["NAV_ACC_RAD"]), timeout,
              f"fly to ({n:.0f}, {e:.0f})")


def run(s: dict[str, float], world: World | None = None) -> Result:
    start = (0.0, -8.0)
    v = make_vehicle(s, world=world, domain=Domain.AIR, start_ne=start)
    v.params.set("MPC_XY_CRUISE", s["speed_mps"])
    v.params.set("MPC_XY_VEL_MAX", max(s["speed_mps"], v.params["MPC_XY_VEL_MAX"]))
    v.air.ctrl.g = type(v.air.ctrl.g).from_params(v.params)
    rec = Recorder(v)
    v.arm()
    ground = v.est.down
    down = ground - s["altitude_m"]
    v.air.takeoff(v.est, s["altitude_m"])
    run_until(v, lambda veh: veh.air.sub == "position", 60.0, "take-off")
    v.run(2.0)
    side = s["side_m"]
    corners = [start, (start[0] + side, start[1]), (start[0] + side, start[1] - side),
               (start[0], start[1] - side), start]
    t0 = v.t
    for n, e in corners[1:]:
        fly_to(v, n, e, down, s["speed_mps"])
    t1 = v.t
    a = rec.array()
    sel = (a[:, C["t"]] >= t0) & (a[:, C["t"]] <= t1)
    pts = a[sel][:, [C["est_n"], C["est_e"]]]
    d = distance_to_polyline(pts, np.asarray(corners))
    speed = np.hypot(a[sel, C["vn"]], a[sel, C["ve"]])
    metrics = {"traj_mean_err_m": mean_abs(d), "traj_rmse_m": rmse(d),
               "max_speed_mps": float(speed.max()),
               "avg_power_w": float(np.mean(a[sel, C["power"]])),
               "square_s": t1 - t0}
    return Result("air-square", metrics, PAPER, s)
