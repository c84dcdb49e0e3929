"""Controllers checked against their definitions: allocation against the physics' own wrench,
the Butterworth filter against scipy, anti-windup of the PID and the rate loop, L1 guidance."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.signal

from sim_backend.control.allocation import allocate, effectiveness, mixers
from sim_backend.control.butterworth import Butterworth2, butter2_lowpass
from sim_backend.control.l1 import L1Guidance, ackermann_steering
from sim_backend.control.pid import PID
from sim_backend.control.rate import RateControl
from sim_backend.params import DEFAULT_AIRFRAME
from sim_backend.physics import layout as L
from sim_backend.physics.pack import pack_airframe
from sim_backend.physics.propulsion import air_thrust, water_thrust
from sim_backend.physics.step import SPIN, propulsion_wrench

AF = DEFAULT_AIRFRAME
PAF = pack_airframe(AF)
MIX = mixers(PAF)
T_AIR_MAX = air_thrust(PAF, 9000.0)
T_WATER_MAX = water_thrust(PAF, 710.0)


# --- 7. allocation ----------------------------------------------------------------------------


def do_allocate(underwater, c, tx, ty, tz, tilt_max, t_min=None, t_max=None):
    if t_min is None:
        t_min, t_max = (-T_WATER_MAX, T_WATER_MAX) if underwater else (0.0, T_AIR_MAX)
    thrust, tilt, achieved = np.zeros(4), np.zeros(4), np.zeros(4)
    allocate(PAF, MIX[1 if underwater else 0], underwater, c, tx, ty, tz, t_min, t_max, tilt_max,
             thrust, tilt, achieved)
    return thrust, tilt, achieved, t_min, t_max


def test_mixers_invert_effectiveness():
    for k, uw in enumerate((False, True)):
        assert np.allclose(MIX[k] @ effectiveness(PAF, uw), np.eye(4), atol=1e-12)


@pytest.mark.parametrize("underwater", [False, True])
@pytest.mark.parametrize("tilt_max", [math.radians(30.0), 0.01])
def test_allocation_round_trip_through_physics(underwater, tilt_max):
    """Random moderate demands: achieved == demanded, and the physics' wrench of the returned
    thrusts and tilts reproduces them. tilt_max = 0.01 rad forces most of the yaw onto the
    propeller reaction torques SPIN * K_Q * T."""
    rng = np.random.default_rng(7)
    config = L.UNDERWATER if underwater else L.AIR
    kq = AF.k_qm if underwater else AF.k_qa
    yaw_max = 1.0 if tilt_max > 0.1 else 0.3
    for _ in range(50):
        tx, ty = rng.uniform(-1.0, 1.0, 2)
        tz = rng.uniform(-yaw_max, yaw_max)
        thrust, tilt, ach, t_min, t_max = do_allocate(underwater, 40.0, tx, ty, tz, tilt_max)
        assert np.all(thrust >= t_min) and np.all(thrust <= t_max)
        assert np.allclose(ach, (40.0, tx, ty, tz), atol=1e-9, rtol=0)
        assert np.all(np.abs(tilt) <= tilt_max + 1e-12)
        fx, fy, fz, mx, my, mz = propulsion_wrench(PAF, config, thrust, tilt)
        # Collective along -z body in air (up), +z under water (down).
        assert (fz if underwater else -fz) == pytest.approx(40.0, abs=1e-9)
        assert mx == pytest.approx(tx, abs=1e-9)
        assert my == pytest.approx(ty, abs=1e-9)
        assert mz == pytest.approx(tz, abs=1e-9)
        # Yaw = tilt part (d_a sin(a) sum T, sign flipped under water) + reaction torque.
        reaction = sum(SPIN[i] * kq * thrust[i] for i in range(4))
        sign = -1.0 if underwater else 1.0
        tilt_part = sign * AF.d_a_m * math.sin(tilt[0]) * thrust.sum()
        assert mz == pytest.approx(tilt_part + reaction, abs=1e-9)
        if tilt_max < 0.1 and abs(tz) > 0.2:
            assert abs(reaction) > 0.5 * abs(tz)  # the reaction torque carries most of it


@pytest.mark.parametrize("underwater", [False, True])
def test_allocation_saturation_reports_what_physics_produces(underwater):
    thrust, tilt, ach, t_min, t_max = do_allocate(underwater, 40.0, 50.0, 0.0, 0.0, 0.5)
    assert 0.0 < ach[1] < 50.0
    assert np.all(thrust >= t_min - 1e-12) and np.all(thrust <= t_max + 1e-12)
    config = L.UNDERWATER if underwater else L.AIR
    _, _, fz, mx, my, mz = propulsion_wrench(PAF, config, thrust, tilt)
    assert ach[0] == pytest.approx(fz if underwater else -fz, abs=1e-9)
    assert (ach[1], ach[2], ach[3]) == pytest.approx((mx, my, mz), abs=1e-9)


def test_allocation_desaturation_keeps_roll_over_collective():
    # 60 N collective with 1 N m roll: the highest motor exceeds t_max, the allocator lowers the
    # collective and keeps the full roll.
    thrust, _, ach, _, t_max = do_allocate(False, 60.0, 1.0, 0.0, 0.0, 0.5)
    assert thrust.max() == pytest.approx(t_max)
    assert ach[0] < 60.0
    assert ach[1] == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("collective", [60.0, 2.0])
def test_allocation_desaturation_keeps_pitch(collective):
    # 60 N: the top side saturates; 2 N with a strong roll: the bottom (t_min = 0) saturates.
    tx = 1.0 if collective > 10 else 0.8
    thrust, _, ach, t_min, t_max = do_allocate(False, collective, tx, 0.0, 0.0, 0.5)
    assert thrust.max() <= t_max and thrust.min() >= t_min
    assert ach[2] == pytest.approx(0.0, abs=1e-9)


# --- 8. Butterworth ---------------------------------------------------------------------------


@pytest.mark.parametrize(("fc", "fs"), [(13.0, 50.0), (13.0, 1000.0), (5.0, 100.0)])
def test_butterworth_matches_scipy(fc, fs):
    b, a = butter2_lowpass(fc, fs)
    sb, sa = scipy.signal.butter(2, fc / (fs / 2.0))
    assert np.allclose(b, sb, rtol=1e-12, atol=1e-15)
    assert np.allclose(a, sa, rtol=1e-12, atol=1e-15)
    assert sum(b) / sum(a) == pytest.approx(1.0, rel=1e-12)  # DC gain
    # -3 dB at the cut-off (bilinear transform with prewarp).
    _, h = scipy.signal.freqz(b, a, worN=[fc], fs=fs)
    assert abs(h[0]) == pytest.approx(1.0 / math.sqrt(2.0), rel=1e-9)


@pytest.mark.parametrize(("fc", "fs"), [(13.0, 50.0), (5.0, 100.0)])
def test_butterworth_step_response(fc, fs):
    f = Butterworth2(fc, fs)
    f.reset(0.0)
    x = np.ones(400)
    y = np.array([f.update(v) for v in x])
    b, a = butter2_lowpass(fc, fs)
    assert np.allclose(y, scipy.signal.lfilter(b, a, x), rtol=0, atol=1e-12)
    assert y[-1] == pytest.approx(1.0, abs=1e-9)
    assert y[0] == pytest.approx(b[0])


def test_butterworth_first_sample_primes_steady_state():
    f = Butterworth2(13.0, 50.0)
    y = [f.update(3.5) for _ in range(20)]
    assert np.allclose(y, 3.5, rtol=0, atol=1e-12)


def test_butterworth_rejects_cutoff_above_nyquist():
    with pytest.raises(ValueError):
        butter2_lowpass(30.0, 50.0)


# --- 9. anti-windup ---------------------------------------------------------------------------


def test_pid_integrator_holds_while_saturated():
    dt = 0.02
    lim = PID(1.0, 2.0, 0.0, out_min=-1.0, out_max=1.0)
    free = PID(1.0, 2.0, 0.0)
    # Small error first: not saturated, both integrate alike.
    for _ in range(10):
        lim.update(0.2, 0.0, dt)
        free.update(0.2, 0.0, dt)
    assert lim.integral == pytest.approx(free.integral) == pytest.approx(10 * 2.0 * 0.2 * dt)
    held = lim.integral
    # Large error: the limited output saturates and its integrator stops.
    outs = []
    for _ in range(100):
        outs.append(lim.update(5.0, 0.0, dt))
        free.update(5.0, 0.0, dt)
    assert all(o == 1.0 for o in outs)
    assert lim.integral == held
    assert free.integral == pytest.approx(held + 100 * 2.0 * 5.0 * dt)
    # The error reverses: the held integrator lets the output leave saturation at once.
    out = lim.update(-0.5, 0.0, dt)
    assert -1.0 < out < 1.0
    assert lim.integral < held  # integrates again in the unwinding direction


def test_pid_integrator_holds_at_low_saturation_and_int_lim():
    lim = PID(1.0, 1.0, 0.0, out_min=-1.0, out_max=1.0, int_lim=0.3)
    for _ in range(50):
        assert lim.update(-4.0, 0.0, 0.1) == -1.0
    assert lim.integral == 0.0
    for _ in range(50):
        lim.update(0.5, 0.0, 0.1)
    assert lim.integral == pytest.approx(0.3)


def test_rate_control_freezes_only_saturated_axis_in_pushing_direction():
    dt = 1e-3
    rc = RateControl(kp=(1.0, 1.0, 1.0), ki=(2.0, 2.0, 2.0), kd=(0.0, 0.0, 0.0), int_lim=10.0)
    # Roll cut high, yaw cut low, pitch free.
    rc.set_saturation(demanded=(2.0, 0.5, -2.0), achieved=(1.0, 0.5, -1.0))
    for _ in range(100):
        rc.update((0.0, 0.0, 0.0), (1.0, 1.0, -1.0), dt)
    i = rc.integrator
    assert i[0] == 0.0  # roll: positive error pushes into the high saturation
    assert i[1] == pytest.approx(100 * 2.0 * 1.0 * dt)
    assert i[2] == 0.0  # yaw: negative error pushes into the low saturation
    # Errors away from the saturation integrate.
    for _ in range(100):
        rc.update((0.0, 0.0, 0.0), (-1.0, 1.0, 1.0), dt)
    i = rc.integrator
    assert i[0] == pytest.approx(-100 * 2.0 * dt)
    assert i[2] == pytest.approx(100 * 2.0 * dt)
    # Saturation cleared: all axes integrate in either direction.
    rc.set_saturation(demanded=(1.0, 1.0, 1.0), achieved=(1.0, 1.0, 1.0))
    before = rc.integrator
    rc.update((0.0, 0.0, 0.0), (1.0, 1.0, -1.0), dt)
    assert np.allclose(rc.integrator - before, (2.0 * dt, 2.0 * dt, -2.0 * dt))


def test_rate_control_output_is_pid():
    rc = RateControl(kp=(0.9, 0.9, 1.2), ki=(0.6, 0.6, 0.4), kd=(0.01, 0.01, 0.0), int_lim=0.6)
    out = rc.update((0.0, 0.0, 0.0), (0.5, -0.5, 0.2), 1e-3)
    out2 = rc.update((0.1, 0.0, 0.0), (0.5, -0.5, 0.2), 1e-3)
    i = rc.integrator
    assert out[0] == pytest.approx(0.9 * 0.5 + 0.6 * 0.5 * 1e-3)
    # D on the measurement: a rising rate of 0.1 rad/s in 1 ms subtracts kd * 100.
    assert out2[0] == pytest.approx(0.9 * 0.4 + i[0] - 0.01 * 100.0)


# --- 11. L1 guidance and Ackermann steering ---------------------------------------------------


def test_l1_on_path_no_lateral_accel_and_distance():
    g = L1Guidance(0.75, 5.0)
    for u in (1.0, 2.0):
        out = g.update((0.0, 0.0), (u, 0.0), (-10.0, 0.0), (10.0, 0.0))
        assert out.lateral_accel == pytest.approx(0.0, abs=1e-12)
        assert out.crosstrack == pytest.approx(0.0, abs=1e-12)
        assert out.l1_distance == pytest.approx(0.75 * 5.0 * u / math.pi)


def test_l1_offset_right_steers_left_with_l1_law():
    zeta, period, u, off = 0.75, 5.0, 1.0, 0.5
    g = L1Guidance(zeta, period)
    # Path heading north; the vehicle 0.5 m east of it (right) heading north.
    out = g.update((0.0, off), (u, 0.0), (-10.0, 0.0), (10.0, 0.0))
    d_l1 = zeta * period * u / math.pi
    assert out.crosstrack == pytest.approx(off)
    assert out.lateral_accel < 0.0
    eta = math.asin(-off / d_l1)
    assert out.eta == pytest.approx(eta)
    assert out.lateral_accel == pytest.approx(4 * zeta**2 * u * u / d_l1 * math.sin(eta))
    left = g.update((0.0, -off), (u, 0.0), (-10.0, 0.0), (10.0, 0.0))
    assert left.lateral_accel == pytest.approx(-out.lateral_accel)


def test_l1_heading_off_path_steers_back():
    g = L1Guidance(0.75, 5.0)
    a = math.radians(10.0)
    out = g.update((0.0, 0.0), (math.cos(a), math.sin(a)), (-10.0, 0.0), (10.0, 0.0))
    assert out.eta == pytest.approx(-a)
    assert out.lateral_accel < 0.0


def test_ackermann_steering_law_and_clip():
    lc, lim = 0.34, math.radians(30.0)
    for a, u in ((0.5, 1.0), (-0.8, 1.5), (0.1, 0.5)):
        assert ackermann_steering(a, u, lc, lim) == pytest.approx(math.atan(a * lc / (u * u)))
    assert ackermann_steering(20.0, 1.0, lc, lim) == pytest.approx(lim)
    assert ackermann_steering(-20.0, 1.0, lc, lim) == pytest.approx(-lim)
    # Very low speed: u^2 floored at 0.05 so the angle stays finite.
    assert ackermann_steering(0.01, 0.0, lc, lim) == pytest.approx(math.atan(0.01 * lc / 0.05))
    # Consistency with the land model: steering delta at speed u gives yaw rate u tan / L_c,
    # i.e. lateral acceleration u^2 tan(delta) / L_c = a.
    d = ackermann_steering(0.5, 1.0, lc, lim)
    assert 1.0 * math.tan(d) / lc * 1.0 == pytest.approx(0.5)
