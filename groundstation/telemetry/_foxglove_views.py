"""The Foxglove views the recorder derives from MAVLink messages, per vehicle:
foxglove.LocationFix from GLOBAL_POSITION_INT, foxglove.FrameTransform from ATTITUDE (at the
last LOCAL_POSITION_NED position) and foxglove.Log from STATUSTEXT (long texts reassembled).

Called by the recorder with its lock held, after the message's own record. The JSON objects
of the location and transform views are kept per vehicle and updated in place (cheaper than
building nested dicts for every message; only ever touched under the lock).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import orjson

from groundstation.dialect import StatusTextAssembler, mavlink
from groundstation.link.messages import Message
from groundstation.telemetry import schemas as S

_ZERO9 = (0.0,) * 9
_CDEG_TO_RAD = math.pi / 18000.0
_cos, _sin = math.cos, math.sin
_orjson_dumps = orjson.dumps  # plain Python values, NaN -> null
_MAX_PENDING_TEXTS = 16
_COMPONENTS = {value: entry.name.removeprefix("MAV_COMP_ID_")
               for value, entry in mavlink.enums.get("MAV_COMPONENT", {}).items()}

# What the views need of the recorder: a named channel (topic, schema name) -> a handle, and
# append(handle, seq, log time, JSON) into the chunk being built.
ChannelFor = Callable[[str, str], Any]
Append = Callable[[Any, int, int, bytes], None]
Derive = Callable[[Message, int], None]


def quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the body-to-NED rotation for ZYX Euler angles (MAVLink ATTITUDE)."""
    cr, sr = _cos(roll * 0.5), _sin(roll * 0.5)
    cp, sp = _cos(pitch * 0.5), _sin(pitch * 0.5)
    cy, sy = _cos(yaw * 0.5), _sin(yaw * 0.5)
    return (sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


def _fix_template() -> dict[str, Any]:
    return {"timestamp": {"sec": 0, "nsec": 0}, "frame_id": "", "latitude": 0.0,
            "longitude": 0.0, "altitude": 0.0, "position_covariance": _ZERO9,
            "position_covariance_type": 0, "velocity": {"x": 0.0, "y": 0.0, "z": 0.0}}


def _transform_template() -> dict[str, Any]:
    return {"timestamp": {"sec": 0, "nsec": 0}, "parent_frame_id": "", "child_frame_id": "",
            "translation": {"x": 0.0, "y": 0.0, "z": 0.0},
            "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


@dataclass(slots=True)
class _Vehicle:
    """The views of one vehicle: channels, last local position, JSON objects."""

    location: Any
    tf: Any
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    fix: dict[str, Any] = field(default_factory=_fix_template)
    transform: dict[str, Any] = field(default_factory=_transform_template)


class FoxgloveViews:
    """The views of every vehicle of one recording (see the module docstring)."""

    def __init__(self, channel_for: ChannelFor, append: Append) -> None:
        self._channel_for = channel_for
        self._append = append
        self._vehicles: dict[int, _Vehicle] = {}
        self._texts = StatusTextAssembler(max_pending=_MAX_PENDING_TEXTS)
        self._derive: dict[str, Derive] = {
            "GLOBAL_POSITION_INT": self.location,
            "STATUSTEXT": self.statustext,
            "ATTITUDE": self.attitude,
            "LOCAL_POSITION_NED": self.local_position,
        }

    def derive_for(self, name: str) -> Derive | None:
        """What to call, with the message and its log time, for messages named `name`."""
        return self._derive.get(name)

    def _vehicle(self, sysid: int) -> _Vehicle:
        vehicle = self._vehicles.get(sysid)
        if vehicle is None:
            vehicle = _Vehicle(
                location=self._channel_for(S.location_topic(sysid), S.LOCATION_SCHEMA),
                tf=self._channel_for(S.tf_topic(sysid), S.TF_SCHEMA))
            body = S.body_frame(sysid)
            vehicle.fix["frame_id"] = body
            vehicle.transform["parent_frame_id"] = S.local_frame(sysid)
            vehicle.transform["child_frame_id"] = body
            self._vehicles[sysid] = vehicle
        return vehicle

    def location(self, msg: Message, t: int) -> None:
        f = msg.fields
        vehicle = self._vehicle(msg.sysid)
        fix = vehicle.fix
        stamp = fix["timestamp"]
        stamp["sec"], stamp["nsec"] = divmod(t, 1_000_000_000)
        fix["latitude"] = f["lat"] / 1e7
        fix["longitude"] = f["lon"] / 1e7
        fix["altitude"] = f["alt"] / 1e3
        velocity = fix["velocity"]
        velocity["x"] = f["vy"] / 100.0  # ENU
        velocity["y"] = f["vx"] / 100.0
        velocity["z"] = -f["vz"] / 100.0
        hdg = f["hdg"]
        if hdg != 65535:
            fix["heading"] = hdg * _CDEG_TO_RAD
        else:
            fix.pop("heading", None)
        self._append(vehicle.location, msg.seq, t, _orjson_dumps(fix))

    def attitude(self, msg: Message, t: int) -> None:
        f = msg.fields
        roll, pitch, yaw = f["roll"], f["pitch"], f["yaw"]
        if not math.isfinite(roll + pitch + yaw):
            return
        vehicle = self._vehicle(msg.sysid)
        transform = vehicle.transform
        stamp = transform["timestamp"]
        stamp["sec"], stamp["nsec"] = divmod(t, 1_000_000_000)
        rotation = transform["rotation"]
        rotation["x"], rotation["y"], rotation["z"], rotation["w"] = quaternion(roll, pitch, yaw)
        translation = transform["translation"]
        translation["x"], translation["y"], translation["z"] = vehicle.position
        self._append(vehicle.tf, msg.seq, t, _orjson_dumps(transform))

    def local_position(self, msg: Message, t: int) -> None:
        f = msg.fields
        xyz = (f["x"], f["y"], f["z"])
        if math.isfinite(xyz[0] + xyz[1] + xyz[2]):
            self._vehicle(msg.sysid).position = xyz

    def statustext(self, msg: Message, t: int) -> None:
        f = msg.fields
        text = self._texts.add((msg.sysid, msg.compid), f["text"], f.get("id", 0) or 0,
                               f.get("chunk_seq", 0))
        if text is None:
            return
        component = _COMPONENTS.get(msg.compid, str(msg.compid))
        sec, nsec = divmod(t, 1_000_000_000)
        self._append(
            self._channel_for(S.log_topic(msg.sysid), S.LOG_SCHEMA), msg.seq, t,
            S.json_bytes({"timestamp": {"sec": sec, "nsec": nsec},
                          "level": S.severity_level(f["severity"]), "message": text,
                          "name": f"sys{msg.sysid}/{component}", "file": "", "line": 0}))
