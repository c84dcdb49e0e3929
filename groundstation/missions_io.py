"""Item-level access to mission files, kept for callers that work with MISSION_ITEM_INT lists.

The formats themselves live in `missions.formats` (QGC `.plan`, WPL 110 `.waypoints`/`.txt`,
`.mission.yaml`); this module reads and writes their MISSION, FENCE and RALLY lists as
`groundstation.protocols.missions.Item`s. New code should use `missions.formats.load/save`
and the typed `missions.model.Plan`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from groundstation.protocols.missions import MISSION, Item
from missions import formats
from missions.formats import MissionFileError
from missions.model import Home
from missions.model import Plan as TypedPlan

__all__ = ["MissionFileError", "Plan", "read_mission", "read_plan", "write_mission",
           "write_plan"]


@dataclass
class Plan:
    """A plan file's three lists as MISSION_ITEM_INT items."""

    mission: list[Item] = field(default_factory=list)
    fence: list[Item] = field(default_factory=list)
    rally: list[Item] = field(default_factory=list)
    home: tuple[float, float, float] | None = None  # lat, lon, alt AMSL
    cruise_speed: float = 15.0
    hover_speed: float = 5.0


def read_mission(path: Path | str) -> list[Item]:
    """The MISSION items of any mission file."""
    return formats.load(path).mission_items()


def write_mission(path: Path | str, items: list[Item]) -> None:
    """Write MISSION items (no fence, no rally) in the format the suffix names."""
    write_plan(path, Plan(mission=list(items)))


def read_plan(path: Path | str) -> Plan:
    plan = formats.load(path)
    home = plan.home
    return Plan(plan.mission_items(), plan.fence_items(), plan.rally_items(),
                None if home is None else (home.lat, home.lon, home.alt_amsl_m),
                plan.cruise_speed_mps or 15.0, plan.hover_speed_mps or 5.0)


def write_plan(path: Path | str, plan: Plan) -> None:
    for it in plan.mission:
        if it.mission_type != MISSION:
            raise MissionFileError(path, "mission items only may go in the mission list "
                                         f"(mission_type {it.mission_type})", item=it.seq)
    try:
        typed = TypedPlan.from_items(plan.mission, plan.fence, plan.rally,
                                     None if plan.home is None else Home(*plan.home))
    except ValueError as exc:
        raise MissionFileError(path, str(exc)) from None
    typed.cruise_speed_mps, typed.hover_speed_mps = plan.cruise_speed, plan.hover_speed
    formats.save(typed, path)
