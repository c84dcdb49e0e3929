"""The human-editable `.mission.yaml`, read: positions as `at: [east, north]` metres from home
(default: the world's origin) or `lat:`/`lon:`; depth as positive metres; domains and names by
word; a jump's target by index or by item name.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import Any

import yaml

from groundstation.protocols.mission_raw import MISSION, Item
from missions.formats.fields import _domain, _number, _xy_int
from missions.formats.located import MissionFileError, _LDict, _Src, _YamlLoader
from missions.model import (
    ChangeSpeed,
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
    local_to_geodetic,
)
from sim_backend.world import WorldError, get_world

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
