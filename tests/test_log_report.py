"""`log report` on the log of `sim scenario --log`: the scenario's own metrics again, from the
log, within 1 %; the telemetry sections agree with simulator truth; reports of logs without
truth; a scenario without a vehicle refuses --log."""

from __future__ import annotations

from pathlib import Path

import pytest
from log_helpers import last_json, mcap_messages, record_sim, run_cli

from groundstation.dialect import CMD_SET_DOMAIN
from groundstation.plugins.sim import SimLink, make_firmware
from groundstation.telemetry.recorder import McapRecorder

SCENARIOS = {
    "land-cruise": ["length_m=8", "width_m=4"],
    "air-square": ["side_m=4"],
    "depth-hold": ["hold_s=10"],
    "land-air": ["drive_on_m=5"],
}


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    """name -> (what `sim scenario --log --json` printed, `log report --json`, its Markdown,
    the log); each scenario runs once for the module."""
    cache: dict[str, tuple[dict, dict, str, Path]] = {}

    def get(name: str) -> tuple[dict, dict, str, Path]:
        if name not in cache:
            d = tmp_path_factory.mktemp(name)
            sets = [a for kv in SCENARIOS[name] for a in ("--set", kv)]
            code, out, err = run_cli("sim", "scenario", name, *sets, "--log", d / "run.mcap",
                                     "--json")
            assert code == 0, err
            scenario = last_json(out)
            code, out, err = run_cli("log", "report", d / "run.mcap", "--json", "--md",
                                     d / "r.md")
            assert code == 0, err
            cache[name] = (scenario, last_json(out), (d / "r.md").read_text(), d / "run.mcap")
        return cache[name]

    return get


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_report_reproduces_the_scenario_metrics(logged, name: str) -> None:
    scenario, report, md, _ = logged(name)
    sc = report["scenario"]
    assert sc["name"] == name and "error" not in sc
    assert set(sc["metrics"]) == set(scenario["metrics"])
    for key, value in scenario["metrics"].items():
        got = sc["metrics"][key]["from_log"]
        assert got == pytest.approx(value, rel=0.01, abs=1e-9), key
    assert sc["within_1pct"] and sc["max_diff_pct"] <= 1.0
    assert f"## Scenario {name}" in md and "within 1 %" in md


def test_telemetry_and_truth_sections_agree(logged) -> None:
    _, report, _, _ = logged("air-square")
    tele, truth = report["telemetry"], report["truth"]
    assert set(tele["domains"]) == set(truth["domains"]) == {"AIR"}
    air_t, air_s = tele["domains"]["AIR"], truth["domains"]["AIR"]
    assert air_t["time_s"] == pytest.approx(air_s["time_s"], rel=0.05)
    assert air_t["distance_m"] == pytest.approx(air_s["distance_m"], rel=0.15)
    assert air_t["energy_wh"] == pytest.approx(air_s["energy_wh"], rel=0.1)
    assert tele["tracking"]["AIR"]["rmse_m"] == pytest.approx(
        truth["tracking"]["AIR"]["rmse_m"], abs=0.3)
    assert tele["tracking"]["AIR"]["samples"] > 20
    assert tele["attitude"]["reference"] == "simulator setpoints"
    assert tele["attitude"]["AIR"]["roll_rmse_deg"] > 0


def test_transitions_from_the_mode_timeline(logged) -> None:
    scenario, report, _, _ = logged("land-air")
    truth = report["truth"]["transitions"]
    assert [(t["from"], t["to"]) for t in truth] == [("LAND", "AIR"), ("AIR", "LAND")]
    up = truth[0]
    assert up["liftoff_s"] == pytest.approx(scenario["metrics"]["transition_s"], rel=0.01)
    tele = report["telemetry"]["transitions"]
    assert [(t["from"], t["to"]) for t in tele] == [("LAND", "AIR"), ("AIR", "LAND")]
    # HEARTBEAT is 1 Hz: the telemetry sees the transition flag within a second of the truth
    for a, b in zip(tele, truth, strict=True):
        assert a["start_s"] == pytest.approx(b["start_s"], abs=1.05)
        assert a["end_s"] == pytest.approx(b["end_s"], abs=1.05)


def test_report_of_a_plain_recording(tmp_path) -> None:
    log = record_sim(tmp_path / "plain.mcap", 20.0)
    code, out, _ = run_cli("log", "report", log, "--json")
    assert code == 0
    report = last_json(out)
    assert "truth" not in report and "scenario" not in report
    assert set(report["telemetry"]["domains"]) == {"LAND"}
    assert report["telemetry"]["power"]["avg_power_w"] > 0
    assert report["duration_s"] == pytest.approx(20.0, abs=0.2)
    code, out, _ = run_cli("log", "report", log)
    assert code == 0 and out.startswith("# Run report: plain.mcap")


def test_scenario_without_vehicle_refuses_log(tmp_path) -> None:
    code, _, err = run_cli("sim", "scenario", "thrust-curves", "--log", tmp_path / "x.mcap")
    assert code == 2
    assert err.count("\n") == 1 and "nothing to --log" in err


def test_logging_does_not_change_the_run(logged) -> None:
    sets = [a for kv in SCENARIOS["land-cruise"] for a in ("--set", kv)]
    code, out, _ = run_cli("sim", "scenario", "land-cruise", *sets, "--json")
    assert code == 0
    assert logged("land-cruise")[0]["metrics"] == last_json(out)["metrics"]


def test_scenario_log_has_the_live_channels_and_truth(logged, tmp_path) -> None:
    live = record_sim(tmp_path / "live.mcap", 5.0)
    live_topics = {topic for topic, _, _ in mcap_messages(live)}
    log = logged("land-cruise")[3]
    messages = mcap_messages(log)
    assert {topic for topic, _, _ in messages} == live_topics | {"/sim/truth"}
    truth = [obj for topic, _, obj in messages if topic == "/sim/truth"]
    assert {"north", "east", "down", "roll", "yaw_sp", "power_w", "domain"} <= truth[0].keys()
    attitude = [obj for topic, _, obj in messages if topic == "/mavlink/1/1/ATTITUDE"]
    # the simulated clock stamps both: time_boot_ms and the truth samples' link time
    assert attitude[0]["_time_ns"] == attitude[0]["time_boot_ms"] * 1_000_000
    assert truth[1]["_time_ns"] - truth[0]["_time_ns"] == 20_000_000


def test_transition_commanded_over_mavlink(tmp_path) -> None:
    """A recording of a live-style session: WUKONG_CMD_SET_DOMAIN sent over the link; the
    report takes the command time from the vehicle's first COMMAND_ACK, and the end from the
    HEARTBEAT transition bit."""
    link = SimLink(make_firmware("sim://?seed=2"), speedup=None)
    log = tmp_path / "cmd.mcap"
    recorder = McapRecorder.open(log, flush_interval_s=None, fsync=False)
    link.bus.subscribe(recorder.record)
    acks: list[int] = []
    link.bus.subscribe(lambda m: acks.append(m.time_ns), ["COMMAND_ACK"])
    link.step(160)  # 3.2 s: the command does not fall on a HEARTBEAT second
    link.send(link.mav.command_long_encode(1, 1, CMD_SET_DOMAIN, 0, 0, 0, 0, 0, 0, 0, 0))
    link.step(600)
    recorder.close()
    code, out, _ = run_cli("log", "report", log, "--json")
    assert code == 0
    report = last_json(out)
    (tr,) = report["telemetry"]["transitions"]
    assert (tr["from"], tr["to"]) == ("LAND", "AIR")
    first_ack_s = (acks[0] - 20_000_000) / 1e9  # seconds from the first message (t = 20 ms)
    assert tr["commanded_s"] == pytest.approx(first_ack_s, abs=1e-6)
    assert tr["commanded_s"] < tr["start_s"] < tr["end_s"]
    assert tr["duration_s"] == pytest.approx(tr["end_s"] - first_ack_s)
    assert 3.0 < tr["duration_s"] < 10.0
