"""The 1 kHz loop: attitude angle loop, rate PID, allocation and the physics step, compiled.

The 50 Hz side (vehicle.py) hands over a setpoint and gains; this runs n ticks without coming
back to Python, which is what makes a real-time factor above 100 possible.
"""

from __future__ import annotations

import numpy as np

from sim_backend._jit import njit
from sim_backend.control.allocation import allocate
from sim_backend.control.attitude import attitude_rate_setpoint
from sim_backend.control.rate import feed_saturation, rate_pid
from sim_backend.physics.layout import A_RPM0, A_TILT0, QW, WX
from sim_backend.physics.propulsion import air_rpm_for_thrust, water_rpm_for_thrust
from sim_backend.physics.step import step

# Gains layout.
G_KP, G_KI, G_KD = 0, 3, 6
G_INT_LIM = 9
G_ANG = 10
G_RATE_MAX = 13
G_TILT_MAX, G_T_MIN, G_T_MAX, G_UNDERWATER = 16, 17, 18, 19
N_GAINS = 20
# Setpoint layout.
S_Q = 0
S_YAW_RATE = 4
S_COLLECTIVE = 5  # N: up in air, down (body +z) under water
S_ENABLE = 6  # 1: attitude and rate loops drive the motors; 0: actuators as given
N_SP = 7


@njit
def run_block(x, act, ctrl, sp, gains, mixer, af, env, gyro_noise, n, dt):
    """Advance n ticks of dt. act and ctrl are updated in place; returns the new state."""
    rate_sp = np.zeros(3)
    torque = np.zeros(3)
    thrust = np.zeros(4)
    tilt = np.zeros(4)
    achieved = np.zeros(4)
    rate = np.zeros(3)
    underwater = gains[G_UNDERWATER] > 0.5
    mix = mixer[1] if underwater else mixer[0]
    for k in range(n):
        if sp[S_ENABLE] > 0.5:
            for i in range(3):
                rate[i] = x[WX + i] + gyro_noise[k, i]
            attitude_rate_setpoint(x[QW:QW + 4], sp[S_Q:S_Q + 4], gains[G_ANG:G_ANG + 3],
                                   gains[G_RATE_MAX:G_RATE_MAX + 3], sp[S_YAW_RATE], rate_sp)
            rate_pid(ctrl, rate, rate_sp, gains[G_KP:G_KP + 3], gains[G_KI:G_KI + 3],
                     gains[G_KD:G_KD + 3], gains[G_INT_LIM], dt, torque)
            allocate(af, mix, underwater, sp[S_COLLECTIVE], torque[0], torque[1], torque[2],
                     gains[G_T_MIN], gains[G_T_MAX], gains[G_TILT_MAX], thrust, tilt, achieved)
            feed_saturation(ctrl, torque, achieved[1:])
            for i in range(4):
                if underwater:
                    act[A_RPM0 + i] = water_rpm_for_thrust(af, thrust[i])
                else:
                    act[A_RPM0 + i] = air_rpm_for_thrust(af, thrust[i])
                act[A_TILT0 + i] = tilt[i]
        x = step(x, act, af, env, dt)
    return x
