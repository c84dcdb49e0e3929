"""Bounded history for the map track and the time plots.

Everything is a deque with a maxlen, so an hour of telemetry holds no more than ten minutes
would: the track keeps a point per `min_step_m` of travel, the series one sample per
`period_s` of wall time.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

SERIES = ("alt", "power", "roll", "pitch", "yaw")


@dataclass(frozen=True)
class Series:
    t: tuple[float, ...]
    values: dict[str, tuple[float, ...]]


class History:
    def __init__(self, track_len: int = 2000, series_len: int = 600, min_step_m: float = 0.5,
                 period_s: float = 0.2) -> None:
        self.track: deque[tuple[float, float]] = deque(maxlen=track_len)
        self.t: deque[float] = deque(maxlen=series_len)
        self.values = {name: deque(maxlen=series_len) for name in SERIES}
        self.min_step_m = min_step_m
        self.period_s = period_s
        self._last_t = -math.inf

    def add_position(self, east: float, north: float) -> None:
        if not (math.isfinite(east) and math.isfinite(north)):
            return
        if self.track:
            e0, n0 = self.track[-1]
            if math.hypot(east - e0, north - n0) < self.min_step_m:
                return
        self.track.append((east, north))

    def add_sample(self, t: float, **values: float) -> bool:
        """One sample per period; returns whether it was kept."""
        if t - self._last_t < self.period_s:
            return False
        self._last_t = t
        self.t.append(t)
        for name in SERIES:
            self.values[name].append(float(values.get(name, math.nan)))
        return True

    def series(self) -> Series:
        return Series(tuple(self.t), {k: tuple(v) for k, v in self.values.items()})

    def track_points(self) -> tuple[tuple[float, float], ...]:
        return tuple(self.track)
