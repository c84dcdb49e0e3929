"""Section 6.2.3: underwater roll steps to 35 deg, then yaw at 45 deg/s, holding depth."""

from __future__ import annotations

import math

import numpy as np

from sim_backend.scenarios.base import COMMON, C, Recorder, Result, Setting
from sim_backend.scenarios.metrics import mean_abs, rmse
from sim_backend.scenarios.underwater_common import dive
from sim_backend.world import World

SETTINGS = {**COMMON,
            "roll_deg": Setting(35.0, 5.0, 60.0, "roll step amplitude"),
            "yaw_rate_dps": Setting(45.0, 5.0, 120.0, "commanded yaw rate"),
            "depth": Setting(1.2, 0.5, 4.0, "depth held during the test"),
            "step_s": Setting(4.0, 1.0, 20.0, "duration of each roll step")}
PAPER = {"roll_max_deg": 35, "roll_mean_err_deg": 3.33, "roll_rmse_deg": 6.56,
         "yaw_rate_max_dps": 45, "rpm_steady": 350, "rpm_peak": 590, "avg_power_w": 128}


def run(s: dict[str, float], world: World | None = None) -> Result:
    v = dive(s, s["depth"], world=world)
    rec = Recorder(v)
    uw = v.underwater
    amp = math.radians(s["roll_deg"])
    t_steady0 = v.t
    v.run(4.0)
    t_steady1 = v.t
    t_roll0 = v.t
    for target in (amp, 0.0, -amp, 0.0, amp, 0.0):
        uw.set_attitude(target, 0.0)
        v.run(s["step_s"])
    t_roll1 = v.t
    uw.set_attitude(0.0, 0.0, yaw_rate=math.radians(s["yaw_rate_dps"]))
    v.run(10.0)
    t_yaw1 = v.t
    uw.set_attitude(0.0, 0.0)
    v.run(3.0)
    a = rec.array()
    t = a[:, C["t"]]
    roll_sel = (t >= t_roll0) & (t < t_roll1)
    e = np.degrees(a[roll_sel, C["roll"]] - a[roll_sel, C["roll_sp"]])
    yaw_sel = (t >= t_roll1) & (t < t_yaw1)
    rpm = np.abs(a[:, C["rpm0"]:C["rpm3"] + 1])
    steady = (t >= t_steady0) & (t < t_steady1)
    metrics = {"roll_max_deg": float(np.degrees(np.max(np.abs(a[roll_sel, C["roll"]])))),
               "roll_mean_err_deg": mean_abs(e), "roll_rmse_deg": rmse(e),
               "yaw_rate_max_dps": float(np.degrees(np.max(np.abs(a[yaw_sel, C["r"]])))),
               "rpm_steady": float(np.median(rpm[steady])),
               "rpm_peak": float(rpm[roll_sel | yaw_sel].max()),
               "avg_power_w": float(np.mean(a[:, C["power"]]))}
    return Result("underwater-attitude", metrics, PAPER, s)
