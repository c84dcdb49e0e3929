"""The MCAP recorder's layout (docs/mcap-layout.md): topics, schemas and values, the Foxglove
views, operator actions, truth, metadata and attachments, odd values, and the bytes
themselves."""

from __future__ import annotations

import base64
import hashlib
import io
import json
import math
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from mcap.reader import make_reader
from telemetry_helpers import (
    EXTRA_TYPES,
    LINK0,
    UNIX0,
    M,
    firmware_traffic,
    foxglove_problems,
    parse_frames,
    plain,
    read_messages,
    record_all,
    validate,
)

from groundstation.link.messages import Message
from groundstation.telemetry import recorder as recorder_module
from groundstation.telemetry import schemas as S
from groundstation.telemetry.recorder import McapRecorder, quaternion


@pytest.fixture(scope="module")
def traffic() -> list[tuple[Any, Message]]:
    """Twelve simulated seconds of the firmware's telemetry, plus answers to requests."""
    return firmware_traffic()


# ---------------------------------------------------------------------------- layout
def test_round_trip_topics_schemas_and_values(traffic):
    names = {m.name for _, m in traffic}
    assert names >= EXTRA_TYPES, EXTRA_TYPES - names
    assert {"HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT", "SYS_STATUS", "BATTERY_STATUS",
            "GPS_RAW_INT", "LOCAL_POSITION_NED", "VFR_HUD", "SCALED_PRESSURE",
            "EXTENDED_SYS_STATE", "SERVO_OUTPUT_RAW", "HOME_POSITION"} <= names
    stream = record_all(traffic)
    reader = make_reader(stream, decoder_factories=[])
    summary = reader.get_summary()
    assert summary is not None and summary.statistics is not None
    topics = {ch.topic: ch for ch in summary.channels.values()}
    for name in names:
        ch = topics[f"/mavlink/1/1/{name}"]
        assert ch.message_encoding == "json"
        schema = summary.schemas[ch.schema_id]
        assert (schema.name, schema.encoding) == (f"mavlink.{name}", "jsonschema")
    assert summary.schemas[topics["/mavlink/raw"].schema_id].name == "mavlink.RawFrame"
    for topic, schema_name in (("/vehicle/1/location", "foxglove.LocationFix"),
                               ("/vehicle/1/log", "foxglove.Log"),
                               ("/vehicle/1/tf", "foxglove.FrameTransform")):
        assert summary.schemas[topics[topic].schema_id].name == schema_name

    offset = UNIX0 - traffic[0][1].time_ns
    mav_msgs = iter(m for _, m in traffic)
    raw_msgs = iter(m for _, m in traffic)
    count = 0
    for schema, channel, message in read_messages(stream):
        count += 1
        obj = json.loads(message.data)
        validate(schema.data, obj)
        if channel.topic == "/mavlink/raw":
            src = next(raw_msgs)
            assert base64.b64decode(obj["frame_b64"]) == src.raw
            assert (obj["sysid"], obj["compid"], obj["msg_id"]) == (src.sysid, src.compid,
                                                                    src.msg_id)
        elif channel.topic.startswith("/mavlink/"):
            src = next(mav_msgs)
            assert channel.topic == f"/mavlink/{src.sysid}/{src.compid}/{src.name}"
            assert obj.pop("_time_ns") == src.time_ns
            assert obj == {k: plain(v) for k, v in src.fields.items()}
            assert message.log_time == message.publish_time == src.time_ns + offset
            assert message.sequence == src.seq
    assert next(mav_msgs, None) is None and next(raw_msgs, None) is None
    assert count == summary.statistics.message_count


def test_every_dialect_message_validates_against_its_schema():
    """All 217 message types of the Wukong dialect (those of development.xml), at both ends
    of every C type (ints at max and min, floats NaN and -inf, strings full and empty),
    validate; and every schema is one Foxglove can parse."""
    mav = M.MAVLink(None, srcSystem=7, srcComponent=42)
    rx = M.MAVLink(None)
    items = []
    for variant in ("max", "min"):
        for cls in M.mavlink_map.values():
            lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
            args = []
            for name, ctype in zip(cls.fieldnames, cls.fieldtypes, strict=True):
                if ctype == "char":
                    value: Any = b"z" * (lengths[name] or 1) if variant == "max" else b""
                elif ctype in ("float", "double"):
                    value = math.nan if variant == "max" else -math.inf
                else:
                    value = S.INT_RANGES[ctype][variant == "max"]
                if lengths[name] and ctype != "char":
                    value = [value] * lengths[name]
                args.append(value)
            items += parse_frames(rx, cls(*args).pack(mav), LINK0)
    assert len(items) == 2 * len(M.mavlink_map)
    seen = set()
    for schema, channel, message in read_messages(record_all(items)):
        validate(schema.data, json.loads(message.data))
        seen.add(channel.topic)
    assert len(seen) >= len(M.mavlink_map)
    for name in list(M.mavlink_map.values()):
        schema = S.mavlink_schema(name.msgname)
        assert foxglove_problems(schema) == [], name.msgname
    for schema in S.FIXED_SCHEMAS.values():
        assert foxglove_problems(schema) == []


def test_schema_carries_types_units_and_enums():
    schema = S.mavlink_schema("GLOBAL_POSITION_INT")
    lat = schema["properties"]["lat"]
    assert (lat["type"], lat["minimum"], lat["maximum"]) == ("integer", -(2**31), 2**31 - 1)
    assert "degE7" in lat["description"] and lat["x-units"] == "degE7"
    status = S.mavlink_schema("STATUSTEXT")["properties"]
    assert status["text"]["type"] == "string" and "char[50]" in status["text"]["description"]
    assert status["severity"]["x-enum"]["4"] == "MAV_SEVERITY_WARNING"
    battery = S.mavlink_schema("BATTERY_STATUS")["properties"]["voltages"]
    assert battery["type"] == "array" and battery["maxItems"] == 10
    assert battery["items"]["maximum"] == 65535 and "mV" in battery["description"]
    heartbeat = S.mavlink_schema("HEARTBEAT")["properties"]["base_mode"]
    assert heartbeat["x-bitmask"] is True and heartbeat["x-enum"]["128"].endswith("ARMED")
    roll = S.mavlink_schema("ATTITUDE")["properties"]["roll"]
    assert roll["type"] == "number" and "rad" in roll["description"]
    validator = jsonschema.Draft7Validator(S.mavlink_schema("ATTITUDE"))
    assert validator.is_valid({**dict.fromkeys(M.MAVLink_attitude_message.fieldnames, None),
                               "time_boot_ms": 1})
    assert not validator.is_valid({**dict.fromkeys(M.MAVLink_attitude_message.fieldnames, 0),
                                   "roll": "x"})


# ---------------------------------------------------------------------------- Foxglove
def test_foxglove_views(traffic):
    by_topic: dict[str, list[tuple[Any, Any]]] = {}
    for _schema, channel, message in read_messages(record_all(traffic)):
        by_topic.setdefault(channel.topic, []).append((json.loads(message.data), message))
    offset = UNIX0 - traffic[0][1].time_ns

    positions = [m for _, m in traffic if m.name == "GLOBAL_POSITION_INT"]
    fixes = by_topic["/vehicle/1/location"]
    assert len(fixes) == len(positions)
    for (fix, message), src in zip(fixes, positions, strict=True):
        f = src.fields
        assert fix["latitude"] == pytest.approx(f["lat"] / 1e7)
        assert fix["longitude"] == pytest.approx(f["lon"] / 1e7)
        assert fix["altitude"] == pytest.approx(f["alt"] / 1e3)
        assert fix["frame_id"] == "sys1/base_frd"
        t = src.time_ns + offset
        assert fix["timestamp"] == {"sec": t // 10**9, "nsec": t % 10**9} and message.log_time == t
    assert abs(fixes[0][0]["latitude"] - 23.048) < 1e-3  # the lake world's home

    logs = [obj for obj, _ in by_topic["/vehicle/1/log"]]
    levels = {obj["message"]: obj["level"] for obj in logs}
    assert [levels[f"severity {s}"] for s in range(8)] == [5, 5, 5, 4, 3, 2, 2, 1]
    assert ("a long text " * 10).rstrip() in {obj["message"].rstrip() for obj in logs}
    assert any("NO_SUCH_PARAM" in obj["message"] for obj in logs)
    assert all(obj["name"] == "sys1/AUTOPILOT1" for obj in logs)

    attitudes = [m for _, m in traffic if m.name == "ATTITUDE"]
    transforms = by_topic["/vehicle/1/tf"]
    assert len(transforms) == len(attitudes)
    last_local = None
    tf_iter = iter(transforms)
    for _, src in traffic:
        if src.name == "LOCAL_POSITION_NED":
            last_local = src.fields
        elif src.name == "ATTITUDE":
            tf, _ = next(tf_iter)
            x, y, z, w = quaternion(src["roll"], src["pitch"], src["yaw"])
            assert tf["rotation"] == pytest.approx({"x": x, "y": y, "z": z, "w": w})
            expected = ({"x": last_local["x"], "y": last_local["y"], "z": last_local["z"]}
                        if last_local else {"x": 0.0, "y": 0.0, "z": 0.0})
            assert tf["translation"] == pytest.approx(expected)
            assert (tf["parent_frame_id"], tf["child_frame_id"]) == ("sys1/local_ned",
                                                                     "sys1/base_frd")


def test_quaternion_matches_rotation_convention():
    x, y, z, w = quaternion(0.0, 0.0, math.pi / 2)  # yaw east
    assert (x, y, z, w) == pytest.approx((0.0, 0.0, math.sqrt(0.5), math.sqrt(0.5)))
    x, y, z, w = quaternion(0.3, -0.2, 1.1)
    assert x * x + y * y + z * z + w * w == pytest.approx(1.0)


# ---------------------------------------------------------------------------- other records
def test_actions_truth_metadata_and_attachments(traffic):
    stream = io.BytesIO()
    clock = iter(range(UNIX0, UNIX0 + 10**12, 1000))
    rec = McapRecorder(stream, clock_unix_ns=lambda: next(clock), flush_interval_s=None)
    rec.set_vehicle_info({"autopilot": "MAV_AUTOPILOT_PX4", "type": "MAV_TYPE_QUADROTOR"})
    for _, msg in traffic[:50]:
        rec.record(msg)
    rec.flush()
    rec.set_vehicle_info({"firmware_version": "1.15.0"})  # an update
    rec.set_parameters({"COM_DL_LOSS_T": 10.0, "MPC_XY_VEL_MAX": 4.86})
    rec.set_parameters({"COM_DL_LOSS_T": 10.0})  # no change: no new record
    rec.record_action("set_domain", {"domain": "AIR"}, ok=False, result="MAV_RESULT_DENIED",
                      reason="above 0.5 m")
    rec.record_truth(traffic[40][1].time_ns, {"north": 1.5, "east": -2.0, "down": math.nan,
                                              "vn": 0.1, "ve": 0.0, "vd": 0.0, "roll": 0.0,
                                              "pitch": 0.0, "yaw": 1.0, "domain": 1,
                                              "power_w": 27.4})
    plan = json.dumps({"fileType": "Plan", "mission": {"items": []}}).encode()
    rec.add_attachment("mission-0003.plan", "application/vnd.qgroundcontrol.plan+json", plan)
    rec.close()
    stream.seek(0)
    reader = make_reader(stream, decoder_factories=[])
    msgs = {ch.topic: (schema, json.loads(m.data), m) for schema, ch, m in reader.iter_messages()}
    schema, action, _ = msgs["/gcs/actions"]
    assert schema.name == "wukong.OperatorAction"
    validate(schema.data, action)
    assert action == {"action": "set_domain", "args": {"domain": "AIR"}, "ok": False,
                      "result": "MAV_RESULT_DENIED", "reason": "above 0.5 m"}
    schema, truth, message = msgs["/sim/truth"]
    assert schema.name == "wukong.SimTruth"
    validate(schema.data, truth)
    assert truth["down"] is None and truth["power_w"] == 27.4
    first = traffic[0][1].time_ns
    assert traffic[40][1].time_ns > first
    assert message.log_time == traffic[40][1].time_ns - first + UNIX0  # the link's time base
    metadata = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
    names = [name for name, _ in metadata]
    assert names.count("vehicle") == 2 and names.count("parameters") == 1
    vehicle = [values for name, values in metadata if name == "vehicle"][-1]
    assert vehicle == {"autopilot": "MAV_AUTOPILOT_PX4", "type": "MAV_TYPE_QUADROTOR",
                       "firmware_version": "1.15.0"}
    params = dict(metadata)["parameters"]
    assert {k: float(v) for k, v in params.items()} == {"COM_DL_LOSS_T": 10.0,
                                                       "MPC_XY_VEL_MAX": 4.86}
    recording = dict(metadata)["recording"]
    assert int(recording["start_unix_ns"]) - int(recording["start_link_ns"]) == int(
        recording["offset_ns"])
    attachments = list(reader.iter_attachments())
    assert [(a.name, a.data) for a in attachments] == [("mission-0003.plan", plan)]


def test_odd_values_never_raise():
    stream = io.BytesIO()
    rec = McapRecorder(stream, flush_interval_s=None)
    odd = Message("NAMED_VALUE_INT", 252, 1, 1, 0, LINK0, b"\xfd\x00", ("name", "value", "x"),
                  (b"bytes\xff", 3, object()))
    rec.record(odd)
    broken = Message("HEARTBEAT", 0, 1, 1, 0, -(10**30), b"", ("type",), (1,))
    rec.record(broken)  # a time no MCAP record can hold: skipped, counted
    rec.record(Message("NO_FIELDS", 60000, 1, 1, 0, LINK0, b"", (), ()))
    rec.record_action("upload", {"path": Path("/tmp/x.plan"), "items": {1, 2}}, ok=True)
    rec.close()
    assert rec.error is None and rec.dropped == 1
    stream.seek(0)
    decoded = {ch.topic: json.loads(m.data) for _, ch, m in make_reader(stream).iter_messages()}
    assert decoded["/mavlink/1/1/NAMED_VALUE_INT"]["name"] == "bytes\\xff"
    assert decoded["/mavlink/1/1/NO_FIELDS"] == {"_time_ns": LINK0}
    assert decoded["/gcs/actions"]["args"] == {"path": "/tmp/x.plan", "items": [1, 2]}




# ---------------------------------------------------------------------------- the bytes
def pinned_recording(recorder: type = McapRecorder) -> bytes:
    """A fixed input at a fixed clock: every record kind, the Foxglove views, a long
    STATUSTEXT in chunks, an attachment, metadata changes and several chunks."""
    mav = M.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = M.MAVLink(None)
    stream = io.BytesIO()
    rec = recorder(stream, clock_unix_ns=lambda: UNIX0, flush_interval_s=None,
                   compression="none", chunk_size=2048, fsync=False)
    rec.set_vehicle_info({"autopilot": "PX4", "sysid": 1})
    for i in range(60):
        t = LINK0 + i * 20_000_000
        out = [mav.attitude_encode(i, 0.01 * i, -0.02 * i, 0.03 * i, 0.1, 0.2, 0.3),
               mav.local_position_ned_encode(i, 0.5 * i, -0.25 * i, -1.0, 1.0, 2.0, 3.0),
               mav.global_position_int_encode(i, 230480000 + i, 1134010000 - i, 5000, 1000,
                                              10, -20, 30, 65535 if i % 2 else 9000)]
        if i % 10 == 0:
            out.append(mav.heartbeat_encode(2, 12, 157, 0x00040001, 4))
        if i == 30:
            text = "a long text " * 10
            for k in range(3):
                out.append(mav.statustext_encode(5, text[50 * k:50 * k + 50].encode(), 9, k))
            out.append(mav.statustext_encode(6, b"short", 0, 0))
        for m in out:
            rec.record(Message.from_pymavlink(rx.parse_buffer(m.pack(mav))[0], t))
        if i == 20:
            rec.record_action("set_domain", {"domain": "air"}, True, "accepted", time_ns=t)
            rec.set_parameters({"TRN_AIR_LAND_H": 1.5, "NAN": math.nan})
        if i == 40:
            rec.record_truth(t, {"north": 1.0, "domain": 1, "air_sub": "position"})
            rec.add_attachment("mission-0001.plan", "application/json", b"{}", time_ns=t)
            rec.flush()
    rec.close()
    assert rec.error is None and rec.dropped == 0
    return stream.getvalue()


# sha256 of `pinned_recording()` as the recorder wrote it before it was split into the MCAP
# writer, the Foxglove views and the MAVLink front (85ec01b). Schemas are in the file too:
# only a deliberate change of the layout (docs/mcap-layout.md) may change it.
PINNED_SHA256 = "9a73586c34ee3661ff53c23e5de43df7498d3207230db3d8520e5a98ae544b56"


def test_a_recording_is_the_same_bytes_as_before(monkeypatch):
    monkeypatch.setattr(recorder_module, "_VERSION", "0")  # the header names the version
    data = pinned_recording()
    assert hashlib.sha256(data).hexdigest() == PINNED_SHA256
