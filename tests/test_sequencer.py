"""Transition sequencer: the paper's sinusoid servo moves and the duration of whole transitions,
which is the sum of its steps (it is not a parameter)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.dialect import Domain
from sim_backend.firmware.sequencer import (
    POSES,
    WHEEL_ALIGN_TILT,
    TransitionSequencer,
    plan,
    servo_trajectory,
)
from sim_backend.params import DEFAULT_AIRFRAME, ParamSet

P = ParamSet()
N = int(P["TRN_SERVO_N"])
TILT_S = P["TRN_TILT_T"]
ARM_S = P["TRN_ARM_T"]
REVERSE_S = DEFAULT_AIRFRAME.motor_reverse_s
DT = 0.02


# --- servo trajectory -------------------------------------------------------------------------


@pytest.mark.parametrize(("start", "end", "steps", "duration"),
                         [(0.0, math.radians(75), 50, 1.5), (0.5, -0.2, 2, 0.8),
                          (1.0, 1.0, 7, 0.3), (-0.3, 0.9, 13, 2.0)])
def test_servo_trajectory_cosine_profile(start, end, steps, duration):
    traj = servo_trajectory(start, end, steps, duration)
    assert len(traj) == steps
    t = np.array([p[0] for p in traj])
    v = np.array([p[1] for p in traj])
    assert t[0] == 0.0
    assert np.allclose(np.diff(t), duration / steps, rtol=0, atol=1e-12)
    assert v[0] == pytest.approx(start, abs=1e-12)
    assert v[-1] == pytest.approx(end, abs=1e-12)
    i = np.arange(steps)
    expect = start + (end - start) * (1.0 - np.cos(i * math.pi / (steps - 1))) / 2.0
    assert np.allclose(v, expect, rtol=0, atol=1e-12)
    # Monotonic, and symmetric about the midpoint of the move (sinusoidal velocity profile).
    d = np.diff(v) * math.copysign(1.0, end - start) if end != start else np.diff(v)
    assert np.all(d >= -1e-15)
    assert np.allclose(v + v[::-1], start + end, atol=1e-12)


def test_servo_trajectory_needs_two_steps():
    with pytest.raises(ValueError):
        servo_trajectory(0.0, 1.0, 1, 1.0)


# --- whole transitions ------------------------------------------------------------------------


def run_transition(source, target, max_abs_rpm=0.0, limit_s=20.0):
    seq = TransitionSequencer(N, TILT_S, ARM_S, REVERSE_S)
    pose = POSES[source]
    seq.start(source, target, list(pose.arm), list(pose.tilt))
    kinds, samples, engaged = [], [], []
    t = 0.0
    while seq.active and t < limit_s:
        kind = seq.step_kind
        if not kinds or kinds[-1] != kind:
            kinds.append(kind)
        arm, tilt, engage = seq.update(DT, max_abs_rpm)
        t += DT
        samples.append((kind, list(arm), list(tilt)))
        if engage:
            engaged.append(t)
    return seq, t, kinds, samples, engaged


@pytest.mark.parametrize(("source", "target"), [
    (Domain.LAND, Domain.AIR), (Domain.AIR, Domain.LAND), (Domain.AIR, Domain.UNDERWATER),
    (Domain.UNDERWATER, Domain.SURFACE), (Domain.SURFACE, Domain.LAND)])
def test_transition_lasts_reverse_plus_steps(source, target):
    steps = plan(source, target, TILT_S, ARM_S)
    expected = REVERSE_S + sum(s.duration for s in steps)
    seq, t, kinds, _, engaged = run_transition(source, target)
    assert not seq.active
    assert abs(t - expected) <= DT + 1e-9
    assert seq.elapsed == pytest.approx(t)
    assert kinds == [s.kind for s in steps]
    assert len(engaged) == 1 and engaged[0] == pytest.approx(t)
    # Ends in the target pose.
    arm, tilt, _ = seq.update(DT, 0.0)
    assert arm == pytest.approx(list(POSES[target].arm))
    assert tilt == pytest.approx(list(POSES[target].tilt))


def test_land_to_air_duration_value():
    # stop + tilt (align the wheels) + arm (fold) + tilt (back to the air pose), from the
    # declared parameters (their defaults may be retuned, so no literal here).
    _, t, _, _, _ = run_transition(Domain.LAND, Domain.AIR)
    assert abs(t - (REVERSE_S + 2 * TILT_S + ARM_S)) <= DT + 1e-9
    # With other durations the same sequencer scales: tilt 0.5 s, arm 1.0 s, reverse 0.3 s.
    seq = TransitionSequencer(N, 0.5, 1.0, 0.3)
    pose = POSES[Domain.LAND]
    seq.start(Domain.LAND, Domain.AIR, list(pose.arm), list(pose.tilt))
    n = 0
    while seq.active:
        seq.update(DT, 0.0)
        n += 1
    assert abs(n * DT - 2.3) <= DT + 1e-9


def test_air_to_land_tilts_before_arm():
    steps = plan(Domain.AIR, Domain.LAND, TILT_S, ARM_S)
    kinds = [s.kind for s in steps]
    assert kinds.index("tilt") < kinds.index("arm")
    assert kinds[0] == "stop" and kinds[-1] == "engage"
    assert steps[kinds.index("tilt")].target == (WHEEL_ALIGN_TILT,) * 4
    _, _, run_kinds, samples, _ = run_transition(Domain.AIR, Domain.LAND)
    assert run_kinds.index("tilt") < run_kinds.index("arm")
    # While the small arms tilt, the large arms have not moved yet.
    first_tilt = [s for s in samples if s[0] == "tilt"][:40]
    assert all(arm == list(POSES[Domain.AIR].arm) for _, arm, _ in first_tilt)
    assert first_tilt[-1][2] == pytest.approx([WHEEL_ALIGN_TILT] * 4)


def test_transition_servo_positions_follow_trajectory():
    """During the fold (arm) step of AIR -> LAND the arm angle at update k is the trajectory
    point int(t / T_d), T_d = D_s / N."""
    _, _, _, samples, _ = run_transition(Domain.AIR, Domain.LAND)
    arm_samples = [s[1][0] for s in samples if s[0] == "arm"]
    assert len(arm_samples) == round(ARM_S / DT)
    traj = servo_trajectory(POSES[Domain.AIR].arm[0], POSES[Domain.LAND].arm[0], N, ARM_S)
    t_d = ARM_S / N
    for k, value in enumerate(arm_samples[:-1]):
        idx = min(int((k + 1) * DT / t_d), N - 1)
        assert value == pytest.approx(traj[idx][1], abs=1e-12)
    assert arm_samples[-1] == pytest.approx(POSES[Domain.LAND].arm[0])


def test_transition_waits_for_motors_to_stop():
    seq, t, kinds, _, engaged = run_transition(Domain.LAND, Domain.AIR, max_abs_rpm=100.0,
                                               limit_s=5.0)
    assert seq.active and seq.step_kind == "stop"
    assert kinds == ["stop"] and not engaged
    # Once the motors stop, it takes the reverse time and moves on.
    n = 0
    while seq.step_kind == "stop":
        seq.update(DT, 0.0)
        n += 1
    assert abs(n * DT - REVERSE_S) <= DT + 1e-9
