"""Transition sequencer (section 5.2): a state machine per domain pair over preset joint angles.

Each servo move follows the paper's sinusoid s_i = -d cos(i pi / (N - 1)), i = 0..N-1, one step
every T_d = D_s / N, so a move lasts D_s. Motors are stopped before the one-way bearings change
side and the ESCs reverse. Air to land tilts the small arms first, so the wheels can slide, and
only then lifts the body on the large arms; land to air undoes it in the opposite order. The
duration of a transition is whatever its steps take: it is not a parameter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from groundstation.dialect import Domain


@dataclass(frozen=True)
class Pose:
    arm: tuple[float, float, float, float]  # large-arm fold, rad
    tilt: tuple[float, float, float, float]  # small-arm tilt, rad


_R = math.radians
POSES: dict[Domain, Pose] = {
    Domain.AIR: Pose((0.0,) * 4, (0.0,) * 4),
    Domain.LAND: Pose((_R(75),) * 4, (0.0,) * 4),
    Domain.UNDERWATER: Pose((_R(30),) * 4, (0.0,) * 4),
    Domain.SURFACE: Pose((_R(30),) * 4, (0.0, _R(45), 0.0, _R(45))),
}
# Small-arm angle that lines the wheels up with the direction they slide in as the body rises.
WHEEL_ALIGN_TILT = _R(30)


def servo_trajectory(start: float, end: float, steps: int, duration: float
                     ) -> list[tuple[float, float]]:
    """(time offset, angle) per step: the paper's s = -d cos(i pi / (N - 1)) mapped onto
    start..end, held T_d = D_s / N each."""
    if steps < 2:
        raise ValueError("a servo trajectory needs at least 2 steps")
    t_d = duration / steps
    out = []
    for i in range(steps):
        s = -math.cos(i * math.pi / (steps - 1))  # d = +1 along start -> end
        out.append((i * t_d, start + (end - start) * (s + 1.0) / 2.0))
    return out


@dataclass(frozen=True)
class Step:
    kind: str  # "stop", "tilt", "arm", "engage"
    target: tuple[float, float, float, float] = (0.0,) * 4
    duration: float = 0.0


def plan(source: Domain, target: Domain, tilt_s: float, arm_s: float) -> list[Step]:
    """The steps from one domain's pose to another's."""
    pose = POSES[target]
    steps = [Step("stop")]
    if target == Domain.LAND or source == Domain.LAND:
        steps += [Step("tilt", (WHEEL_ALIGN_TILT,) * 4, tilt_s), Step("arm", pose.arm, arm_s),
                  Step("tilt", pose.tilt, tilt_s)]
    else:
        steps += [Step("arm", pose.arm, arm_s), Step("tilt", pose.tilt, tilt_s)]
    steps.append(Step("engage"))
    return steps


class TransitionSequencer:
    """Runs one transition at a time on the simulated clock (call update at the slow rate)."""

    def __init__(self, servo_steps: int, tilt_s: float, arm_s: float, reverse_s: float) -> None:
        self.servo_steps = servo_steps
        self.tilt_s = tilt_s
        self.arm_s = arm_s
        self.reverse_s = reverse_s
        self.active = False
        self.source = Domain.LAND
        self.target = Domain.LAND
        self._steps: list[Step] = []
        self._index = 0
        self._t_step = 0.0
        self._traj: list[list[tuple[float, float]]] = []
        self._stopped_for = 0.0
        self.elapsed = 0.0
        self.total_estimate = 0.0

    def start(self, source: Domain, target: Domain, arm: list[float], tilt: list[float]) -> None:
        self.active = True
        self.source, self.target = source, target
        self._steps = plan(source, target, self.tilt_s, self.arm_s)
        self._index = -1
        self.elapsed = 0.0
        self.total_estimate = sum(s.duration for s in self._steps) + self.reverse_s + 0.5
        self._arm = list(arm)
        self._tilt = list(tilt)
        self._next()

    def _next(self) -> None:
        self._index += 1
        self._t_step = 0.0
        self._stopped_for = 0.0
        if self._index >= len(self._steps):
            self.active = False
            return
        step = self._steps[self._index]
        if step.kind in ("tilt", "arm"):
            now = self._tilt if step.kind == "tilt" else self._arm
            self._traj = [servo_trajectory(now[i], step.target[i], self.servo_steps,
                                           step.duration) for i in range(4)]

    @property
    def progress(self) -> float:
        if not self.active:
            return 1.0
        return min(self.elapsed / max(self.total_estimate, 1e-6), 0.99)

    @property
    def step_kind(self) -> str:
        return self._steps[self._index].kind if self.active else "done"

    def update(self, dt: float, max_abs_rpm: float) -> tuple[list[float], list[float], bool]:
        """Advance; returns (arm targets, tilt targets, engage_now)."""
        engage = False
        if not self.active:
            return self._arm, self._tilt, engage
        self.elapsed += dt
        step = self._steps[self._index]
        self._t_step += dt
        if step.kind == "stop":
            # The one-way bearings may only change side from standstill, then the ESC reverses.
            if max_abs_rpm < 20.0:
                self._stopped_for += dt
            if self._stopped_for >= self.reverse_s:
                self._next()
        elif step.kind in ("tilt", "arm"):
            joint = self._tilt if step.kind == "tilt" else self._arm
            for i, traj in enumerate(self._traj):
                k = min(int(self._t_step / (step.duration / self.servo_steps)), len(traj) - 1)
                joint[i] = traj[k][1]
            if self._t_step >= step.duration:
                for i in range(4):
                    joint[i] = step.target[i]
                self._next()
        elif step.kind == "engage":
            engage = True
            self._next()
        return self._arm, self._tilt, engage
