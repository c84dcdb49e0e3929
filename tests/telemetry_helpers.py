"""Helpers of the recorder tests: the emulated firmware's real frames, decoded by pymavlink
and wrapped as the link wraps them (`Message.from_pymavlink`), recorded and read back."""

from __future__ import annotations

import functools
import io
import json
import math
from pathlib import Path
from typing import Any

import jsonschema
from mcap.reader import make_reader

from groundstation.dialect import mavlink
from groundstation.link.messages import Message
from groundstation.telemetry.recorder import McapRecorder
from sim_backend.firmware.runtime import Firmware

M = mavlink
ROOT = Path(__file__).resolve().parents[1]
UNIX0 = 1_700_000_000_000_000_000  # the injected wall clock
LINK0 = 5_000_000_000  # link clock of the first message
EXTRA_TYPES = {"STATUSTEXT", "COMMAND_ACK", "PARAM_VALUE", "MISSION_ITEM_INT",
               "AUTOPILOT_VERSION", "AVAILABLE_MODES"}


def parse_frames(parser, data: bytes, t_ns: int) -> list[tuple[Any, Message]]:
    out = []
    for m in parser.parse_buffer(data) or []:
        if m.get_type() != "BAD_DATA":
            out.append((m, Message.from_pymavlink(m, t_ns)))
    return out


@functools.cache
def firmware_traffic() -> list[tuple[Any, Message]]:
    """Twelve simulated seconds of the firmware's telemetry, plus answers to requests."""
    fw = Firmware()
    gcs = M.MAVLink(None, srcSystem=255, srcComponent=190)
    rx = M.MAVLink(None)
    rx.robust_parsing = True
    out: list[tuple[Any, Message]] = []
    for i in range(600):
        t = LINK0 + i * 20_000_000
        if i == 100:
            for msg_id in (M.MAVLINK_MSG_ID_AUTOPILOT_VERSION, M.MAVLINK_MSG_ID_AVAILABLE_MODES):
                fw.receive(gcs.command_long_encode(1, 1, M.MAV_CMD_REQUEST_MESSAGE, 0, msg_id,
                                                   0, 0, 0, 0, 0, 0).pack(gcs))
        if i == 200:
            fw.receive(gcs.param_request_read_encode(1, 1, b"", 0).pack(gcs))
            fw.receive(gcs.param_set_encode(1, 1, b"NO_SUCH_PARAM", 1.0,
                                            M.MAV_PARAM_TYPE_REAL32).pack(gcs))
        if i == 300:
            for severity in range(8):
                fw.say(severity, f"severity {severity}")
            fw.say(M.MAV_SEVERITY_NOTICE, "a long text " * 10)
            fw.send(fw.mav.mission_item_int_encode(
                255, 190, 0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_WAYPOINT, 0, 1,
                0, 0, 0, math.nan, 230480000, 1134010000, 10.0, M.MAV_MISSION_TYPE_MISSION))
        fw.step()
        out.extend(parse_frames(rx, fw.take_output(), t))
    return out


def record_all(items: list[tuple[Any, Message]], stream: io.BytesIO | None = None,
            **kw: Any) -> io.BytesIO:
    stream = stream if stream is not None else io.BytesIO()
    rec = McapRecorder(stream, clock_unix_ns=lambda: UNIX0, flush_interval_s=None, **kw)
    for _, msg in items:
        rec.record(msg)
    rec.close()
    assert rec.error is None and rec.dropped == 0
    stream.seek(0)
    return stream


def read_messages(stream: io.BytesIO) -> list[tuple[Any, Any, Any]]:
    stream.seek(0)
    return list(make_reader(stream, decoder_factories=[]).iter_messages(log_time_order=False))


_validators: dict[bytes, jsonschema.Draft7Validator] = {}


def validate(schema_data: bytes, obj: Any) -> None:
    validator = _validators.get(schema_data)
    if validator is None:
        schema = json.loads(schema_data)
        jsonschema.Draft7Validator.check_schema(schema)
        validator = _validators[schema_data] = jsonschema.Draft7Validator(schema)
    validator.validate(obj)


def plain(value: Any) -> Any:
    """A decoded field as it must come back from JSON (NaN and infinities as null)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, list):
        return [plain(v) for v in value]
    return value


def foxglove_problems(schema: dict[str, Any], path: str = "") -> list[str]:
    """What Foxglove's JSON-schema parser would reject: a property whose "type" is not one
    string it knows, or a oneOf that is not a list of numeric consts."""
    problems = []
    for name, prop in schema.get("properties", {}).items():
        where = f"{path}.{name}"
        if "oneOf" in prop:
            if not all(isinstance(alt.get("const"), int) for alt in prop["oneOf"]):
                problems.append(where)
            continue
        kind = prop.get("type")
        if kind not in ("boolean", "string", "number", "integer", "object", "array"):
            problems.append(where)
        elif kind == "object":
            problems += foxglove_problems(prop, where)
        elif kind == "array" and prop["items"].get("type") not in (
                "boolean", "string", "number", "integer", "object"):
            problems.append(where)
    return problems

