"""Cross-domain mission plans: the typed model, file formats, validation and scripting."""

from missions.formats import MissionFileError, convert, load, save
from missions.model import (
    CMD_SET_DOMAIN,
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
    infer_domains,
    item_from_mavlink,
    leg_domains,
    local_to_geodetic,
)

__all__ = [
    "CMD_SET_DOMAIN", "ChangeSpeed", "Domain", "Fence", "FenceCircle", "FencePolygon", "Hold",
    "Home", "Jump", "Land", "MissionFileError", "MissionItem", "Plan", "RallyPoint", "RawItem",
    "ReturnHome", "SetDomain", "Takeoff", "Waypoint", "convert", "geodetic_to_local",
    "infer_domains", "item_from_mavlink", "leg_domains", "load", "local_to_geodetic", "save",
]
