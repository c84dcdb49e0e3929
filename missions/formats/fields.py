"""Item fields the formats share: x/y as MISSION_ITEM_INT integers and back, a domain by word,
a number with an error naming where it is.
"""

from __future__ import annotations

import math
from typing import Any

from groundstation.dialect import Domain
from groundstation.protocols.mission_raw import xy_scale
from missions.formats.located import _Src
from missions.items import round_half_away


def _xy_int(value: float, frame: int) -> int:
    """A .plan/WPL x or y (degrees, metres or a plain number) as MISSION_ITEM_INT's integer."""
    if math.isnan(value):
        return 0
    scale = xy_scale(frame)
    return int(value) if scale == 1.0 else round_half_away(value * scale)


def _xy_float(value: int, frame: int) -> float | int:
    scale = xy_scale(frame)
    return value if scale == 1.0 else value / scale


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


def _number(value: Any, src: _Src, node: Any, key: str | None, field: str, *,
            item: int | None = None, null: float | None = None) -> float:
    """A JSON number; QGC writes NaN ("unused") as null."""
    if value is None and null is not None:
        return null
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise src.error(f"must be a number, got {value!r}", node, key, item=item, field=field)
    return float(value)
