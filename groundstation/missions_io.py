"""Mission files for the CLI: QGC WPL 110 (`.waypoints`, `.txt`) and QGroundControl `.plan`.

WPL 110 is the text format MAVProxy and Mission Planner write: a `QGC WPL 110` header, then
one tab-separated line per item: seq current frame command p1 p2 p3 p4 lat lon alt
autocontinue. MAVProxy and ArduPilot put HOME in as item 0; PX4-style vehicles (this one
included) do not. Items are kept exactly as in the file, no item is added or dropped: a file
made for ArduPilot uploads its home item as an ordinary waypoint. x and y are written with
enough decimals to come back as the same integers (MAVProxy's `%f` keeps 6).

`.plan` is QGroundControl's JSON plan. Only SimpleItems can be read; a ComplexItem (survey,
corridor scan, structure scan) would need QGC's own expansion and is refused. QGC numbers
items from 1 (0 is the planned home) and stores a DO_JUMP target as the target's `doJumpId`;
items here are numbered from 0 as a PX4-style vehicle gets them, so DO_JUMP param1 is mapped
between the two. On reading, the first mission item is flagged current, as QGC uploads it.
The geofence (polygons, circles) and rally points are read and written by `read_plan` /
`write_plan` as FENCE and RALLY items.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import development as mavlink

from groundstation.protocols.missions import FENCE, MISSION, RALLY, Item, xy_scale

M = mavlink
WPL_HEADER = "QGC WPL 110"
WPL_SUFFIXES = (".waypoints", ".txt")
PLAN_SUFFIX = ".plan"
DO_JUMP = M.MAV_CMD_DO_JUMP
POLY_IN, POLY_OUT = (M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                     M.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION)
CIRCLE_IN, CIRCLE_OUT = M.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, M.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
RALLY_POINT = M.MAV_CMD_NAV_RALLY_POINT
FENCE_FRAME = M.MAV_FRAME_GLOBAL  # as QGC uploads fences
RALLY_FRAME = M.MAV_FRAME_GLOBAL_RELATIVE_ALT
# QGC's AltitudeMode of a SimpleItem by frame: relative 1, AMSL 2, terrain frame 4.
_ALT_MODES = {M.MAV_FRAME_GLOBAL: 2, M.MAV_FRAME_GLOBAL_INT: 2,
              M.MAV_FRAME_GLOBAL_RELATIVE_ALT: 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: 1,
              M.MAV_FRAME_GLOBAL_TERRAIN_ALT: 4, M.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: 4}


class MissionFileError(ValueError):
    """A mission file that cannot be read or written; the message names file and line/item."""


@dataclass
class Plan:
    mission: list[Item] = field(default_factory=list)
    fence: list[Item] = field(default_factory=list)
    rally: list[Item] = field(default_factory=list)
    home: tuple[float, float, float] | None = None  # plannedHomePosition: lat, lon, alt AMSL
    cruise_speed: float = 15.0
    hover_speed: float = 5.0


# ---------------------------------------------------------------------- dispatch
def read_mission(path: Path | str) -> list[Item]:
    """The MISSION items of a .waypoints/.txt (WPL 110) or .plan file."""
    path = Path(path)
    kind = _kind(path)
    return read_wpl(path) if kind == "wpl" else read_plan(path).mission


def write_mission(path: Path | str, items: list[Item]) -> None:
    """Write MISSION items as WPL 110 or as a .plan (no fence, no rally), by suffix."""
    path = Path(path)
    if _kind(path) == "wpl":
        write_wpl(path, items)
    else:
        write_plan(path, Plan(mission=list(items)))


def _kind(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix in WPL_SUFFIXES:
        return "wpl"
    if suffix == PLAN_SUFFIX:
        return "plan"
    raise MissionFileError(f"{path}: unknown mission file type {suffix or '(none)'!r} "
                           f"(known: {', '.join((*WPL_SUFFIXES, PLAN_SUFFIX))})")


def _num(value: float) -> str:
    """A float as text that reads back as the same float ('nan' included)."""
    return repr(float(value))


# ---------------------------------------------------------------------- WPL 110
def read_wpl(path: Path | str) -> list[Item]:
    path = Path(path)
    lines = path.read_text().splitlines()
    if not lines or lines[0].strip() != WPL_HEADER:
        first = lines[0].strip() if lines else ""
        raise MissionFileError(f"{path}:1: expected the header {WPL_HEADER!r}, got {first!r}")
    items: list[Item] = []
    for lineno, raw in enumerate(lines[1:], start=2):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        items.append(_wpl_item(line.split(), f"{path}:{lineno}"))
    return items


def _wpl_item(f: list[str], where: str) -> Item:
    if len(f) != 12:
        raise MissionFileError(f"{where}: expected 12 fields (seq current frame command "
                               f"p1 p2 p3 p4 lat lon alt autocontinue), got {len(f)}")
    try:
        seq, current, frame, command, autocontinue = (int(f[i]) for i in (0, 1, 2, 3, 11))
    except ValueError:
        raise MissionFileError(f"{where}: seq, current, frame, command and autocontinue "
                               f"must be integers") from None
    try:
        p1, p2, p3, p4, x, y, z = (float(v) for v in f[4:11])
    except ValueError:
        raise MissionFileError(f"{where}: item {seq}: params, lat, lon and alt must be "
                               f"numbers") from None
    scale = xy_scale(frame)
    if not (math.isfinite(x) and math.isfinite(y)):
        raise MissionFileError(f"{where}: item {seq}: lat/lon must be finite")
    return Item(seq, frame, command, current, autocontinue, p1, p2, p3, p4,
                round(x * scale), round(y * scale), z)


def write_wpl(path: Path | str, items: list[Item]) -> None:
    path = Path(path)
    lines = [WPL_HEADER]
    for it in items:
        if it.mission_type != MISSION:
            raise MissionFileError(f"{path}: item {it.seq}: WPL 110 holds mission items only "
                                   f"(mission_type {it.mission_type})")
        scale = xy_scale(it.frame)
        decimals = round(math.log10(scale))
        x, y = f"{it.x / scale:.{decimals}f}", f"{it.y / scale:.{decimals}f}"
        lines.append("\t".join((str(it.seq), str(it.current), str(it.frame), str(it.command),
                                *map(_num, (it.param1, it.param2, it.param3, it.param4)),
                                x, y, _num(it.z), str(it.autocontinue))))
    path.write_text("\n".join(lines) + "\n")


# ---------------------------------------------------------------------- .plan
def read_plan(path: Path | str) -> Plan:
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise MissionFileError(f"{path}:{exc.lineno}: not JSON: {exc.msg}") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise MissionFileError(f"{path}: not a QGC plan (fileType must be 'Plan')")
    mission = _section(doc, "mission", path)
    raw_items = mission.get("items", [])
    if not isinstance(raw_items, list):
        raise MissionFileError(f"{path}: 'mission.items' must be a list")
    plan = Plan(mission=_plan_items(raw_items, path),
                fence=_fence_items(_section(doc, "geoFence", path), path),
                rally=_rally_items(_section(doc, "rallyPoints", path), path))
    home = mission.get("plannedHomePosition")
    if isinstance(home, list) and len(home) == 3:
        plan.home = tuple(_float(v, 0.0) for v in home)  # type: ignore[assignment]
    plan.cruise_speed = _float(mission.get("cruiseSpeed"), plan.cruise_speed)
    plan.hover_speed = _float(mission.get("hoverSpeed"), plan.hover_speed)
    return plan


def _section(doc: dict, key: str, path: Path) -> dict:
    section = doc.get(key, {})
    if not isinstance(section, dict):
        raise MissionFileError(f"{path}: '{key}' must be an object")
    return section


def _float(value: Any, default: float = math.nan) -> float:
    """A JSON number; QGC writes NaN ("unused") as null."""
    return default if value is None else float(value)


def _plan_items(raw: list, path: Path) -> list[Item]:
    items: list[Item] = []
    jump_ids: dict[int, int] = {}  # doJumpId -> seq
    for index, obj in enumerate(raw):
        where = f"{path}: plan item {index}"
        kind = obj.get("type") if isinstance(obj, dict) else None
        if kind == "ComplexItem":
            name = obj.get("complexItemType", "?")
            raise MissionFileError(f"{where}: complex item {name!r} cannot be expanded")
        if kind != "SimpleItem":
            raise MissionFileError(f"{where}: unknown item type {kind!r}")
        params = obj.get("params")
        if not isinstance(params, list) or len(params) != 7:
            raise MissionFileError(f"{where}: 'params' must be a list of 7 numbers")
        try:
            command, frame = int(obj["command"]), int(obj["frame"])
            p = [_float(v) for v in params]
        except (KeyError, TypeError, ValueError) as exc:
            raise MissionFileError(f"{where}: bad command, frame or params ({exc})") from None
        scale = xy_scale(frame)
        x = 0 if math.isnan(p[4]) else round(p[4] * scale)
        y = 0 if math.isnan(p[5]) else round(p[5] * scale)
        seq = len(items)
        if "doJumpId" in obj:
            jump_ids[int(obj["doJumpId"])] = seq
        items.append(Item(seq, frame, command, int(seq == 0), int(bool(obj.get("autoContinue",
                                                                               True))),
                          p[0], p[1], p[2], p[3], x, y, p[6]))
    return [_resolve_jump(it, jump_ids, path) for it in items]


def _resolve_jump(item: Item, jump_ids: dict[int, int], path: Path) -> Item:
    if item.command != DO_JUMP:
        return item
    target = jump_ids.get(int(item.param1))
    if target is None:
        raise MissionFileError(f"{path}: plan item {item.seq}: DO_JUMP to doJumpId "
                               f"{item.param1:g}, which no item has")
    return replace(item, param1=float(target))


def _latlon(value: Any, where: str) -> tuple[float, float]:
    if not (isinstance(value, list) and len(value) >= 2):
        raise MissionFileError(f"{where}: expected [lat, lon]")
    return float(value[0]), float(value[1])


def _fence_items(fence: dict, path: Path) -> list[Item]:
    items: list[Item] = []

    def add(command: int, param1: float, lat: float, lon: float) -> None:
        items.append(Item(len(items), FENCE_FRAME, command, 0, 1, param1, 0.0, 0.0, 0.0,
                          round(lat * 1e7), round(lon * 1e7), 0.0, FENCE))

    for index, poly in enumerate(fence.get("polygons", [])):
        where = f"{path}: geofence polygon {index}"
        vertices = poly.get("polygon", []) if isinstance(poly, dict) else []
        if len(vertices) < 3:
            raise MissionFileError(f"{where}: a polygon needs at least 3 vertices")
        command = POLY_IN if poly.get("inclusion", True) else POLY_OUT
        for vertex in vertices:
            add(command, float(len(vertices)), *_latlon(vertex, where))
    for index, entry in enumerate(fence.get("circles", [])):
        where = f"{path}: geofence circle {index}"
        circle = entry.get("circle", {}) if isinstance(entry, dict) else {}
        if "center" not in circle or "radius" not in circle:
            raise MissionFileError(f"{where}: needs circle.center and circle.radius")
        command = CIRCLE_IN if entry.get("inclusion", True) else CIRCLE_OUT
        add(command, float(circle["radius"]), *_latlon(circle["center"], where))
    return items


def _rally_items(rally: dict, path: Path) -> list[Item]:
    items: list[Item] = []
    for index, point in enumerate(rally.get("points", [])):
        if not (isinstance(point, list) and len(point) == 3):
            raise MissionFileError(f"{path}: rally point {index}: expected [lat, lon, alt]")
        lat, lon, alt = (float(v) for v in point)
        items.append(Item(index, RALLY_FRAME, RALLY_POINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                          round(lat * 1e7), round(lon * 1e7), alt, RALLY))
    return items


def write_plan(path: Path | str, plan: Plan) -> None:
    path = Path(path)
    home = plan.home or _default_home(plan.mission)
    doc = {
        "fileType": "Plan",
        "geoFence": {**_fence_json(plan.fence, path), "version": 2},
        "groundStation": "wukong-gcs",
        "mission": {
            "cruiseSpeed": _json_num(plan.cruise_speed),
            "firmwareType": M.MAV_AUTOPILOT_PX4,
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": _json_num(plan.hover_speed),
            "items": [_simple_json(it, plan.mission, path) for it in plan.mission],
            "plannedHomePosition": list(home),
            "vehicleType": M.MAV_TYPE_QUADROTOR,
            "version": 2,
        },
        "rallyPoints": {"points": [_rally_json(it, path) for it in plan.rally], "version": 2},
        "version": 1,
    }
    try:
        text = json.dumps(doc, indent=4, allow_nan=False)
    except ValueError:
        raise MissionFileError(f"{path}: a value is infinite, which a plan cannot hold"
                               ) from None
    path.write_text(text + "\n")


def _default_home(mission: list[Item]) -> tuple[float, float, float]:
    """Without a planned home, QGC puts it at the first positioned item."""
    for it in mission:
        if xy_scale(it.frame) == 1e7 and (it.x or it.y):
            return it.x / 1e7, it.y / 1e7, 0.0
    return 0.0, 0.0, 0.0


def _json_num(value: float) -> float | int | None:
    if math.isnan(value):
        return None
    return int(value) if value.is_integer() and abs(value) < 2**53 else value


def _simple_json(it: Item, mission: list[Item], path: Path) -> dict:
    if it.mission_type != MISSION:
        raise MissionFileError(f"{path}: item {it.seq}: not a mission item "
                               f"(mission_type {it.mission_type})")
    scale = xy_scale(it.frame)
    param1 = it.param1
    if it.command == DO_JUMP:
        param1 = float(int(param1) + 1)  # QGC's numbering: the target's doJumpId
    params = [_json_num(v) for v in (param1, it.param2, it.param3, it.param4)]
    params += [_json_num(it.x / scale) if scale != 1.0 else it.x,
               _json_num(it.y / scale) if scale != 1.0 else it.y, _json_num(it.z)]
    obj: dict[str, Any] = {"autoContinue": bool(it.autocontinue), "command": it.command,
                           "doJumpId": it.seq + 1, "frame": it.frame, "params": params,
                           "type": "SimpleItem"}
    if it.frame in _ALT_MODES:
        obj = {"AMSLAltAboveTerrain": None, "Altitude": _json_num(it.z),
               "AltitudeMode": _ALT_MODES[it.frame], **obj}
    return obj


def _fence_json(fence: list[Item], path: Path) -> dict:
    polygons: list[dict] = []
    circles: list[dict] = []
    i = 0
    while i < len(fence):
        it = fence[i]
        where = f"{path}: fence item {i}"
        if it.command in (CIRCLE_IN, CIRCLE_OUT):
            circles.append({"circle": {"center": [it.x / 1e7, it.y / 1e7],
                                       "radius": _json_num(it.param1)},
                            "inclusion": it.command == CIRCLE_IN, "version": 1})
            i += 1
        elif it.command in (POLY_IN, POLY_OUT):
            count = int(it.param1)
            run = fence[i:i + count]
            if count < 3 or len(run) < count or any(v.command != it.command for v in run):
                raise MissionFileError(f"{where}: polygon of {count} vertices is incomplete")
            polygons.append({"inclusion": it.command == POLY_IN,
                             "polygon": [[v.x / 1e7, v.y / 1e7] for v in run], "version": 1})
            i += count
        else:
            raise MissionFileError(f"{where}: command {it.command} is not a fence item")
    return {"circles": circles, "polygons": polygons}


def _rally_json(it: Item, path: Path) -> list[float]:
    if it.command != RALLY_POINT:
        raise MissionFileError(f"{path}: rally item {it.seq}: command {it.command} is not "
                               f"a rally point")
    return [it.x / 1e7, it.y / 1e7, it.z]
