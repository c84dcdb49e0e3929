"""The vehicle commands of the CLI as a user runs them: subprocesses against `sim serve`."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from peers import SimServer

from groundstation.protocols.mission_raw import Item
from missions.formats import load, save
from missions.model import Plan

CMD = [sys.executable, "-m", "groundstation.cli"]


def gcs(*args: str, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*CMD, *args], capture_output=True, text=True, timeout=timeout)


def last_json(p: subprocess.CompletedProcess) -> dict:
    assert p.returncode == 0, p.stderr
    return json.loads(p.stdout.strip().splitlines()[-1])


@pytest.fixture(scope="module")
def server():
    with SimServer(speedup=5.0) as s:
        yield s


def client_url(server: SimServer) -> str:
    return f"udpout:127.0.0.1:{server.port}"


def waypoints(n: int) -> list[Item]:
    return [Item(i, 6, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, 230480000 + 10 * i, 1134010000 + 7 * i,
                 2.0 + i % 5) for i in range(n)]


@pytest.mark.timeout(180)
def test_mission_upload_then_download_equal(server, tmp_path):
    plan = tmp_path / "square.plan"
    save(Plan.from_items(waypoints(40)), plan)
    up = last_json(gcs("mission", "upload", str(plan), "--url", client_url(server), "--json"))
    assert up["ok"] and up["items"] == 40 and up["duration_s"] > 0
    out = tmp_path / "back.waypoints"
    down = last_json(gcs("mission", "download", str(out), "--url", client_url(server),
                         "--json"))
    assert down["items"] == 40
    assert load(out).mission_items() == load(plan).mission_items()


@pytest.mark.timeout(120)
def test_params_set_get_and_refusal(server):
    url = client_url(server)
    assert last_json(gcs("params", "set", "NAV_ACC_RAD", "2.5", "--url", url, "--json"))[
        "value"] == 2.5
    assert last_json(gcs("params", "get", "NAV_ACC_RAD", "--url", url, "--json"))[
        "value"] == 2.5
    bad = gcs("params", "set", "NAV_ACC_RAD", "1000", "--url", url)
    assert bad.returncode != 0 and "NAV_ACC_RAD" in bad.stderr
    assert len(bad.stderr.strip().splitlines()) == 1


@pytest.mark.timeout(120)
def test_mode_with_log_then_log_info(server, tmp_path):
    log = tmp_path / "session.mcap"
    doc = last_json(gcs("mode", "air", "--url", client_url(server), "--log", str(log),
                        "--json"))
    assert doc["domain"] == "air" and doc["kind"] == "domain"
    info = last_json(gcs("log", "info", str(log), "--json"))
    topics = {c["topic"] for c in info["channels"]}
    assert "/mavlink/1/1/HEARTBEAT" in topics and "/mavlink/raw" in topics
    assert "/gcs/actions" in topics
    assert info["messages"] > 20
    denied = gcs("mode", "underwater", "--url", client_url(server))
    assert denied.returncode != 0 and "not in water" in denied.stderr


def test_no_vehicle_is_a_clear_error():
    p = gcs("params", "list", "--url", "udpout:127.0.0.1:9", "--timeout", "1")
    assert p.returncode != 0
    assert "no vehicle heartbeat" in p.stderr and len(p.stderr.strip().splitlines()) == 1


def test_log_info_on_garbage_is_one_line(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    p = gcs("log", "info", str(bad))
    assert p.returncode != 0 and str(bad) in p.stderr and "Traceback" not in p.stderr


def test_ports_lists_as_json():
    doc = last_json(gcs("ports", "--json"))
    assert isinstance(doc["ports"], list)


@pytest.mark.timeout(120)
def test_params_save_then_load(server, tmp_path):
    url = client_url(server)
    saved = tmp_path / "vehicle.params"
    doc = last_json(gcs("params", "save", str(saved), "--url", url, "--json"))
    assert doc["count"] > 50 and "MPC_XY_CRUISE" in saved.read_text()
    text = saved.read_text().replace("\tGND_SPEED_TRIM\t1.0\t", "\tGND_SPEED_TRIM\t1.25\t")
    saved.write_text(text)
    assert last_json(gcs("params", "load", str(saved), "--url", url, "--json"))["count"] == (
        doc["count"])
    assert last_json(gcs("params", "get", "GND_SPEED_TRIM", "--url", url, "--json"))[
        "value"] == 1.25


def test_pixhawk_boards_are_recognised_by_usb_id():
    from groundstation.link.serial_ports import board_for

    assert board_for(0x26AC, 0x0011) == "PX4 / 3D Robotics"
    assert board_for(0x3162, 0x0053) == "Holybro Pixhawk"
    assert board_for(0x1209, 0x5740) == "ArduPilot ChibiOS"
    assert board_for(0x1209, 0x1234) is None
    assert board_for(None, None) is None
