"""Body-rate PID (1 kHz) with anti-windup fed by the allocator's achieved torque.

The integrator of an axis stops growing while the allocator could not deliver that axis's torque
and the error pushes further into the saturation (PX4's saturation-flag scheme).
"""

from __future__ import annotations

import numpy as np

from sim_backend._jit import njit

# Controller state layout (per axis i): integrator at I0 + i, previous rate at PREV0 + i,
# saturation sign at SAT0 + i (+1 saturated high, -1 low, 0 free).
I0, PREV0, SAT0, N_RATE_STATE = 0, 3, 6, 9


@njit
def rate_pid(state, rate, rate_sp, kp, ki, kd, int_lim, dt, out_torque):
    for i in range(3):
        err = rate_sp[i] - rate[i]
        d_rate = (rate[i] - state[PREV0 + i]) / dt
        state[PREV0 + i] = rate[i]
        sat = state[SAT0 + i]
        if not ((sat > 0.0 and err > 0.0) or (sat < 0.0 and err < 0.0)):
            v = state[I0 + i] + ki[i] * err * dt
            state[I0 + i] = int_lim if v > int_lim else (-int_lim if v < -int_lim else v)
        out_torque[i] = kp[i] * err + state[I0 + i] - kd[i] * d_rate


@njit
def feed_saturation(state, demanded, achieved):
    """Mark each axis whose torque the allocator cut, with the direction it was cut in."""
    for i in range(3):
        diff = demanded[i] - achieved[i]
        tol = 1e-6 + 1e-3 * abs(demanded[i])
        state[SAT0 + i] = 1.0 if diff > tol else (-1.0 if diff < -tol else 0.0)


class RateControl:
    """Thin object form of the rate loop, for tests and tools (the kernel calls the functions)."""

    def __init__(self, kp, ki, kd, int_lim: float) -> None:
        self.kp, self.ki, self.kd = (np.asarray(v, dtype=float) for v in (kp, ki, kd))
        self.int_lim = float(int_lim)
        self.state = np.zeros(N_RATE_STATE)

    def update(self, rate, rate_sp, dt: float) -> np.ndarray:
        out = np.zeros(3)
        rate_pid(self.state, np.asarray(rate, float), np.asarray(rate_sp, float), self.kp, self.ki,
                 self.kd, self.int_lim, dt, out)
        return out

    def set_saturation(self, demanded, achieved) -> None:
        feed_saturation(self.state, np.asarray(demanded, float), np.asarray(achieved, float))

    @property
    def integrator(self) -> np.ndarray:
        return self.state[I0:I0 + 3].copy()
