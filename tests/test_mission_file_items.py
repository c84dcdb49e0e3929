"""Mission files at the MISSION_ITEM_INT level: QGC WPL 110 (as MAVProxy writes it) and
QGroundControl .plan, read and written with missions.formats, the lists they hold through
missions.model.Plan."""

from __future__ import annotations

import asyncio
import json
import math
from pathlib import Path

import pytest

from groundstation.plugins.sim import SimLink, make_firmware
from groundstation.protocols.mission_raw import FENCE, RALLY, Item, MissionClient
from missions.formats import MissionFileError, load, save
from missions.model import Home, Plan

LAT, LON = 47.3977419, 8.5455938

# What MAVProxy's `wp save` writes ("%f" everywhere), ArduPilot-style with HOME as item 0.
MAVPROXY_WPL = """QGC WPL 110
0\t1\t0\t16\t0.000000\t0.000000\t0.000000\t0.000000\t47.397742\t8.545594\t488.100000\t1
1\t0\t3\t22\t0.000000\t0.000000\t0.000000\t0.000000\t47.397742\t8.545594\t15.000000\t1
2\t0\t3\t16\t0.000000\t2.000000\t0.000000\tnan\t47.398100\t8.546000\t20.000000\t1
3\t0\t2\t178\t1.000000\t3.000000\t-1.000000\t0.000000\t0.000000\t0.000000\t0.000000\t1
4\t0\t3\t20\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t0.000000\t1
"""


def _wp(lat: float, lon: float, alt: float, doj: int, command: int = 16) -> dict:
    return {"AMSLAltAboveTerrain": None, "Altitude": alt, "AltitudeMode": 1,
            "autoContinue": True, "command": command, "doJumpId": doj, "frame": 3,
            "params": [0, 0, 0, None, lat, lon, alt], "type": "SimpleItem"}


def _plain(command: int, params: list, doj: int) -> dict:
    return {"autoContinue": True, "command": command, "doJumpId": doj, "frame": 2,
            "params": params, "type": "SimpleItem"}


# A plan as QGroundControl 4.x saves it for a PX4 multicopter (keys sorted, NaN as null).
QGC_PLAN = {
    "fileType": "Plan",
    "geoFence": {
        "circles": [{"circle": {"center": [47.3979, 8.5461], "radius": 30.5},
                     "inclusion": False, "version": 1}],
        "polygons": [{"inclusion": True,
                      "polygon": [[47.399, 8.544], [47.399, 8.548], [47.3965, 8.548],
                                  [47.3965, 8.544]],
                      "version": 1}],
        "version": 2,
    },
    "groundStation": "QGroundControl",
    "mission": {
        "cruiseSpeed": 15,
        "firmwareType": 12,
        "globalPlanAltitudeMode": 1,
        "hoverSpeed": 5,
        "items": [
            _wp(LAT, LON, 15, 1, command=22),
            _wp(47.3981, 8.546, 20, 2),
            _plain(178, [1, 3, -1, 0, 0, 0, 0], 3),
            _wp(47.3975, 8.5468, 20, 4),
            _plain(177, [2, 3, 0, 0, 0, 0, 0], 5),  # DO_JUMP to doJumpId 2, three times
            _plain(20, [0, 0, 0, 0, 0, 0, 0], 6),
        ],
        "plannedHomePosition": [LAT, LON, 488.1],
        "vehicleType": 2,
        "version": 2,
    },
    "rallyPoints": {"points": [[47.3981, 8.5451, 20], [47.3972, 8.5462, 25]], "version": 2},
    "version": 1,
}

SURVEY = {
    "TransectStyleComplexItem": {"CameraCalc": {"AdjustedFootprintFrontal": 25},
                                 "Items": [], "TurnAroundDistance": 10, "version": 1},
    "angle": 0, "complexItemType": "survey", "entryLocation": 0, "flyAlternateTransects": False,
    "polygon": [[47.398, 8.545], [47.398, 8.547], [47.397, 8.547]], "type": "ComplexItem",
    "version": 5,
}


def _items() -> list[Item]:
    return [
        Item(0, 3, 22, 1, 1, 0.0, 0.0, 0.0, math.nan, round(LAT * 1e7), round(LON * 1e7), 15.0),
        Item(1, 6, 16, 0, 1, 1.5, 2.0, 0.0, math.nan, 473981234, 85461234, 20.25),
        Item(2, 2, 178, 0, 1, 1.0, 3.0, -1.0, 0.0, 0, 0, 0.0),
        Item(3, 1, 16, 0, 0, 0.0, 0.0, 0.0, 0.0, 12345, -67890, -2.5),  # local NED
        Item(4, 2, 177, 0, 1, 1.0, 3.0, 0.0, 0.0, 0, 0, 0.0),
        Item(5, 2, 20, 0, 1, 0.0, 0.0, 0.0, 0.0, 0, 0, 0.0),
    ]


def read_mission(path: Path) -> list[Item]:
    return load(path).mission_items()


def write_mission(path: Path, items: list[Item]) -> None:
    save(Plan.from_items(items), path)


def lists(plan: Plan) -> tuple:
    """What a plan file holds at the item level: the three lists and the home."""
    return plan.mission_items(), plan.fence_items(), plan.rally_items(), plan.home


# ---------------------------------------------------------------------- WPL 110
def test_wpl_round_trip(tmp_path: Path) -> None:
    for name in ("m.waypoints", "m.txt"):
        path = tmp_path / name
        write_mission(path, _items())
        assert path.read_text().startswith("QGC WPL 110\n")
        assert read_mission(path) == _items()


def test_wpl_as_mavproxy_writes_it_keeps_home_as_item_0(tmp_path: Path) -> None:
    path = tmp_path / "ardupilot.waypoints"
    path.write_text(MAVPROXY_WPL)
    items = read_mission(path)
    assert [it.command for it in items] == [16, 22, 16, 178, 20]  # home kept as item 0
    home = items[0]
    assert (home.seq, home.current, home.frame) == (0, 1, 0)
    assert (home.x, home.y, home.z) == (473977420, 85455940, pytest.approx(488.1))
    assert math.isnan(items[2].param4) and items[2].param2 == 2.0
    assert items[3].x == 0 and items[3].param3 == -1.0


@pytest.mark.parametrize(("text", "where", "what"), [
    ("QGC WPL 100\n", ":1:", "header"),
    ("QGC WPL 110\n# comment\n0\t0\t3\t16\t0\t0\t0\t0\t47\t8\t10\n", ":3:", "12 fields"),
    ("QGC WPL 110\n\n0\t0\tx\t16\t0\t0\t0\t0\t47\t8\t10\t1\n", ":3:", "field frame: .*integer"),
    ("QGC WPL 110\n0\t0\t3\t16\t0\t0\t0\t0\tfoo\t8\t10\t1\n", ":2:", "field x: .*number"),
])
def test_wpl_errors_name_file_and_line(tmp_path: Path, text: str, where: str,
                                       what: str) -> None:
    path = tmp_path / "bad.waypoints"
    path.write_text(text)
    with pytest.raises(MissionFileError, match=what) as info:
        read_mission(path)
    assert f"{path}{where}" in str(info.value)


def test_wpl_refuses_fence_items(tmp_path: Path) -> None:
    fence = Item(0, 0, 5003, 0, 1, 20.0, 0, 0, 0, 1, 2, 0.0, FENCE)
    with pytest.raises(ValueError, match="mission item 0: mission_type 1 is not MISSION"):
        write_mission(tmp_path / "f.waypoints", [fence])
    assert not (tmp_path / "f.waypoints").exists()


def test_unknown_suffix(tmp_path: Path) -> None:
    with pytest.raises(MissionFileError, match="unknown mission file type '.kml'"):
        read_mission(tmp_path / "m.kml")


# ---------------------------------------------------------------------- .plan
def test_qgc_plan_reads_mission_fence_and_rally(tmp_path: Path) -> None:
    path = tmp_path / "qgc.plan"
    path.write_text(json.dumps(QGC_PLAN, indent=4))
    plan = load(path)
    m = plan.mission_items()
    assert [it.command for it in m] == [22, 16, 178, 16, 177, 20]
    assert [it.seq for it in m] == list(range(6)) and [it.current for it in m] == [1] + [0] * 5
    assert (m[1].x, m[1].y, m[1].z, m[1].frame) == (473981000, 85460000, 20.0, 3)
    assert math.isnan(m[1].param4)  # null in the file
    assert m[4].param1 == 1.0 and m[4].param2 == 3.0  # doJumpId 2 is our item 1
    assert plan.home == Home(LAT, LON, 488.1) and plan.cruise_speed_mps == 15
    fence, rally = plan.fence_items(), plan.rally_items()
    assert [it.command for it in fence] == [5001] * 4 + [5004]
    assert all(it.param1 == 4.0 for it in fence[:4]) and fence[4].param1 == 30.5
    assert [it.mission_type for it in fence] == [FENCE] * 5
    assert [(it.x, it.y, it.z) for it in rally] == [(473981000, 85451000, 20.0),
                                                    (473972000, 85462000, 25.0)]
    assert read_mission(path) == m


def test_plan_round_trip(tmp_path: Path) -> None:
    src = tmp_path / "qgc.plan"
    src.write_text(json.dumps(QGC_PLAN))
    plan = load(src)
    out = tmp_path / "out.plan"
    save(plan, out)
    again = load(out)
    assert again == plan and lists(again) == lists(plan)
    doc = json.loads(out.read_text())
    assert doc["fileType"] == "Plan" and doc["version"] == 1
    assert doc["mission"]["firmwareType"] == 12 and doc["mission"]["vehicleType"] == 2
    assert doc["mission"]["items"][4]["params"][0] == 2  # DO_JUMP back in doJumpIds
    assert doc["mission"]["items"][1]["params"][3] is None  # NaN as QGC writes it
    assert doc["geoFence"] == QGC_PLAN["geoFence"]
    assert doc["rallyPoints"] == QGC_PLAN["rallyPoints"]


def test_plan_round_trip_of_any_items(tmp_path: Path) -> None:
    path = tmp_path / "m.plan"
    write_mission(path, _items())
    assert read_mission(path) == _items()


def test_complex_item_is_refused(tmp_path: Path) -> None:
    doc = json.loads(json.dumps(QGC_PLAN))
    doc["mission"]["items"].insert(3, SURVEY)
    path = tmp_path / "survey.plan"
    path.write_text(json.dumps(doc))
    with pytest.raises(MissionFileError,
                       match="item 3 field type: complex item 'survey'.* cannot be expanded"):
        read_mission(path)


@pytest.mark.parametrize(("change", "what"), [
    (lambda d: d.update(fileType="Mission"), "not a QGC plan"),
    (lambda d: d["mission"]["items"][1].update(params=[0, 0]), "item 1 field params: "),
    (lambda d: d["mission"]["items"][4]["params"].__setitem__(0, 42),
     r"item 4 field params\[0\]: DO_JUMP to doJumpId 42"),
    (lambda d: d["geoFence"]["polygons"][0].update(polygon=[[1, 2]]),
     r"field geoFence.polygons\[0\]"),
    (lambda d: d["rallyPoints"].update(points=[[1, 2]]), r"field rallyPoints.points\[0\]"),
])
def test_plan_errors_name_the_item(tmp_path: Path, change, what: str) -> None:
    doc = json.loads(json.dumps(QGC_PLAN))
    change(doc)
    path = tmp_path / "bad.plan"
    path.write_text(json.dumps(doc))
    with pytest.raises(MissionFileError, match=what):
        load(path)


def test_plan_not_json_names_the_line(tmp_path: Path) -> None:
    path = tmp_path / "broken.plan"
    path.write_text('{\n  "fileType": "Plan",\n  oops\n}\n')
    with pytest.raises(MissionFileError, match=r"broken.plan:3: not JSON"):
        load(path)


def test_qgc_plan_uploads_to_the_firmware_and_comes_back(tmp_path: Path) -> None:
    path = tmp_path / "qgc.plan"
    path.write_text(json.dumps(QGC_PLAN))
    plan = load(path)

    async def main() -> Plan:
        link = SimLink(make_firmware("sim://"), speedup=None)
        task = asyncio.create_task(link.run())
        try:
            client = MissionClient(link)
            await client.upload(plan.mission_items())
            await client.upload(plan.fence_items(), FENCE)
            await client.upload(plan.rally_items(), RALLY)
            return Plan.from_items(await client.download(), await client.download(FENCE),
                                   await client.download(RALLY), plan.home)
        finally:
            link.stop()
            await task

    back = asyncio.run(main())
    assert lists(back) == lists(plan)
    save(back, tmp_path / "back.plan")
    assert lists(load(tmp_path / "back.plan")) == lists(plan)
