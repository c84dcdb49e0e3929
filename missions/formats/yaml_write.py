"""The `.mission.yaml` writer: positions as `at: [east, north]` metres from home (or the world's
origin), or as lat/lon when a position is far from it; whole numbers as ints, defaults left
out, the fields of an item on one line (its name and domain on their own).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import yaml

from missions.formats.fields import _xy_float
from missions.formats.located import MissionFileError, _LDict, _Src
from missions.formats.yaml_read import _world_origin
from missions.model import (
    RELATIVE_FRAMES,
    ChangeSpeed,
    Hold,
    Jump,
    Land,
    MissionItem,
    Plan,
    ReturnHome,
    SetDomain,
    Takeoff,
    Waypoint,
    geodetic_to_local,
)

AT_LIMIT_M = 50_000.0  # beyond this from the reference the YAML writer uses lat/lon
AT_DECIMALS = 4  # 0.1 mm: reads back to the same 1e-7 degree integers below 89 deg latitude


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
