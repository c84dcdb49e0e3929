"""The firmware's control modes: PX4's custom_mode layout with the domain in the low 16 bits.

The layout (main mode, AUTO sub mode, domain, transition flag) is the dialect's
(groundstation/dialect/wukong.xml, encoded by `groundstation.dialect.encode_custom_mode`).
PX4-aware tools read the high bytes as usual. Each domain offers its own list of modes, named
for the operator and announced through the standard modes protocol (AVAILABLE_MODES).
"""

from __future__ import annotations

from dataclasses import dataclass

from groundstation.dialect import Domain, mavlink

# PX4 main modes and AUTO sub-modes.
MANUAL = mavlink.WUKONG_PX4_MAIN_MODE_MANUAL
ALTCTL = mavlink.WUKONG_PX4_MAIN_MODE_ALTCTL
POSCTL = mavlink.WUKONG_PX4_MAIN_MODE_POSCTL
AUTO = mavlink.WUKONG_PX4_MAIN_MODE_AUTO
ACRO = mavlink.WUKONG_PX4_MAIN_MODE_ACRO
OFFBOARD = mavlink.WUKONG_PX4_MAIN_MODE_OFFBOARD
STABILIZED = mavlink.WUKONG_PX4_MAIN_MODE_STABILIZED
AUTO_READY = mavlink.WUKONG_PX4_AUTO_MODE_READY
AUTO_TAKEOFF = mavlink.WUKONG_PX4_AUTO_MODE_TAKEOFF
AUTO_LOITER = mavlink.WUKONG_PX4_AUTO_MODE_LOITER
AUTO_MISSION = mavlink.WUKONG_PX4_AUTO_MODE_MISSION
AUTO_RTL = mavlink.WUKONG_PX4_AUTO_MODE_RTL
AUTO_LAND = mavlink.WUKONG_PX4_AUTO_MODE_LAND


@dataclass(frozen=True)
class Mode:
    name: str
    main: int
    sub: int = 0
    standard: int = mavlink.MAV_STANDARD_MODE_NON_STANDARD
    selectable: bool = True

    @property
    def key(self) -> tuple[int, int]:
        return self.main, self.sub


_STD = mavlink
MODES: dict[Domain, tuple[Mode, ...]] = {
    Domain.AIR: (
        Mode("Air Stabilized", STABILIZED),
        Mode("Air Altitude", ALTCTL, 0, _STD.MAV_STANDARD_MODE_ALTITUDE_HOLD),
        Mode("Air Position", POSCTL, 0, _STD.MAV_STANDARD_MODE_POSITION_HOLD),
        Mode("Air Hold", AUTO, AUTO_LOITER),
        Mode("Air Mission", AUTO, AUTO_MISSION, _STD.MAV_STANDARD_MODE_MISSION),
        Mode("Air Takeoff", AUTO, AUTO_TAKEOFF, _STD.MAV_STANDARD_MODE_TAKEOFF),
        Mode("Air Land", AUTO, AUTO_LAND, _STD.MAV_STANDARD_MODE_LAND),
        Mode("Air Return", AUTO, AUTO_RTL, _STD.MAV_STANDARD_MODE_SAFE_RECOVERY),
    ),
    Domain.LAND: (
        Mode("Land Manual", MANUAL),
        Mode("Land Hold", AUTO, AUTO_LOITER),
        Mode("Land Mission", AUTO, AUTO_MISSION, _STD.MAV_STANDARD_MODE_MISSION),
        Mode("Land Return", AUTO, AUTO_RTL, _STD.MAV_STANDARD_MODE_SAFE_RECOVERY),
    ),
    Domain.UNDERWATER: (
        Mode("Underwater Stabilized", STABILIZED),
        Mode("Underwater Depth Hold", ALTCTL, 0, _STD.MAV_STANDARD_MODE_ALTITUDE_HOLD),
        Mode("Underwater Hold", AUTO, AUTO_LOITER),
        Mode("Underwater Mission", AUTO, AUTO_MISSION, _STD.MAV_STANDARD_MODE_MISSION),
        Mode("Underwater Return", AUTO, AUTO_RTL, _STD.MAV_STANDARD_MODE_SAFE_RECOVERY),
    ),
    Domain.SURFACE: (
        Mode("Surface Manual", MANUAL),
        Mode("Surface Hold", AUTO, AUTO_LOITER),
        Mode("Surface Mission", AUTO, AUTO_MISSION, _STD.MAV_STANDARD_MODE_MISSION),
        Mode("Surface Return", AUTO, AUTO_RTL, _STD.MAV_STANDARD_MODE_SAFE_RECOVERY),
    ),
}

# The mode each domain starts in after a transition.
DEFAULT_MODE: dict[Domain, tuple[int, int]] = {
    Domain.AIR: (AUTO, AUTO_LOITER),
    Domain.LAND: (AUTO, AUTO_LOITER),
    Domain.UNDERWATER: (ALTCTL, 0),
    Domain.SURFACE: (AUTO, AUTO_LOITER),
}


def find_mode(domain: Domain, main: int, sub: int) -> Mode | None:
    for mode in MODES[domain]:
        if mode.main == main and (mode.sub == sub or (main != AUTO and sub == 0)):
            return mode
    return None


def mode_for_standard(domain: Domain, standard: int) -> Mode | None:
    for mode in MODES[domain]:
        if mode.standard == standard and standard != mavlink.MAV_STANDARD_MODE_NON_STANDARD:
            return mode
    return None
