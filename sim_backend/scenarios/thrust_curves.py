"""The propulsion unit's model against the paper's tank and bench tables."""

from __future__ import annotations

from sim_backend.params import DEFAULT_AIRFRAME, WATER_THRUST_TABLE_N, WATER_THRUST_TABLE_RPM
from sim_backend.physics.pack import pack_airframe
from sim_backend.physics.propulsion import (
    air_rpm_for_thrust,
    air_thrust,
    max_rpm_at_voltage,
    water_thrust,
)
from sim_backend.scenarios.base import Result, Setting
from sim_backend.world import World

SETTINGS = {"voltage": Setting(16.8, 12.0, 16.8, "battery voltage for the maximum thrusts"),
            "mass_kg": Setting(4.4, 2.0, 8.0, "vehicle mass for the hover rpm")}
PAPER = {"water_thrust_max_err_pct": 15.64, "water_max_thrust_n": 36.5, "air_max_thrust_n": 18.2,
         "air_hover_rpm": 7700}


def run(s: dict[str, float], world: World | None = None) -> Result:
    af_obj = DEFAULT_AIRFRAME
    af = pack_airframe(af_obj)
    errs = [abs(water_thrust(af, w) - t) / t * 100.0
            for w, t in zip(WATER_THRUST_TABLE_RPM, WATER_THRUST_TABLE_N, strict=True)]
    w_water = min(max_rpm_at_voltage(af, s["voltage"], True), af_obj.water_max_rpm)
    w_air = max_rpm_at_voltage(af, s["voltage"], False)
    metrics = {"water_thrust_max_err_pct": max(errs),
               "water_max_thrust_n": water_thrust(af, w_water),
               "air_max_thrust_n": air_thrust(af, w_air),
               "air_hover_rpm": air_rpm_for_thrust(af, s["mass_kg"] * af_obj.gravity / 4.0),
               "air_max_rpm": w_air, "water_max_rpm": w_water}
    return Result("thrust-curves", metrics, PAPER, s)
