"""Manual control (MANUAL_CONTROL) as the firmware takes it: stick axes, their age, and what
each stick-driven mode makes of them.

Axes as MAVLink sends them: x forward (-1000..1000), y right, z throttle (0..1000, 500 is the
centre, as QGroundControl sends it for position-type modes; on land and water z is unused), r yaw
(right positive). Sticks older than STICK_TIMEOUT_S count as centred, so a lost joystick stops the
vehicle (land, water) or holds it (air, underwater) instead of running on its last input.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

STICK_TIMEOUT_S = 0.5
DEADBAND = 0.05


@dataclass(frozen=True)
class Sticks:
    """Normalised axes: forward, right, up (-1..1, 0 = centre), yaw (-1..1)."""

    forward: float = 0.0
    right: float = 0.0
    up: float = 0.0
    yaw: float = 0.0

    @staticmethod
    def from_mavlink(x: int, y: int, z: int, r: int) -> Sticks:
        def axis(v: float) -> float:
            v = max(-1.0, min(1.0, v / 1000.0)) if math.isfinite(v) else 0.0
            return 0.0 if abs(v) < DEADBAND else v

        return Sticks(axis(x), axis(y), axis(2.0 * z - 1000.0), axis(r))

    @property
    def centred(self) -> bool:
        return self.forward == self.right == self.up == self.yaw == 0.0


CENTRED = Sticks()


class StickInput:
    """The latest sticks and when they came, on the firmware's clock."""

    def __init__(self) -> None:
        self.sticks = CENTRED
        self.t = -math.inf

    def update(self, sticks: Sticks, now: float) -> None:
        self.sticks, self.t = sticks, now

    def current(self, now: float) -> Sticks | None:
        """The sticks if fresh, CENTRED once stale after input, None if none ever came."""
        if self.t == -math.inf:
            return None
        return self.sticks if now - self.t <= STICK_TIMEOUT_S else CENTRED
