"""Small metrics on numpy series (no I/O): errors, RMSE, distance to a path, edges."""

from __future__ import annotations

import math

import numpy as np


def wrap(a: np.ndarray) -> np.ndarray:
    """Angles into [-pi, pi)."""
    return (a + np.pi) % (2.0 * np.pi) - np.pi


def mean_abs(e: np.ndarray) -> float:
    return float(np.mean(np.abs(e))) if len(e) else math.nan


def rmse(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(e)))) if len(e) else math.nan


def max_abs(e: np.ndarray) -> float:
    return float(np.max(np.abs(e))) if len(e) else math.nan


def distance_to_polyline(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Shortest distance of each point (N x 2) to a polyline (M x 2, M >= 1)."""
    if len(path) == 1:
        return np.linalg.norm(points - path[0], axis=1)
    best = np.full(len(points), np.inf)
    for a, b in zip(path[:-1], path[1:], strict=True):
        ab = b - a
        t = np.clip(((points - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(points - (a + t[:, None] * ab), axis=1))
    return best


def first_time(t: np.ndarray, mask: np.ndarray) -> float:
    idx = np.flatnonzero(mask)
    return float(t[idx[0]]) if len(idx) else math.nan


def edges(flag: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices where a boolean series rises (first True) and falls (first False after)."""
    f = np.asarray(flag, bool).astype(np.int8)
    d = np.diff(f)
    return np.flatnonzero(d == 1) + 1, np.flatnonzero(d == -1) + 1


def integrate(t: np.ndarray, y: np.ndarray, max_gap_s: float = 5.0) -> np.ndarray:
    """Per-interval left-rectangle integral y*dt (len(t) - 1), gaps above max_gap_s as 0."""
    if len(t) < 2:
        return np.zeros(0)
    dt = np.diff(t)
    dt = np.where(dt > max_gap_s, 0.0, dt)
    return np.nan_to_num(y[:-1]) * dt


def pct_diff(a: float, b: float) -> float:
    """|a - b| relative to |b| in percent (0 when both are 0, nan when either is)."""
    if not (math.isfinite(a) and math.isfinite(b)):
        return math.nan
    if b == 0:
        return 0.0 if a == 0 else math.inf
    return abs(a - b) / abs(b) * 100.0
