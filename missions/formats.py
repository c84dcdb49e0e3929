"""Mission files, read and written: QGroundControl `.plan`, QGC WPL 110 (`.waypoints`, `.txt`)
and the human-editable `.mission.yaml`. See docs/missions.md "File formats".

Every reader returns a `missions.model.Plan`; every error is a `MissionFileError` whose message
reads "FILE:LINE: item N field F: what is wrong" (line, item and field where they are known).

- `.plan`: QGC's JSON. SimpleItems only (a ComplexItem needs QGC's own expansion and is
  refused). QGC numbers a DO_JUMP target by the target's `doJumpId`; here param1 is the target's
  index (as a PX4-style vehicle gets it), mapped both ways. The first item is flagged current,
  as QGC and MAVSDK upload it. x/y become MISSION_ITEM_INT integers as MAVSDK's plan import
  makes them (degrees * 1e7 rounded half away from zero; truncated in frames without a scale).
  Item names, explicit domains, the plan name and world go in an extra "wukong" key (MAVSDK's
  import ignores it; QGC's loader reads only the keys it knows).
- WPL 110: one tab-separated line per item, as MAVProxy (`wp save`) and Mission Planner write
  it. Items are kept exactly, the ArduPilot home item 0 included. A `# comment` line before an
  item is MAVProxy's waypoint comment and holds the item's name. Params are written with
  Python's repr (so they read back as the same number), lat/lon with 7 decimals.
- `.mission.yaml`: positions as `at: [east, north]` metres from home (default: the world's
  origin) or `lat:`/`lon:`; depth as positive metres; domains and names by word.
"""

from __future__ import annotations

import json
import json.scanner
import math
import os
from dataclasses import replace
from pathlib import Path
from typing import Any

import yaml

from groundstation.protocols.missions import MISSION, Item, xy_scale
from missions.model import (
    CMD_SET_DOMAIN,
    GLOBAL_FRAMES,
    RELATIVE_FRAMES,
    ChangeSpeed,
    Domain,
    Fence,
    FenceCircle,
    FencePolygon,
    Hold,
    Home,
    Jump,
    Land,
    MissionItem,
    Plan,
    RallyPoint,
    RawItem,
    ReturnHome,
    SetDomain,
    Takeoff,
    Waypoint,
    geodetic_to_local,
    local_to_geodetic,
    round_half_away,
)

WPL_HEADER = "QGC WPL 110"
WPL_SUFFIXES = (".waypoints", ".txt")
PLAN_SUFFIXES = (".plan",)
YAML_SUFFIXES = (".yaml", ".yml")
DO_JUMP = 177
AT_LIMIT_M = 50_000.0  # beyond this from the reference the YAML writer uses lat/lon
AT_DECIMALS = 4  # 0.1 mm: reads back to the same 1e-7 degree integers below 89 deg latitude
# QGC's AltitudeMode of a SimpleItem by frame: relative 1, AMSL 2, terrain frame 4.
_ALT_MODES = {0: 2, 5: 2, 3: 1, 6: 1, 10: 4, 11: 4}


class MissionFileError(ValueError):
    """A mission file that cannot be read or written: "FILE:LINE: item N field F: message"."""

    def __init__(self, path: Path | str, message: str, *, line: int | None = None,
                 item: int | None = None, field: str | None = None) -> None:
        self.path, self.line, self.item, self.field = str(path), line, item, field
        self.reason = message
        head = f"{path}:{line}" if line is not None else f"{path}"
        where = " ".join(p for p in (f"item {item}" if item is not None else "",
                                     f"field {field}" if field else "") if p)
        super().__init__(f"{head}: {where}: {message}" if where else f"{head}: {message}")


# ---------------------------------------------------------------------- dispatch
def kind_of(path: Path | str) -> str:
    """'plan', 'wpl' or 'yaml' by the file's suffix."""
    suffix = Path(path).suffix.lower()
    for kind, suffixes in (("plan", PLAN_SUFFIXES), ("wpl", WPL_SUFFIXES),
                           ("yaml", YAML_SUFFIXES)):
        if suffix in suffixes:
            return kind
    known = ", ".join((*PLAN_SUFFIXES, *WPL_SUFFIXES, ".mission.yaml", ".yml"))
    raise MissionFileError(path, f"unknown mission file type {suffix or '(none)'!r} "
                                 f"(known: {known})")


def holds_fence(path: Path | str) -> bool:
    """Whether the format keeps a geofence and rally points (WPL 110 does not)."""
    return kind_of(path) != "wpl"


def load(path: Path | str) -> Plan:
    """The plan in a .plan, .waypoints/.txt or .mission.yaml/.yaml file."""
    path = Path(path)
    kind = kind_of(path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise MissionFileError(path, f"not UTF-8 text ({exc.reason} at byte {exc.start})"
                               ) from None
    return {"plan": read_plan_text, "wpl": read_wpl_text, "yaml": read_yaml_text}[kind](
        text, path)


def save(plan: Plan, path: Path | str, *, lossy: bool = False) -> None:
    """Write the plan in the format the suffix names. A WPL 110 file holds the mission only:
    a plan with a fence or rally points is refused unless `lossy`."""
    path = Path(path)
    kind = kind_of(path)
    if kind == "wpl" and (plan.fence or plan.rally) and not lossy:
        raise MissionFileError(path, f"a WPL 110 file holds the mission only; the plan's fence "
                                     f"({len(plan.fence_items())} items) and rally points "
                                     f"({len(plan.rally)}) would be lost (write .plan or "
                                     f".mission.yaml, or convert with --lossy)")
    text = {"plan": plan_text, "wpl": wpl_text, "yaml": yaml_text}[kind](plan, path)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)  # a failed write leaves the old file whole


def convert(src: Path | str, dst: Path | str, *, lossy: bool = False) -> Plan:
    """Read `src` and write it as `dst`'s format; returns the plan."""
    plan = load(src)
    save(plan, dst, lossy=lossy)
    return plan


# ---------------------------------------------------------------------- located parsing
class _LDict(dict):
    """A dict that knows where in its source it started (pos: JSON offset, line: YAML)."""

    pos: int | None = None
    line: int | None = None
    key_lines: dict | None = None


class _LList(list):
    pos: int | None = None
    line: int | None = None


class _Src:
    """A source text and its path, to turn nodes into line numbers for errors."""

    def __init__(self, path: Path | str, text: str) -> None:
        self.path, self.text = path, text

    def line(self, node: Any, key: str | None = None) -> int | None:
        if getattr(node, "line", None) is not None:  # YAML
            key_lines = getattr(node, "key_lines", None) or {}
            return key_lines.get(key, node.line)
        pos = getattr(node, "pos", None)
        if pos is None:
            return None
        if key is not None:
            at = self.text.find(f'"{key}"', pos)
            pos = at if at >= 0 else pos
        return self.text.count("\n", 0, pos) + 1

    def error(self, message: str, node: Any = None, key: str | None = None, *,
              item: int | None = None, field: str | None = None) -> MissionFileError:
        return MissionFileError(self.path, message, line=self.line(node, key), item=item,
                                field=field)


def _json_load(text: str, path: Path | str) -> Any:
    """json.loads, with each object and array remembering its offset in the text."""
    decoder = json.JSONDecoder()
    parse_object, parse_array = decoder.parse_object, decoder.parse_array

    def located_object(s_and_end, *args):
        value, end = parse_object(s_and_end, *args)
        out = _LDict(value)
        out.pos = s_and_end[1] - 1
        return out, end

    def located_array(s_and_end, *args):
        value, end = parse_array(s_and_end, *args)
        out = _LList(value)
        out.pos = s_and_end[1] - 1
        return out, end

    decoder.parse_object, decoder.parse_array = located_object, located_array
    decoder.scan_once = json.scanner.py_make_scanner(decoder)
    try:
        return decoder.decode(text)
    except json.JSONDecodeError as exc:
        raise MissionFileError(path, f"not JSON: {exc.msg} (column {exc.colno})",
                               line=exc.lineno) from None
    except RecursionError:
        raise MissionFileError(path, "not JSON: nested too deeply") from None


class _YamlLoader(yaml.SafeLoader):
    """SafeLoader whose mappings and sequences remember their line (and their keys' lines)."""


def _yaml_map(loader: _YamlLoader, node: yaml.MappingNode) -> _LDict:
    loader.flatten_mapping(node)
    out, lines = _LDict(), {}
    for key_node, value_node in node.value:
        key = loader.construct_object(key_node, deep=True)
        try:
            hash(key)
        except TypeError:
            raise yaml.constructor.ConstructorError(
                None, None, "a mapping key must be a plain value", key_node.start_mark
            ) from None
        if key in out:
            raise yaml.constructor.ConstructorError(
                None, None, f"duplicate key {key!r}", key_node.start_mark)
        out[key] = loader.construct_object(value_node, deep=True)
        lines[key] = key_node.start_mark.line + 1
    out.line, out.key_lines = node.start_mark.line + 1, lines
    return out


def _yaml_seq(loader: _YamlLoader, node: yaml.SequenceNode) -> _LList:
    out = _LList(loader.construct_object(child, deep=True) for child in node.value)
    out.line = node.start_mark.line + 1
    return out


_YamlLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _yaml_map)
_YamlLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _yaml_seq)


def _num(value: float) -> str:
    """A float as text that reads back as the same float ('nan' included)."""
    return repr(float(value))


def _xy_int(value: float, frame: int) -> int:
    """A .plan/WPL x or y (degrees, metres or a plain number) as MISSION_ITEM_INT's integer."""
    if math.isnan(value):
        return 0
    scale = xy_scale(frame)
    return int(value) if scale == 1.0 else round_half_away(value * scale)


def _xy_float(value: int, frame: int) -> float | int:
    scale = xy_scale(frame)
    return value if scale == 1.0 else value / scale


def _with_meta(item: MissionItem, meta: Any, src: _Src, node: Any, index: int) -> MissionItem:
    """Apply a "wukong" {name, domain} annotation to an item."""
    if meta is None:
        return item
    if not isinstance(meta, dict):
        raise src.error("must be an object {name, domain}", node, "wukong", item=index,
                        field="wukong")
    name = meta.get("name", "")
    if not isinstance(name, str):
        raise src.error("must be a string", node, "wukong", item=index, field="wukong.name")
    domain = meta.get("domain")
    return replace(item, name=name, domain=_domain(domain, src, node, "wukong", index,
                                                   "wukong.domain"))


def _domain(value: Any, src: _Src, node: Any, key: str, index: int | None,
            field: str) -> Domain | None:
    if value is None:
        return None
    try:
        return Domain(str(value).lower())
    except ValueError:
        names = ", ".join(d.value for d in Domain)
        raise src.error(f"unknown domain {value!r} (one of {names})", node, key, item=index,
                        field=field) from None


# ---------------------------------------------------------------------- WPL 110
def read_wpl_text(text: str, path: Path | str = "<wpl>") -> Plan:
    lines = text.splitlines()
    first = lines[0].strip() if lines else ""
    if first != WPL_HEADER:
        raise MissionFileError(path, f"expected the header {WPL_HEADER!r}, got {first!r}",
                               line=1)
    items: list[Item] = []
    names: dict[int, str] = {}
    comment = ""
    for lineno, raw in enumerate(lines[1:], start=2):
        line = raw.strip()
        if line.startswith("#"):
            comment = line[1:].strip()  # MAVProxy: a comment belongs to the next item
            continue
        if not line:
            continue
        items.append(_wpl_item(line.split(), len(items), path, lineno))
        if comment:
            names[len(items) - 1] = comment
            comment = ""
    plan = Plan.from_items(items)
    plan.items = [replace(it, name=names[i]) if i in names else it
                  for i, it in enumerate(plan.items)]
    return plan


_WPL_FIELDS = ("seq", "current", "frame", "command", "param1", "param2", "param3", "param4",
               "x", "y", "z", "autocontinue")


def _wpl_item(f: list[str], index: int, path: Path | str, lineno: int) -> Item:
    if len(f) != 12:
        raise MissionFileError(path, f"expected 12 fields ({' '.join(_WPL_FIELDS)})"
                                     f", got {len(f)}", line=lineno, item=index)
    ints: dict[str, int] = {}
    for i in (0, 1, 2, 3, 11):
        try:
            ints[_WPL_FIELDS[i]] = int(f[i])
        except ValueError:
            raise MissionFileError(path, f"must be an integer, got {f[i]!r}", line=lineno,
                                   item=index, field=_WPL_FIELDS[i]) from None
    nums: list[float] = []
    for i in range(4, 11):
        try:
            nums.append(float(f[i]))
        except ValueError:
            raise MissionFileError(path, f"must be a number, got {f[i]!r}", line=lineno,
                                   item=index, field=_WPL_FIELDS[i]) from None
    frame = ints["frame"]
    for i, name in ((4, "x"), (5, "y")):
        if not math.isfinite(nums[i]):
            raise MissionFileError(path, f"must be finite, got {nums[i]!r}", line=lineno,
                                   item=index, field=name)
    return Item(index, frame, ints["command"], ints["current"], ints["autocontinue"], *nums[:4],
                _xy_int(nums[4], frame), _xy_int(nums[5], frame), nums[6])


def wpl_text(plan: Plan, path: Path | str = "<wpl>") -> str:
    out = [WPL_HEADER]
    for it, typed in zip(plan.mission_items(), plan.items, strict=True):
        if typed.name:
            out.append(f"# {' '.join(typed.name.split())}")
        scale = xy_scale(it.frame)
        if scale == 1.0:
            x, y = str(it.x), str(it.y)
        else:
            decimals = round(math.log10(scale))
            x, y = f"{it.x / scale:.{decimals}f}", f"{it.y / scale:.{decimals}f}"
        out.append("\t".join((str(it.seq), str(it.current), str(it.frame), str(it.command),
                              *map(_num, (it.param1, it.param2, it.param3, it.param4)),
                              x, y, _num(it.z), str(it.autocontinue))))
    return "\n".join(out) + "\n"


# ---------------------------------------------------------------------- .plan
def read_plan_text(text: str, path: Path | str = "<plan>") -> Plan:
    src = _Src(path, text)
    doc = _json_load(text, path)
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise src.error("not a QGC plan (fileType must be \"Plan\")", doc
                        if isinstance(doc, dict) else None, "fileType", field="fileType")
    mission = _object(doc, "mission", src)
    raw_items = mission.get("items", [])
    if not isinstance(raw_items, list):
        raise src.error("must be a list", mission, "items", field="mission.items")
    items, metas = _plan_items(raw_items, src)
    plan = Plan.from_items(items, home=_plan_home(mission, src))
    plan.items = [_with_meta(_file_degrees(it, node), meta, src, node, i)
                  for i, (it, (meta, node)) in enumerate(zip(plan.items, metas, strict=True))]
    plan.fence = _plan_fence(_object(doc, "geoFence", src), src)
    plan.rally = _plan_rally(_object(doc, "rallyPoints", src), src)
    for key, attr in (("cruiseSpeed", "cruise_speed_mps"), ("hoverSpeed", "hover_speed_mps")):
        if key in mission:
            setattr(plan, attr, _number(mission[key], src, mission, key, f"mission.{key}"))
    meta = doc.get("wukong")
    if isinstance(meta, dict):
        plan.name = str(meta.get("name", ""))
        plan.world = str(meta.get("world", ""))
    return plan


def _file_degrees(item: MissionItem, obj: dict) -> MissionItem:
    """A typed item with the file's own lat/lon (QGC writes more digits than 1e-7 degrees),
    as long as it still encodes to the same MISSION_ITEM_INT."""
    lat, lon = getattr(item, "lat", None), getattr(item, "lon", None)
    params = obj["params"]
    if (lat is None or lon is None or math.isnan(lat) or math.isnan(lon)
            or not all(isinstance(v, (int, float)) for v in params[4:6])):
        return item
    precise = replace(item, lat=float(params[4]), lon=float(params[5]))
    return precise if precise.to_item() == item.to_item() else item


def _object(doc: dict, key: str, src: _Src) -> dict:
    section = doc.get(key, {})
    if not isinstance(section, dict):
        raise src.error("must be an object", doc, key, field=key)
    return section


def _number(value: Any, src: _Src, node: Any, key: str | None, field: str, *,
            item: int | None = None, null: float | None = None) -> float:
    """A JSON number; QGC writes NaN ("unused") as null."""
    if value is None and null is not None:
        return null
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise src.error(f"must be a number, got {value!r}", node, key, item=item, field=field)
    return float(value)


def _integer(value: Any, src: _Src, node: Any, key: str, field: str, item: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (
            isinstance(value, float) and not value.is_integer()):
        raise src.error(f"must be an integer, got {value!r}", node, key, item=item,
                        field=field)
    return int(value)


def _plan_items(raw: list, src: _Src) -> tuple[list[Item], list[tuple[Any, Any]]]:
    items: list[Item] = []
    metas: list[tuple[Any, Any]] = []
    jump_ids: dict[int, int] = {}  # doJumpId -> index
    for index, obj in enumerate(raw):
        if not isinstance(obj, dict):
            raise src.error("must be an object", raw, item=index)
        kind = obj.get("type")
        if kind == "ComplexItem":
            name = obj.get("complexItemType", "?")
            raise src.error(f"complex item {name!r} (a QGC survey/scan pattern) cannot be "
                            f"expanded here; only SimpleItems are supported", obj, "type",
                            item=index, field="type")
        if kind != "SimpleItem":
            raise src.error(f"unknown item type {kind!r} (expected \"SimpleItem\")", obj,
                            "type", item=index, field="type")
        for key in ("command", "frame", "params"):
            if key not in obj:
                raise src.error("is missing", obj, item=index, field=key)
        command = _integer(obj["command"], src, obj, "command", "command", index)
        frame = _integer(obj["frame"], src, obj, "frame", "frame", index)
        params = obj["params"]
        if not isinstance(params, list) or len(params) != 7:
            raise src.error("must be a list of 7 numbers (param1-4, x, y, z)", obj, "params",
                            item=index, field="params")
        p = [_number(v, src, params, None, f"params[{k}]", item=index, null=math.nan)
             for k, v in enumerate(params)]
        for k in (4, 5):
            if math.isinf(p[k]):
                raise src.error("must be finite", params, item=index, field=f"params[{k}]")
        auto = obj.get("autoContinue", True)
        if not isinstance(auto, bool):
            raise src.error(f"must be true or false, got {auto!r}", obj, "autoContinue",
                            item=index, field="autoContinue")
        if "doJumpId" in obj:
            jump_id = _integer(obj["doJumpId"], src, obj, "doJumpId", "doJumpId", index)
            jump_ids.setdefault(jump_id, index)
        items.append(Item(index, frame, command, int(index == 0), int(auto), *p[:4],
                          _xy_int(p[4], frame), _xy_int(p[5], frame), p[6]))
        metas.append((obj.get("wukong"), obj))
    for index, it in enumerate(items):
        if it.command != DO_JUMP:
            continue
        target = jump_ids.get(int(it.param1)) if math.isfinite(it.param1) else None
        if target is None:
            raise src.error(f"DO_JUMP to doJumpId {it.param1:g}, which no item has",
                            metas[index][1], "params", item=index, field="params[0]")
        items[index] = replace(it, param1=float(target))
    return items, metas


def _plan_home(mission: dict, src: _Src) -> Home | None:
    home = mission.get("plannedHomePosition")
    if home is None:
        return None
    if not isinstance(home, list) or len(home) != 3:
        raise src.error("must be [lat, lon, alt]", mission, "plannedHomePosition",
                        field="mission.plannedHomePosition")
    lat, lon, alt = (_number(v, src, home, None, f"mission.plannedHomePosition[{k}]",
                             null=0.0) for k, v in enumerate(home))
    return Home(lat, lon, alt)


def _latlon(value: Any, src: _Src, node: Any, field: str) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) < 2:
        raise src.error(f"must be [lat, lon], got {value!r}", node, field=field)
    return (_number(value[0], src, value, None, field),
            _number(value[1], src, value, None, field))


def _plan_fence(fence: dict, src: _Src) -> Fence:
    if fence.get("polygon"):  # QGC's geoFence version 1 (one polygon, no circles)
        raise src.error("geoFence version 1 (\"polygon\") is not supported; re-save the plan "
                        "with QGC 3.3 or later", fence, "polygon", field="geoFence.polygon")
    polygons, circles = fence.get("polygons", []), fence.get("circles", [])
    for key, value in (("polygons", polygons), ("circles", circles)):
        if not isinstance(value, list):
            raise src.error("must be a list", fence, key, field=f"geoFence.{key}")
    out_polygons = []
    for index, poly in enumerate(polygons):
        field = f"geoFence.polygons[{index}]"
        vertices = poly.get("polygon") if isinstance(poly, dict) else None
        if not isinstance(vertices, list) or len(vertices) < 3:
            raise src.error("a polygon needs a list of at least 3 [lat, lon] vertices",
                            poly, "polygon", field=f"{field}.polygon")
        inclusion = poly.get("inclusion", True)
        out_polygons.append(FencePolygon(tuple(_latlon(v, src, vertices, f"{field}.polygon")
                                               for v in vertices), bool(inclusion)))
    out_circles = []
    for index, entry in enumerate(circles):
        field = f"geoFence.circles[{index}]"
        circle = entry.get("circle") if isinstance(entry, dict) else None
        if not isinstance(circle, dict) or "center" not in circle or "radius" not in circle:
            raise src.error("needs circle.center [lat, lon] and circle.radius", entry,
                            "circle", field=f"{field}.circle")
        lat, lon = _latlon(circle["center"], src, circle, f"{field}.circle.center")
        radius = _number(circle["radius"], src, circle, "radius", f"{field}.circle.radius")
        out_circles.append(FenceCircle(lat, lon, radius, bool(entry.get("inclusion", True))))
    return Fence(tuple(out_polygons), tuple(out_circles))


def _plan_rally(rally: dict, src: _Src) -> list[RallyPoint]:
    points = rally.get("points", [])
    if not isinstance(points, list):
        raise src.error("must be a list", rally, "points", field="rallyPoints.points")
    out = []
    for index, point in enumerate(points):
        field = f"rallyPoints.points[{index}]"
        if not isinstance(point, list) or len(point) != 3:
            raise src.error(f"must be [lat, lon, alt], got {point!r}", points, field=field)
        lat, lon, alt = (_number(v, src, point, None, field) for v in point)
        out.append(RallyPoint(lat, lon, alt))
    return out


def _json_num(value: float) -> float | int | None:
    if math.isnan(value):
        return None
    return int(value) if value.is_integer() and abs(value) < 2**53 else value


def plan_text(plan: Plan, path: Path | str = "<plan>") -> str:
    items = plan.mission_items()
    home = plan.home or _default_home(items)
    doc: dict[str, Any] = {
        "fileType": "Plan",
        "geoFence": {
            "circles": [{"circle": {"center": [c.lat, c.lon], "radius": _json_num(c.radius_m)},
                         "inclusion": c.inclusion, "version": 1} for c in plan.fence.circles],
            "polygons": [{"inclusion": p.inclusion, "polygon": [list(v) for v in p.vertices],
                          "version": 1} for p in plan.fence.polygons],
            "version": 2,
        },
        "groundStation": "wukong-gcs",
        "mission": {
            "cruiseSpeed": _json_num(plan.cruise_speed_mps or 15.0),
            "firmwareType": 12,  # MAV_AUTOPILOT_PX4
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": _json_num(plan.hover_speed_mps or 5.0),
            "items": [_simple_json(it, typed, len(items), path)
                      for it, typed in zip(items, plan.items, strict=True)],
            "plannedHomePosition": [home.lat, home.lon, home.alt_amsl_m],
            "vehicleType": 2,  # MAV_TYPE_QUADROTOR
            "version": 2,
        },
        "rallyPoints": {"points": [[r.lat, r.lon, r.alt_m] for r in plan.rally], "version": 2},
        "version": 1,
    }
    meta = {k: v for k, v in (("name", plan.name), ("world", plan.world)) if v}
    if meta:
        doc["wukong"] = meta
    try:
        return json.dumps(doc, indent=4, allow_nan=False) + "\n"
    except ValueError:
        raise MissionFileError(path, "a value is infinite, which a plan cannot hold") from None


def _default_home(items: list[Item]) -> Home:
    """Without a planned home, QGC puts it at the first positioned item."""
    for it in items:
        if it.frame in GLOBAL_FRAMES and (it.x or it.y):
            return Home(it.x / 1e7, it.y / 1e7, 0.0)
    return Home(0.0, 0.0, 0.0)


def _simple_json(it: Item, typed: MissionItem, count: int, path: Path | str) -> dict:
    param1 = it.param1
    if it.command == DO_JUMP:
        if not (math.isfinite(param1) and param1.is_integer() and 0 <= param1 < count):
            raise MissionFileError(path, f"DO_JUMP to item {param1:g}, which the plan does not "
                                         f"have (0..{count - 1}); a .plan names the target by "
                                         f"its doJumpId", item=it.seq, field="target")
        param1 = param1 + 1  # QGC's numbering: the target's doJumpId
    params = [_json_num(v) for v in (param1, it.param2, it.param3, it.param4)]
    x, y = float(_xy_float(it.x, it.frame)), float(_xy_float(it.y, it.frame))
    lat, lon = getattr(typed, "lat", math.nan), getattr(typed, "lon", math.nan)
    if not (math.isnan(lat) or math.isnan(lon)):
        x, y = lat, lon  # the item's own degrees: they may have more digits than 1e-7
    params += [_json_num(x), _json_num(y), _json_num(it.z)]
    obj: dict[str, Any] = {"autoContinue": bool(it.autocontinue), "command": it.command,
                           "doJumpId": it.seq + 1, "frame": it.frame, "params": params,
                           "type": "SimpleItem"}
    if it.frame in _ALT_MODES:
        obj = {"AMSLAltAboveTerrain": None, "Altitude": _json_num(it.z),
               "AltitudeMode": _ALT_MODES[it.frame], **obj}
    meta = {k: v for k, v in (("name", typed.name), ("domain", typed.domain and
                                                     typed.domain.value)) if v}
    if meta:
        obj["wukong"] = meta
    return obj


# ---------------------------------------------------------------------- .mission.yaml
KINDS = ("waypoint", "takeoff", "land", "hold", "return_home", "change_speed", "jump",
         "set_domain", "raw")


class _Body:
    """The fields of one YAML item kind, read with errors naming item and field."""

    def __init__(self, value: Any, kind: str, index: int, src: _Src, entry: Any,
                 ref: Home | Any) -> None:
        if value is None:
            value = _LDict()
        if not isinstance(value, dict):
            raise src.error(f"must be a mapping {{...}}, got {value!r}", entry, kind,
                            item=index, field=kind)
        self.value, self.kind, self.index, self.src, self.ref = value, kind, index, src, ref
        self.used: set[str] = set()
        self.jump_to: str | None = None  # a jump's target given by name

    def error(self, key: str, message: str) -> MissionFileError:
        return self.src.error(message, self.value, key, item=self.index,
                              field=f"{self.kind}.{key}")

    def has(self, key: str) -> bool:
        return key in self.value

    def num(self, key: str, default: float | None = None) -> float:
        self.used.add(key)
        if key not in self.value:
            if default is None:
                raise self.src.error("is missing", self.value, item=self.index,
                                     field=f"{self.kind}.{key}")
            return default
        value = self.value[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, f"must be a number, got {value!r}")
        return float(value)

    def integer(self, key: str, default: int | None = None) -> int:
        value = self.num(key, None if default is None else float(default))
        if not value.is_integer():
            raise self.error(key, f"must be a whole number, got {value!r}")
        return int(value)

    def pair(self, key: str) -> tuple[float, float]:
        self.used.add(key)
        value = self.value[key]
        if (not isinstance(value, list) or len(value) != 2
                or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in value)):
            raise self.error(key, f"must be [east, north] in metres, got {value!r}")
        return float(value[0]), float(value[1])

    def position(self, required: bool) -> tuple[float, float]:
        self.used |= {"at", "lat", "lon"}
        if self.has("at"):
            if self.has("lat") or self.has("lon"):
                raise self.error("at", "give either at: [east, north] or lat:/lon:, not both")
            east, north = self.pair("at")
            return local_to_geodetic(east, north, self.ref)
        if self.has("lat") or self.has("lon"):
            lat, lon = self.num("lat"), self.num("lon")
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
                raise self.error("lat", f"latitude/longitude out of range: {lat}, {lon}")
            return lat, lon
        if required:
            raise self.src.error("needs a position: at: [east, north] or lat:/lon:",
                                 self.value, item=self.index, field=f"{self.kind}.at")
        return math.nan, math.nan

    def altitude(self, default: float) -> float:
        self.used |= {"alt", "depth"}
        if self.has("alt") and self.has("depth"):
            raise self.error("depth", "give either alt or depth, not both")
        if self.has("depth"):
            depth = self.num("depth")
            if depth < 0:
                raise self.error("depth", f"a depth is positive metres below the surface, "
                                          f"got {depth:g}")
            return -depth
        return self.num("alt", default)

    def done(self) -> None:
        extra = [k for k in self.value if k not in self.used]
        if extra:
            raise self.error(str(extra[0]), f"unknown field {extra[0]!r} for {self.kind}")


def read_yaml_text(text: str, path: Path | str = "<yaml>") -> Plan:
    src = _Src(path, text)
    try:
        doc = yaml.load(text, Loader=_YamlLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        raise MissionFileError(path, f"not YAML: {exc.problem or exc.context}",
                               line=mark.line + 1 if mark else None) from None
    except yaml.YAMLError as exc:
        raise MissionFileError(path, f"not YAML: {exc}") from None
    if doc is None:
        doc = _LDict()
    if not isinstance(doc, dict):
        raise src.error("must be a mapping with items:, home:, fence:, rally:", None)
    known = {"name", "world", "home", "items", "fence", "rally", "current", "cruise_speed",
             "hover_speed"}
    for key in doc:
        if key not in known:
            raise src.error(f"unknown top-level key {key!r} (known: {', '.join(sorted(known))})",
                            doc, key, field=str(key))
    plan = Plan(name=str(doc.get("name") or ""), world=str(doc.get("world") or ""))
    plan.home = _yaml_home(doc, src)
    ref = plan.home or _world_origin(plan.world, src, doc, path)
    entries = doc.get("items") or []
    if not isinstance(entries, list):
        raise src.error("must be a list", doc, "items", field="items")
    parsed = [_yaml_item(entry, i, src, ref, entries) for i, entry in enumerate(entries)]
    plan.items = _resolve_yaml_jumps(parsed, src)
    plan.fence = _yaml_fence(doc.get("fence") or [], src, ref, doc)
    plan.rally = _yaml_rally(doc.get("rally") or [], src, ref, doc)
    if "current" in doc:
        current = doc["current"]
        if current is not None and (isinstance(current, bool) or not isinstance(current, int)):
            raise src.error("must be an item index or null", doc, "current", field="current")
        plan.current = current
    for key, attr in (("cruise_speed", "cruise_speed_mps"), ("hover_speed", "hover_speed_mps")):
        if key in doc:
            setattr(plan, attr, _number(doc[key], src, doc, key, key))
    return plan


def _yaml_home(doc: dict, src: _Src) -> Home | None:
    home = doc.get("home")
    if home is None:
        return None
    if not isinstance(home, dict):
        raise src.error("must be {lat, lon, alt}", doc, "home", field="home")
    body = _Body(home, "home", None, src, doc, None)  # type: ignore[arg-type]
    lat, lon, alt = body.num("lat"), body.num("lon"), body.num("alt", 0.0)
    body.done()
    return Home(lat, lon, alt)


def _world_origin(world: str, src: _Src, doc: dict, path: Path | str) -> Any:
    from sim_backend.world import WorldError, get_world

    name = world or "lake"
    candidate = Path(path).parent / name
    try:
        return get_world(str(candidate) if name != "lake" and candidate.is_file() else name)
    except (WorldError, OSError) as exc:
        raise src.error(str(exc), doc, "world", field="world") from None


def _yaml_item(entry: Any, index: int, src: _Src, ref: Any, entries: list) -> Any:
    if not isinstance(entry, dict):
        raise src.error(f"must be a mapping like {{waypoint: {{at: [10, 0]}}}}, got {entry!r}",
                        entries, item=index)
    kinds = [k for k in entry if k in KINDS]
    extra = [k for k in entry if k not in KINDS and k not in ("name", "domain")]
    if extra:
        raise src.error(f"unknown key {extra[0]!r} (an item has one of {', '.join(KINDS)}, "
                        f"plus name and domain)", entry, str(extra[0]), item=index,
                        field=str(extra[0]))
    if len(kinds) != 1:
        raise src.error(f"needs exactly one of {', '.join(KINDS)}, got "
                        f"{', '.join(kinds) or 'none'}", entry, item=index)
    kind = kinds[0]
    name = entry.get("name") or ""
    if not isinstance(name, str):
        name = str(name)
    domain = _domain(entry.get("domain"), src, entry, "domain", index, "domain")
    value = entry[kind]
    if kind == "set_domain" and not isinstance(value, dict):
        value = _LDict(to=value)
        value.line = src.line(entry, kind)
    body = _Body(value, kind, index, src, entry, ref)
    item = _YAML_READERS[kind](body)
    body.done()
    return item, name, domain, body


def _frame(body: _Body, default: int) -> int:
    return body.integer("frame", default)


def _read_waypoint(b: _Body) -> Waypoint:
    lat, lon = b.position(required=True)
    return Waypoint(lat, lon, b.altitude(0.0), b.num("hold", 0.0), b.num("accept", 0.0),
                    b.num("pass", 0.0), b.num("yaw", math.nan), _frame(b, 6))


def _read_takeoff(b: _Body) -> Takeoff:
    lat, lon = b.position(required=False)
    return Takeoff(b.num("alt"), lat, lon, b.num("pitch", 0.0), b.num("yaw", math.nan),
                   _frame(b, 6))


def _read_land(b: _Body) -> Land:
    lat, lon = b.position(required=False)
    return Land(lat, lon, b.altitude(0.0), b.num("abort_alt", 0.0), b.num("mode", 0.0),
                b.num("yaw", math.nan), _frame(b, 6))


def _read_hold(b: _Body) -> Hold:
    lat, lon = b.position(required=False)
    return Hold(b.num("seconds"), lat, lon, b.altitude(math.nan), b.num("radius", 0.0),
                b.num("xtrack", 0.0), _frame(b, 6))


def _read_return(b: _Body) -> ReturnHome:
    return ReturnHome(_frame(b, 2))


def _read_speed(b: _Body) -> ChangeSpeed:
    return ChangeSpeed(b.num("speed"), b.num("type", 1.0), b.num("throttle", -1.0),
                       _frame(b, 2))


def _read_jump(b: _Body) -> Jump:
    b.used.add("to")
    if "to" not in b.value:
        raise b.error("to", "is missing (an item index or name)")
    target = b.value["to"]
    repeat = b.integer("repeat", 1)
    if isinstance(target, str):
        b.jump_to = target  # resolved by name once every item is read
        return Jump(0, repeat, _frame(b, 2))
    if isinstance(target, bool) or not isinstance(target, int):
        raise b.error("to", f"must be an item index or an item name, got {target!r}")
    return Jump(target, repeat, _frame(b, 2))


def _read_set_domain(b: _Body) -> SetDomain:
    b.used.add("to")
    target = b.value.get("to")
    if target is None:
        raise b.error("to", "is missing (air, land, underwater or surface)")
    domain = _domain(target, b.src, b.value, "to", b.index, "set_domain")
    return SetDomain(domain, _frame(b, 2))  # type: ignore[arg-type]


def _read_raw(b: _Body) -> RawItem:
    command = b.integer("command")
    frame = _frame(b, 2)
    b.used.add("params")
    params = b.value.get("params", [0] * 7)
    if (not isinstance(params, list) or len(params) != 7
            or any(isinstance(v, bool) or not isinstance(v, (int, float)) for v in params)):
        raise b.error("params", "must be 7 numbers: param1-4, x, y, z (x, y in degrees in "
                                "global frames)")
    p = [float(v) for v in params]
    auto = b.integer("autocontinue", 1)
    return RawItem(Item(0, frame, command, 0, auto, *p[:4], _xy_int(p[4], frame),
                        _xy_int(p[5], frame), p[6], MISSION))


_YAML_READERS = {"waypoint": _read_waypoint, "takeoff": _read_takeoff, "land": _read_land,
                 "hold": _read_hold, "return_home": _read_return, "change_speed": _read_speed,
                 "jump": _read_jump, "set_domain": _read_set_domain, "raw": _read_raw}


def _resolve_yaml_jumps(parsed: list, src: _Src) -> list[MissionItem]:
    names: dict[str, list[int]] = {}
    for i, (_, name, _, _) in enumerate(parsed):
        if name:
            names.setdefault(name, []).append(i)
    out: list[MissionItem] = []
    for item, name, domain, body in parsed:
        if isinstance(item, Jump) and body.jump_to is not None:  # a jump to an item by name
            found = names.get(body.jump_to, [])
            if len(found) != 1:
                raise body.error("to", f"no item is named {body.jump_to!r}" if not found else
                                 f"{len(found)} items are named {body.jump_to!r}: "
                                 f"{', '.join(map(str, found))}")
            item = replace(item, target=found[0])
        out.append(replace(item, name=name, domain=domain))
    return out


def _yaml_fence(entries: Any, src: _Src, ref: Any, doc: dict) -> Fence:
    if not isinstance(entries, list):
        raise src.error("must be a list", doc, "fence", field="fence")
    polygons, circles = [], []
    for index, entry in enumerate(entries):
        field = f"fence[{index}]"
        if not isinstance(entry, dict):
            raise src.error("must be {inclusion|exclusion: polygon|circle, ...}", entries,
                            field=field)
        modes = [k for k in ("inclusion", "exclusion") if k in entry]
        shape = entry.get(modes[0]) if len(modes) == 1 else None
        if shape not in ("polygon", "circle"):
            raise src.error("needs inclusion: or exclusion: with polygon or circle", entry,
                            field=field)
        body = _Body(entry, field, None, src, entries, ref)  # type: ignore[arg-type]
        body.used.add(modes[0])
        inclusion = modes[0] == "inclusion"
        if shape == "polygon":
            polygons.append(FencePolygon(_yaml_vertices(body), inclusion))
        else:
            if body.has("center"):
                lat, lon = local_to_geodetic(*body.pair("center"), ref)
            else:
                lat, lon = body.position(required=True)
            radius = body.num("radius")
            if radius <= 0:
                raise body.error("radius", f"must be positive, got {radius:g}")
            circles.append(FenceCircle(lat, lon, radius, inclusion))
        body.done()
    return Fence(tuple(polygons), tuple(circles))


def _yaml_vertices(body: _Body) -> tuple[tuple[float, float], ...]:
    key = "at" if body.has("at") else "latlon"
    body.used.add(key)
    value = body.value.get(key)
    ok = isinstance(value, list) and len(value) >= 3 and all(
        isinstance(v, list) and len(v) == 2
        and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in v)
        for v in value)
    if not ok:
        raise body.error(key, "a polygon needs at: [[east, north], ...] (or latlon: "
                              "[[lat, lon], ...]) with at least 3 vertices")
    if key == "latlon":
        return tuple((float(a), float(b)) for a, b in value)
    return tuple(local_to_geodetic(float(e), float(n), body.ref) for e, n in value)


def _yaml_rally(entries: Any, src: _Src, ref: Any, doc: dict) -> list[RallyPoint]:
    if not isinstance(entries, list):
        raise src.error("must be a list", doc, "rally", field="rally")
    out = []
    for index, entry in enumerate(entries):
        if not isinstance(entry, dict):
            raise src.error("must be {at: [east, north], alt: A}", entries,
                            field=f"rally[{index}]")
        body = _Body(entry, f"rally[{index}]", None, src, entries, ref)  # type: ignore
        lat, lon = body.position(required=True)
        out.append(RallyPoint(lat, lon, body.num("alt", 0.0)))
        body.done()
    return out


# ---------------------------------------------------------------------- YAML writer
class _Flow(dict):
    """A mapping the YAML writer puts on one line."""


class _FlowList(list):
    pass


class _Dumper(yaml.SafeDumper):
    pass


_Dumper.add_representer(_Flow, lambda d, data: d.represent_mapping(
    "tag:yaml.org,2002:map", data.items(), flow_style=True))
_Dumper.add_representer(_FlowList, lambda d, data: d.represent_sequence(
    "tag:yaml.org,2002:seq", data, flow_style=True))


def _tidy(value: float) -> float | int:
    """Whole numbers as ints (5 rather than 5.0), -0 as 0."""
    value = float(value)
    if math.isfinite(value) and value.is_integer() and abs(value) < 2**53:
        return int(value)
    return value + 0.0


class _Places:
    """Writes positions as at: [east, north] from the reference, or as lat/lon when a
    position is far from it (or there is no reference)."""

    def __init__(self, plan: Plan, ref: Any) -> None:
        self.ref = ref
        self.local = ref is not None and all(
            math.hypot(*geodetic_to_local(lat, lon, ref)) < AT_LIMIT_M
            for lat, lon in _all_positions(plan))

    def at(self, lat: float, lon: float) -> dict:
        if math.isnan(lat) or math.isnan(lon):
            return {}
        if self.local:
            east, north = geodetic_to_local(lat, lon, self.ref)
            return {"at": _FlowList([_tidy(round(east, AT_DECIMALS)),
                                     _tidy(round(north, AT_DECIMALS))])}
        return {"lat": _tidy(lat), "lon": _tidy(lon)}


def _all_positions(plan: Plan) -> list[tuple[float, float]]:
    out = []
    for it in plan.items:
        lat, lon = getattr(it, "lat", math.nan), getattr(it, "lon", math.nan)
        if not (math.isnan(lat) or math.isnan(lon)):
            out.append((lat, lon))
    out += [v for p in plan.fence.polygons for v in p.vertices]
    out += [(c.lat, c.lon) for c in plan.fence.circles]
    out += [(r.lat, r.lon) for r in plan.rally]
    return out


def _put(body: dict, key: str, value: float, default: float) -> None:
    same = (math.isnan(value) and math.isnan(default)) or value == default
    if not same:
        body[key] = _tidy(value)


def _alt(body: dict, frame: int, alt: float, default: float) -> None:
    if frame in RELATIVE_FRAMES and alt < 0:
        body["depth"] = _tidy(-alt)
    else:
        _put(body, "alt", alt, default)


def _yaml_body(item: MissionItem, places: _Places) -> tuple[str, Any]:
    if isinstance(item, Waypoint):
        body = places.at(item.lat, item.lon)
        _alt(body, item.frame, item.alt_m, 0.0)
        for key, value, default in (("hold", item.hold_s, 0.0), ("accept", item.acceptance_m,
                                    0.0), ("pass", item.pass_m, 0.0),
                                    ("yaw", item.yaw_deg, math.nan), ("frame", item.frame, 6)):
            _put(body, key, value, default)
        return "waypoint", body
    if isinstance(item, Takeoff):
        body = {"alt": _tidy(item.alt_m), **places.at(item.lat, item.lon)}
        for key, value, default in (("pitch", item.pitch_deg, 0.0),
                                    ("yaw", item.yaw_deg, math.nan), ("frame", item.frame, 6)):
            _put(body, key, value, default)
        return "takeoff", body
    if isinstance(item, Land):
        body = places.at(item.lat, item.lon)
        _alt(body, item.frame, item.alt_m, 0.0)
        for key, value, default in (("abort_alt", item.abort_alt_m, 0.0),
                                    ("mode", item.land_mode, 0.0),
                                    ("yaw", item.yaw_deg, math.nan), ("frame", item.frame, 6)):
            _put(body, key, value, default)
        return "land", body
    if isinstance(item, Hold):
        body = {"seconds": _tidy(item.seconds), **places.at(item.lat, item.lon)}
        _alt(body, item.frame, item.alt_m, math.nan)
        for key, value, default in (("radius", item.radius_m, 0.0),
                                    ("xtrack", item.xtrack, 0.0), ("frame", item.frame, 6)):
            _put(body, key, value, default)
        return "hold", body
    if isinstance(item, ReturnHome):
        body = {}
        _put(body, "frame", item.frame, 2)
        return "return_home", body
    if isinstance(item, ChangeSpeed):
        body = {"speed": _tidy(item.speed_mps)}
        for key, value, default in (("type", item.speed_type, 1.0),
                                    ("throttle", item.throttle_pct, -1.0),
                                    ("frame", item.frame, 2)):
            _put(body, key, value, default)
        return "change_speed", body
    if isinstance(item, Jump):
        body = {"to": item.target, "repeat": item.repeat}
        _put(body, "frame", item.frame, 2)
        return "jump", body
    if isinstance(item, SetDomain):
        if item.frame == 2:
            return "set_domain", item.target.value
        return "set_domain", {"to": item.target.value, "frame": item.frame}
    it = item.item  # RawItem
    body = {"command": it.command, "frame": it.frame,
            "params": _FlowList(_tidy(v) for v in (it.param1, it.param2, it.param3, it.param4,
                                                   float(_xy_float(it.x, it.frame)),
                                                   float(_xy_float(it.y, it.frame)), it.z))}
    _put(body, "autocontinue", it.autocontinue, 1)
    return "raw", body


def yaml_text(plan: Plan, path: Path | str = "<yaml>") -> str:
    ref: Any = plan.home
    if ref is None:
        try:
            ref = _world_origin(plan.world, _Src(path, ""), _LDict(), path)
        except MissionFileError:
            ref = None
    places = _Places(plan, ref)
    counts: dict[str, int] = {}
    for it in plan.items:
        counts[it.name] = counts.get(it.name, 0) + 1
    names = {i: it.name for i, it in enumerate(plan.items) if it.name and counts[it.name] == 1}
    doc: dict[str, Any] = {}
    if plan.name:
        doc["name"] = plan.name
    if plan.world:
        doc["world"] = plan.world
    if plan.home is not None:
        h = plan.home
        doc["home"] = _Flow(lat=_tidy(h.lat), lon=_tidy(h.lon), alt=_tidy(h.alt_amsl_m))
    items = []
    for item in plan.items:
        kind, body = _yaml_body(item, places)
        if isinstance(item, Jump) and item.target in names:
            body["to"] = names[item.target]
        entry: dict[str, Any] = {kind: _Flow(body) if isinstance(body, dict) else body}
        if item.name:
            entry["name"] = item.name
        if item.domain is not None:
            entry["domain"] = item.domain.value
        items.append(entry)
    doc["items"] = items
    fence = []
    for poly in plan.fence.polygons:
        mode = "inclusion" if poly.inclusion else "exclusion"
        if places.local:
            vertices = [places.at(lat, lon)["at"] for lat, lon in poly.vertices]
            fence.append(_Flow({mode: "polygon", "at": _FlowList(vertices)}))
        else:
            fence.append(_Flow({mode: "polygon", "latlon": _FlowList(
                _FlowList([_tidy(a), _tidy(b)]) for a, b in poly.vertices)}))
    for c in plan.fence.circles:
        mode = "inclusion" if c.inclusion else "exclusion"
        where = places.at(c.lat, c.lon)
        if "at" in where:
            where = {"center": where["at"]}
        fence.append(_Flow({mode: "circle", **where, "radius": _tidy(c.radius_m)}))
    if fence:
        doc["fence"] = fence
    if plan.rally:
        doc["rally"] = [_Flow({**places.at(r.lat, r.lon), "alt": _tidy(r.alt_m)})
                        for r in plan.rally]
    if plan.current != 0:
        doc["current"] = plan.current
    if plan.cruise_speed_mps is not None:
        doc["cruise_speed"] = _tidy(plan.cruise_speed_mps)
    if plan.hover_speed_mps is not None:
        doc["hover_speed"] = _tidy(plan.hover_speed_mps)
    return yaml.dump(doc, Dumper=_Dumper, sort_keys=False, width=100, allow_unicode=True)


__all__ = ["CMD_SET_DOMAIN", "MissionFileError", "convert", "holds_fence", "kind_of", "load",
           "plan_text", "read_plan_text", "read_wpl_text", "read_yaml_text", "save",
           "wpl_text", "yaml_text"]
