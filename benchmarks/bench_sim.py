"""Real-time factor of the full vehicle per domain, beside a bare physics-only loop (the same
step kernel at 1 kHz with fixed actuators, no controllers, sensors or world) in the same run."""

from __future__ import annotations

import json
import math
import time

import numpy as np

from sim_backend.bench import run_bench
from sim_backend.params import DEFAULT_AIRFRAME
from sim_backend.physics import layout as L
from sim_backend.physics.pack import pack_airframe
from sim_backend.physics.step import step


def physics_only_rtf(seconds: float = 20.0, repeats: int = 3) -> float:
    af = pack_airframe(DEFAULT_AIRFRAME)
    env = np.zeros(L.N_ENV)
    env[L.E_GROUND_D], env[L.E_WATER_D], env[L.E_BATT_V] = 100.0, math.inf, 15.0
    env[L.E_AIR_RPM_MAX] = 9000.0
    u = np.zeros(L.N_ACT)
    u[L.A_RPM0:L.A_RPM0 + 4] = 7600.0
    rates = []
    for _ in range(repeats + 1):
        x = np.zeros(L.N_STATE)
        x[L.QW] = 1.0
        n = int(seconds * 1000)
        start = time.perf_counter()
        for _ in range(n):
            x = step(x, u, af, env, 0.001)
        rates.append(seconds / (time.perf_counter() - start))
    rates = sorted(rates[1:])
    return rates[len(rates) // 2]


def main() -> None:
    full = run_bench()
    bare = physics_only_rtf()
    out = {**full, "physics_only_rtf": round(bare, 1),
           "ratio_min_to_physics_only": round(full["min_rtf"] / bare, 3)}
    for domain, rtf in full["rtf"].items():
        print(f"{domain:<12} rtf {rtf:8.1f}   ratio to physics-only {rtf / bare:6.3f}")
    print(f"physics-only rtf {bare:8.1f} (1 kHz step called from Python)")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
