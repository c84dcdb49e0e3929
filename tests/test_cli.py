"""The command line as a user runs it: real subprocesses, JSON on the last line, clean errors."""

from __future__ import annotations

import json
import subprocess
import sys

CMD = [sys.executable, "-m", "groundstation.cli"]


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*CMD, *args], capture_output=True, text=True, timeout=300)


def test_scenario_json_last_line():
    p = run("sim", "scenario", "thrust-curves", "--json")
    assert p.returncode == 0, p.stderr
    doc = json.loads(p.stdout.strip().splitlines()[-1])
    assert doc["scenario"] == "thrust-curves"
    assert set(doc) == {"scenario", "metrics", "paper", "settings"}
    assert {"water_thrust_max_err_pct", "water_max_thrust_n", "air_max_thrust_n",
            "air_hover_rpm"} <= set(doc["metrics"])


def test_set_changes_the_experiment():
    p = run("sim", "scenario", "thrust-curves", "--set", "mass_kg=5.0", "--json")
    doc = json.loads(p.stdout.strip().splitlines()[-1])
    assert doc["settings"]["mass_kg"] == 5.0
    assert doc["metrics"]["air_hover_rpm"] > 7700


def test_errors_are_one_line_and_nonzero():
    for args in (["sim", "scenario", "nope"],
                 ["sim", "scenario", "air-square", "--set", "bogus=1"],
                 ["sim", "scenario", "air-square", "--set", "altitude_m=999"],
                 ["sim", "scenario", "air-square", "--set", "novalue"]):
        p = run(*args)
        assert p.returncode != 0
        lines = p.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("wukong-gcs: error:"), p.stderr


def test_world_file_changes_the_run(tmp_path):
    from sim_backend.world import lake, world_to_geojson

    doc = world_to_geojson(lake())
    doc["world"]["land_height_m"] = 2.0  # land stands higher: the robot starts higher
    path = tmp_path / "high.geojson"
    path.write_text(json.dumps(doc))
    p = run("sim", "scenario", "land-cruise", "--world", str(path), "--json")
    assert p.returncode == 0, p.stderr
    q = run("sim", "scenario", "land-cruise", "--world", str(tmp_path / "missing.geojson"))
    assert q.returncode == 2 and "missing.geojson" in q.stderr
