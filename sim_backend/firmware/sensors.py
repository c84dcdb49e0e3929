"""Sensors, each drawing from one seeded generator: IMU gyro noise and bias, GPS (no fix when
the antenna is under water), MS5837 pressure depth, barometric altitude."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

GYRO_NOISE_RAD_S = 0.003  # white noise per 1 kHz sample (ICM-42688 class)
GYRO_BIAS_RAD_S = 0.002
GPS_SIGMA_M = 0.25  # horizontal error of the Gauss-Markov model (CUAV Neo 3X class)
GPS_TAU_S = 30.0
GPS_VEL_SIGMA = 0.05
EKF_VEL_SIGMA = 0.01  # velocity after IMU fusion, what the controllers see
DEPTH_SIGMA_M = 0.004  # MS5837-30BA at 0.2 mbar resolution plus noise
BARO_SIGMA_M = 0.1
GPS_ANTENNA_UP_M = 0.1


@dataclass(frozen=True)
class GpsReading:
    fix: int  # 0 no fix, 3 3D fix
    satellites: int
    north: float
    east: float
    down: float
    vn: float
    ve: float
    vd: float


class Sensors:
    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.gyro_bias = self.rng.normal(0.0, GYRO_BIAS_RAD_S, 3)
        self.gps_err = self.rng.normal(0.0, GPS_SIGMA_M, 3) * np.array([1.0, 1.0, 1.5])
        self.sats = 14

    def gyro_noise(self, ticks: int) -> np.ndarray:
        return self.rng.normal(0.0, GYRO_NOISE_RAD_S, (ticks, 3)) + self.gyro_bias

    def gps(self, north: float, east: float, down: float, vel: tuple[float, float, float],
            water_d: float, dt: float) -> GpsReading:
        a = math.exp(-dt / GPS_TAU_S)
        self.gps_err = a * self.gps_err + math.sqrt(1 - a * a) * self.rng.normal(
            0.0, GPS_SIGMA_M, 3) * np.array([1.0, 1.0, 1.5])
        if down - GPS_ANTENNA_UP_M > water_d:
            return GpsReading(0, 0, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan)
        e = self.gps_err
        v = self.rng.normal(0.0, GPS_VEL_SIGMA, 3)
        return GpsReading(3, self.sats, north + e[0], east + e[1], down + e[2],
                          vel[0] + v[0], vel[1] + v[1], vel[2] + v[2])

    def depth(self, down: float, water_d: float) -> float:
        """Pressure depth of the sensor (at the centre of gravity), 0 out of the water."""
        d = down - water_d if math.isfinite(water_d) else 0.0
        return max(d, 0.0) + float(self.rng.normal(0.0, DEPTH_SIGMA_M))

    def baro_alt(self, down: float) -> float:
        return -down + float(self.rng.normal(0.0, BARO_SIGMA_M))
