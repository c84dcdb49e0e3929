"""The section-6 experiments, each a module with SETTINGS, PAPER and run(settings) -> Result."""

from __future__ import annotations

import importlib
from collections.abc import Mapping
from types import ModuleType

from sim_backend.scenarios.base import Result, SettingError, resolve
from sim_backend.world import World

SCENARIOS: dict[str, str] = {
    "land-cruise": "land_cruise",
    "air-square": "air_square",
    "depth-hold": "depth_hold",
    "underwater-attitude": "underwater_attitude",
    "water-air": "water_air",
    "land-air": "land_air",
    "field-mission": "field_mission",
    "thrust-curves": "thrust_curves",
}


class UnknownScenario(KeyError):
    def __str__(self) -> str:
        return f"unknown scenario {self.args[0]!r} (known: {', '.join(SCENARIOS)})"


def scenario_module(name: str) -> ModuleType:
    if name not in SCENARIOS:
        raise UnknownScenario(name)
    # by name, so that only the scenario asked for is loaded
    return importlib.import_module(f"sim_backend.scenarios.{SCENARIOS[name]}")


def run_scenario(name: str, settings: Mapping[str, str | float] | None = None,
                 world: World | None = None) -> Result:
    """Run a scenario in the default lake world, or in `world` (its coordinates are the lake's:
    a world for a scenario needs land and water where the scenario goes)."""
    mod = scenario_module(name)
    resolved = resolve(mod.SETTINGS, settings or {})
    return mod.run(resolved, world)


__all__ = ["SCENARIOS", "Result", "SettingError", "UnknownScenario", "run_scenario",
           "scenario_module"]
