"""Section 6.1.1 (Fig. E): dive to 1.2 m and hold it for 60 s while the pilot manoeuvres."""

from __future__ import annotations

import math

import numpy as np

from sim_backend.scenarios.base import COMMON, C, Recorder, Result, Setting
from sim_backend.scenarios.metrics import mean_abs, rmse
from sim_backend.scenarios.underwater_common import dive
from sim_backend.world import World

SETTINGS = {**COMMON,
            "depth": Setting(1.2, 0.3, 4.0, "hold depth, m"),
            "hold_s": Setting(60.0, 10.0, 600.0, "hold duration"),
            "current_mps": Setting(0.1, 0.0, 1.0, "mean water current toward the east"),
            "current_gust_mps": Setting(0.05, 0.0, 0.5, "current fluctuation"),
            "manoeuvre": Setting(1, 0, 1, "1: the pilot turns and pitches during the hold", True)}
PAPER = {"depth_mean_err_m": 0.07, "depth_rmse_m": 0.11, "depth_max_dev_m": 0.30}


def run(s: dict[str, float], world: World | None = None) -> Result:
    v = dive(s, s["depth"], world=world)
    rec = Recorder(v)
    t0 = v.t
    hold = s["hold_s"]
    uw = v.underwater
    # The motion-induced disturbances of the paper: yaw turns and pitch-forward bursts.
    while v.t - t0 < hold:
        phase = int((v.t - t0) // 5.0) % 4
        if s["manoeuvre"] and phase == 1:
            uw.set_attitude(0.0, 0.0, yaw_rate=math.radians(30.0))
        elif s["manoeuvre"] and phase == 3:
            uw.set_attitude(0.0, math.radians(35.0), yaw_rate=None)
        else:
            uw.set_attitude(0.0, 0.0, yaw_rate=None)
        v.run(min(1.0, hold - (v.t - t0)))
    a = rec.array()
    e = a[:, C["depth"]] - s["depth"]
    metrics = {"depth_mean_err_m": mean_abs(e), "depth_rmse_m": rmse(e),
               "depth_max_dev_m": float(np.max(np.abs(e))),
               "avg_power_w": float(np.mean(a[:, C["power"]]))}
    return Result("depth-hold", metrics, PAPER, s)
