"""The all-in-one propulsion unit: thrust curves, the motor and gearbox model, and power.

Section 2.2 of the paper: Q = [(V - w/K_vg)/R - I0] / K_vg with K_vg = K_v / G_r, gearbox loss
as an increase of the no-load current I0' = I0 + I (1 - eta_G). Power is computed from the
shaft torque and speed through this model, never from a constant per domain.
"""

from __future__ import annotations

import math

from sim_backend._jit import njit
from sim_backend.physics.layout import (
    F_ESC,
    F_ETA_G,
    F_GR,
    F_I0,
    F_KQA,
    F_KQM,
    F_KTA_A,
    F_KTA_B,
    F_KTA_C,
    F_KTM_A,
    F_KTM_B,
    F_KV,
    F_RM,
)

RPM_TO_RAD_S = 2.0 * math.pi / 60.0


@njit
def air_thrust(af, rpm):
    """Air propeller thrust in N; the one-way bearing only drives it for rpm > 0."""
    if rpm <= 0.0:
        return 0.0
    t = af[F_KTA_A] * rpm * rpm + af[F_KTA_B] * rpm + af[F_KTA_C]
    return t if t > 0.0 else 0.0


@njit
def water_thrust(af, rpm):
    """Wheel-propeller thrust in water, N, signed: the wheel-propeller is bidirectional."""
    w = abs(rpm)
    t = af[F_KTM_A] * w * w + af[F_KTM_B] * w
    if t < 0.0:
        t = 0.0
    return t if rpm >= 0.0 else -t


@njit
def air_rpm_for_thrust(af, thrust):
    """Inverse of air_thrust on its rising branch."""
    if thrust <= 0.0:
        return 0.0
    a, b, c = af[F_KTA_A], af[F_KTA_B], af[F_KTA_C] - thrust
    return (-b + math.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)


@njit
def water_rpm_for_thrust(af, thrust):
    a, b = af[F_KTM_A], af[F_KTM_B]
    t = abs(thrust)
    w = (-b + math.sqrt(b * b + 4.0 * a * t)) / (2.0 * a)
    return w if thrust >= 0.0 else -w


@njit
def motor_electrical(af, torque_out, rpm_out, geared):
    """Electrical power (W) and current (A) at the ESC input for a shaft torque and speed.

    torque_out and rpm_out are at the output (propeller, or wheel after the gearbox).
    """
    if torque_out == 0.0 and rpm_out == 0.0:
        return 0.0, 0.0
    kt = 1.0 / (af[F_KV] * RPM_TO_RAD_S)  # N m / A
    gr = af[F_GR] if geared else 1.0
    q_motor = abs(torque_out) / gr
    w_motor = abs(rpm_out) * gr * RPM_TO_RAD_S
    current = q_motor / kt + af[F_I0]
    if geared:
        current = current / af[F_ETA_G]
    volts = w_motor * kt + current * af[F_RM]
    power = volts * current / af[F_ESC]
    return power, current


@njit
def max_rpm_at_voltage(af, volts, geared):
    """Full-throttle output rpm where motor torque meets the propeller load (bisection)."""
    kt = 1.0 / (af[F_KV] * RPM_TO_RAD_S)
    gr = af[F_GR] if geared else 1.0
    lo, hi = 0.0, af[F_KV] * volts / gr
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        w_motor = mid * gr * RPM_TO_RAD_S
        current = (volts - w_motor * kt) / af[F_RM]
        eta = af[F_ETA_G] if geared else 1.0
        q_avail = ((current * eta) - af[F_I0]) * kt * gr
        if geared:
            q_load = af[F_KQM] * abs(water_thrust(af, mid))
        else:
            q_load = af[F_KQA] * air_thrust(af, mid)
        if q_avail > q_load:
            lo = mid
        else:
            hi = mid
    return lo


@njit
def unit_efficiency(af, torque_out, rpm_out, volts, geared):
    """Shaft power over electrical power, Q w / (V I), at a given supply voltage."""
    kt = 1.0 / (af[F_KV] * RPM_TO_RAD_S)
    gr = af[F_GR] if geared else 1.0
    current = abs(torque_out) / gr / kt + af[F_I0]
    if geared:
        current = current / af[F_ETA_G]
    return abs(torque_out) * abs(rpm_out) * RPM_TO_RAD_S / (volts * current)
