"""Second-order Butterworth low-pass (the 13 Hz depth filter), bilinear transform with prewarp.

Coefficients equal scipy.signal.butter(2, fc / (fs / 2)); scipy is used only in the tests.
"""

from __future__ import annotations

import math


def butter2_lowpass(cutoff_hz: float, sample_hz: float) -> tuple[tuple[float, float, float],
                                                                  tuple[float, float, float]]:
    if not 0.0 < cutoff_hz < sample_hz / 2.0:
        raise ValueError(f"cut-off {cutoff_hz} Hz must lie in (0, {sample_hz / 2} Hz)")
    k = math.tan(math.pi * cutoff_hz / sample_hz)
    norm = 1.0 / (1.0 + math.sqrt(2.0) * k + k * k)
    b0 = k * k * norm
    b = (b0, 2.0 * b0, b0)
    a = (1.0, 2.0 * (k * k - 1.0) * norm, (1.0 - math.sqrt(2.0) * k + k * k) * norm)
    return b, a


class Butterworth2:
    """Direct form II transposed biquad."""

    def __init__(self, cutoff_hz: float, sample_hz: float) -> None:
        self.b, self.a = butter2_lowpass(cutoff_hz, sample_hz)
        self._z1 = 0.0
        self._z2 = 0.0
        self._primed = False

    def reset(self, value: float) -> None:
        """Start in steady state at value, so a first sample does not ring."""
        b, a = self.b, self.a
        self._z1 = value * (1.0 - b[0])
        self._z2 = value * (b[2] - a[2])
        self._primed = True

    def update(self, x: float) -> float:
        if not self._primed:
            self.reset(x)
        b, a = self.b, self.a
        y = b[0] * x + self._z1
        self._z1 = b[1] * x - a[1] * y + self._z2
        self._z2 = b[2] * x - a[2] * y
        return y
