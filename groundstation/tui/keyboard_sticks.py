"""Keyboard sticks: a terminal has no key-up events, so each key press moves a virtual stick
one step and the stick stays there until moved back or centred, like a throttle lever.

The service sends the sticks as MANUAL_CONTROL at SEND_HZ while they are off centre (the
firmware counts sticks older than 0.5 s as centred, so a dead GCS stops the vehicle), and a few
centred messages after they return to the centre.
"""

from __future__ import annotations

from dataclasses import dataclass

STEP = 0.25
SEND_HZ = 10.0
CENTRED_REPEATS = 5
# Modes the firmware drives from the sticks (docs/firmware-contract.md, "Manual control").
STICK_MODES = frozenset({"Land Manual", "Surface Manual", "Air Position", "Air Altitude",
                         "Underwater Depth Hold", "Underwater Stabilized"})
KEYS = {"i": (STEP, 0.0), "k": (-STEP, 0.0), "j": (0.0, -STEP), "l": (0.0, STEP)}


def _clamp(v: float) -> float:
    return round(max(-1.0, min(1.0, v)), 4)


@dataclass(frozen=True)
class KeyboardSticks:
    forward: float = 0.0  # -1 back .. 1 forward
    yaw: float = 0.0  # -1 left .. 1 right

    @property
    def centred(self) -> bool:
        return self.forward == 0.0 and self.yaw == 0.0

    def nudge(self, key: str) -> KeyboardSticks:
        """One key press: i forward, k back, j left, l right, b centre (stop)."""
        if key == "b":
            return KeyboardSticks()
        df, dy = KEYS[key]
        return KeyboardSticks(_clamp(self.forward + df), _clamp(self.yaw + dy))

    def manual_control(self) -> tuple[int, int, int, int]:
        """MANUAL_CONTROL x, y, z, r: z at its centre (500) holds altitude or depth."""
        return round(self.forward * 1000), 0, 500, round(self.yaw * 1000)

    def text(self) -> str:
        if self.centred:
            return "sticks centred"
        return f"sticks forward {self.forward:+.0%} yaw {self.yaw:+.0%}"


def applies(mode: str) -> bool:
    return mode in STICK_MODES
