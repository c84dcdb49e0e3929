"""QGC WPL 110 (`.waypoints`, `.txt`): one tab-separated line per item, as MAVProxy (`wp save`)
and Mission Planner write it. Items are kept exactly, the ArduPilot home item 0 included. A
`# comment` line before an item is MAVProxy's waypoint comment and holds the item's name.
Params are written with Python's repr (so they read back as the same number), lat/lon with 7
decimals.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

from groundstation.protocols.mission_raw import Item, xy_scale
from missions.formats.fields import _xy_int
from missions.formats.located import MissionFileError
from missions.model import Plan

WPL_HEADER = "QGC WPL 110"


def _num(value: float) -> str:
    """A float as text that reads back as the same float ('nan' included)."""
    return repr(float(value))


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
