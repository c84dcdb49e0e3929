"""The section-6 experiments against the paper's figures (docs/fidelity.md gives the table)."""

from __future__ import annotations

import pytest

from sim_backend.scenarios import SCENARIOS, SettingError, UnknownScenario, run_scenario


def within(value: float, paper: float, rel: float) -> bool:
    return abs(value - paper) <= rel * abs(paper)


def factor(value: float, paper: float, k: float = 2.0) -> bool:
    return paper / k <= value <= paper * k


@pytest.fixture(scope="module")
def results():
    cache = {}

    def get(name: str, **settings):
        key = (name, tuple(sorted(settings.items())))
        if key not in cache:
            cache[key] = run_scenario(name, settings)
        return cache[key]

    return get


def test_land_cruise_speed_and_power(results):
    m = results("land-cruise").metrics
    assert within(m["speed_mps"], 1.0, 0.25)
    assert within(m["avg_power_w"], 27.36, 0.25)
    assert m["yaw_rmse_deg"] < 5.0


def test_land_cruise_faster_costs_more_power(results):
    slow = results("land-cruise").metrics
    fast = results("land-cruise", speed_mps=2.0).metrics
    assert fast["speed_mps"] > 1.6
    assert fast["avg_power_w"] > slow["avg_power_w"]


def test_air_square(results):
    m = results("air-square").metrics
    assert factor(m["traj_mean_err_m"], 0.31) and factor(m["traj_rmse_m"], 0.35)
    assert within(m["max_speed_mps"], 4.86, 0.25)
    assert within(m["avg_power_w"], 942, 0.25)


def test_air_square_variants_are_physical(results):
    base = results("air-square").metrics
    big = results("air-square", side_m=30.0).metrics
    slow = results("air-square", speed_mps=2.0).metrics
    assert big["square_s"] > base["square_s"]
    assert slow["max_speed_mps"] < 2.6
    assert slow["square_s"] > base["square_s"]


def test_depth_hold_keeps_the_bound(results):
    m = results("depth-hold").metrics
    assert m["depth_max_dev_m"] <= 0.30
    assert factor(m["depth_mean_err_m"], 0.07) and factor(m["depth_rmse_m"], 0.11)


def test_underwater_attitude(results):
    m = results("underwater-attitude").metrics
    assert within(m["roll_max_deg"], 35, 0.25)
    assert within(m["yaw_rate_max_dps"], 45, 0.25)
    assert within(m["avg_power_w"], 128, 0.25)
    assert m["rpm_peak"] > m["rpm_steady"]


def test_transitions_take_their_sequence_time(results):
    la = results("land-air").metrics
    wa = results("water-air").metrics
    assert within(la["transition_s"], 6.0, 0.25)
    assert within(wa["transition_s"], 6.5, 0.25)
    assert within(wa["stable_flight_power_w"], 860, 0.25)
    assert within(la["max_flight_power_w"], 1010, 0.25)


def test_field_mission_visits_all_domains(results):
    m = results("field-mission").metrics
    assert m["success"] is True
    assert m["domains_visited"] == 4
    assert m["transitions"] >= 6
    assert m["final_distance_home_m"] < 3.0
    assert 0 < m["energy_wh"] < 5.3 * 14.8


def test_thrust_curves():
    m = run_scenario("thrust-curves").metrics
    assert m["water_thrust_max_err_pct"] < 10.0
    assert within(m["air_hover_rpm"], 7700, 0.05)
    assert within(m["water_max_thrust_n"], 36.5, 0.25)
    assert within(m["air_max_thrust_n"], 18.2, 0.25)


def test_same_seed_same_result_bit_for_bit():
    a = run_scenario("land-cruise", {"seed": 5}).metrics
    b = run_scenario("land-cruise", {"seed": 5}).metrics
    c = run_scenario("land-cruise", {"seed": 6}).metrics
    assert a == b
    assert a != c


def test_bad_settings_are_refused():
    with pytest.raises(UnknownScenario):
        run_scenario("nope")
    with pytest.raises(SettingError, match="unknown setting"):
        run_scenario("air-square", {"colour": 1})
    with pytest.raises(SettingError, match="out of range"):
        run_scenario("air-square", {"altitude_m": 1000})
    with pytest.raises(SettingError, match="not a number"):
        run_scenario("air-square", {"altitude_m": "high"})


def test_every_scenario_is_registered():
    assert set(SCENARIOS) == {"land-cruise", "air-square", "depth-hold", "underwater-attitude",
                              "water-air", "land-air", "field-mission", "thrust-curves"}
