"""Shared start of the underwater experiments: afloat in the lake's deep part, then dive."""

from __future__ import annotations

from groundstation.dialect import Domain
from sim_backend.scenarios.base import make_vehicle, run_until

DEEP_SPOT = (0.0, 70.0)  # north, east: the 5 m deep part of the lake


def dive(s, depth: float, settle_s: float = 3.0, world=None):
    v = make_vehicle(s, world=world, domain=Domain.UNDERWATER, start_ne=DEEP_SPOT, start_down=0.07)
    v.arm()
    v.underwater.start(v.est)
    v.underwater.set_depth(depth)
    run_until(v, lambda veh: abs(veh.est.depth - depth) < 0.05, 60.0, f"dive to {depth} m")
    v.run(settle_s)
    return v
