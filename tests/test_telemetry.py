"""The MCAP recorder (groundstation/telemetry): layout, schemas, Foxglove views, tlog export,
flushing, recovery after kill -9, write errors and `log info` (docs/mcap-layout.md).

Messages are the emulated firmware's real frames, decoded by pymavlink and wrapped as the
link wraps them (`Message.from_pymavlink`).
"""

from __future__ import annotations

import base64
import errno
import io
import json
import math
import os
import signal
import struct
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Any

import jsonschema
import pytest
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from pymavlink import mavutil
from pymavlink.dialects.v20 import development as mavlink

from groundstation.link.messages import Message
from groundstation.telemetry import schemas as S
from groundstation.telemetry.info import LogError, Scan, log_info, scan_records
from groundstation.telemetry.recorder import McapRecorder, quaternion
from groundstation.telemetry.recover import recover
from groundstation.telemetry.tlog import export_tlog
from sim_backend.firmware.runtime import Firmware

M = mavlink
ROOT = Path(__file__).resolve().parents[1]
UNIX0 = 1_700_000_000_000_000_000  # the injected wall clock
LINK0 = 5_000_000_000  # link clock of the first message
EXTRA_TYPES = {"STATUSTEXT", "COMMAND_ACK", "PARAM_VALUE", "MISSION_ITEM_INT",
               "AUTOPILOT_VERSION", "AVAILABLE_MODES"}


def _parse(parser, data: bytes, t_ns: int) -> list[tuple[Any, Message]]:
    out = []
    for m in parser.parse_buffer(data) or []:
        if m.get_type() != "BAD_DATA":
            out.append((m, Message.from_pymavlink(m, t_ns)))
    return out


@pytest.fixture(scope="module")
def traffic() -> list[tuple[Any, Message]]:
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
        out.extend(_parse(rx, fw.take_output(), t))
    return out


def _record(items: list[tuple[Any, Message]], stream: io.BytesIO | None = None,
            **kw: Any) -> io.BytesIO:
    stream = stream if stream is not None else io.BytesIO()
    rec = McapRecorder(stream, clock_unix_ns=lambda: UNIX0, flush_interval_s=None, **kw)
    for _, msg in items:
        rec.record(msg)
    rec.close()
    assert rec.error is None and rec.dropped == 0
    stream.seek(0)
    return stream


def _read(stream: io.BytesIO) -> list[tuple[Any, Any, Any]]:
    stream.seek(0)
    return list(make_reader(stream, decoder_factories=[]).iter_messages(log_time_order=False))


_validators: dict[bytes, jsonschema.Draft7Validator] = {}


def _validate(schema_data: bytes, obj: Any) -> None:
    validator = _validators.get(schema_data)
    if validator is None:
        schema = json.loads(schema_data)
        jsonschema.Draft7Validator.check_schema(schema)
        validator = _validators[schema_data] = jsonschema.Draft7Validator(schema)
    validator.validate(obj)


def _plain(value: Any) -> Any:
    """A decoded field as it must come back from JSON (NaN and infinities as null)."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, list):
        return [_plain(v) for v in value]
    return value


def _foxglove_parsable(schema: dict[str, Any], path: str = "") -> list[str]:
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
            problems += _foxglove_parsable(prop, where)
        elif kind == "array" and prop["items"].get("type") not in (
                "boolean", "string", "number", "integer", "object"):
            problems.append(where)
    return problems


# ---------------------------------------------------------------------------- layout
def test_round_trip_topics_schemas_and_values(traffic):
    names = {m.name for _, m in traffic}
    assert names >= EXTRA_TYPES, EXTRA_TYPES - names
    assert {"HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT", "SYS_STATUS", "BATTERY_STATUS",
            "GPS_RAW_INT", "LOCAL_POSITION_NED", "VFR_HUD", "SCALED_PRESSURE",
            "EXTENDED_SYS_STATE", "SERVO_OUTPUT_RAW", "HOME_POSITION"} <= names
    stream = _record(traffic)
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
    for schema, channel, message in _read(stream):
        count += 1
        obj = json.loads(message.data)
        _validate(schema.data, obj)
        if channel.topic == "/mavlink/raw":
            src = next(raw_msgs)
            assert base64.b64decode(obj["frame_b64"]) == src.raw
            assert (obj["sysid"], obj["compid"], obj["msg_id"]) == (src.sysid, src.compid,
                                                                    src.msg_id)
        elif channel.topic.startswith("/mavlink/"):
            src = next(mav_msgs)
            assert channel.topic == f"/mavlink/{src.sysid}/{src.compid}/{src.name}"
            assert obj.pop("_time_ns") == src.time_ns
            assert obj == {k: _plain(v) for k, v in src.fields.items()}
            assert message.log_time == message.publish_time == src.time_ns + offset
            assert message.sequence == src.seq
    assert next(mav_msgs, None) is None and next(raw_msgs, None) is None
    assert count == summary.statistics.message_count


def test_every_dialect_message_validates_against_its_schema():
    """All 217 message types of the development dialect, at both ends of every C type (ints
    at max and min, floats NaN and -inf, strings full and empty), validate; and every schema
    is one Foxglove can parse."""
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
            items += _parse(rx, cls(*args).pack(mav), LINK0)
    assert len(items) == 2 * len(M.mavlink_map)
    seen = set()
    for schema, channel, message in _read(_record(items)):
        _validate(schema.data, json.loads(message.data))
        seen.add(channel.topic)
    assert len(seen) >= len(M.mavlink_map)
    for name in list(M.mavlink_map.values()):
        schema = S.mavlink_schema(name.msgname)
        assert _foxglove_parsable(schema) == [], name.msgname
    for schema in S.FIXED_SCHEMAS.values():
        assert _foxglove_parsable(schema) == []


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
    for _schema, channel, message in _read(_record(traffic)):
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
    _validate(schema.data, action)
    assert action == {"action": "set_domain", "args": {"domain": "AIR"}, "ok": False,
                      "result": "MAV_RESULT_DENIED", "reason": "above 0.5 m"}
    schema, truth, message = msgs["/sim/truth"]
    assert schema.name == "wukong.SimTruth"
    _validate(schema.data, truth)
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


# ---------------------------------------------------------------------------- tlog
def _split_frames(data: bytes) -> list[tuple[int, bytes]]:
    out = []
    pos = 0
    while pos < len(data):
        (usec,) = struct.unpack_from(">Q", data, pos)
        pos += 8
        magic, length = data[pos], data[pos + 1]
        size = 12 + length + (13 if data[pos + 2] & 0x01 else 0) if magic == 0xFD else (
            8 + length)  # MAVLink 2 (signed or not), MAVLink 1
        out.append((usec, data[pos:pos + size]))
        pos += size
    return out


def test_tlog_export_is_byte_exact_and_readable_by_pymavlink(traffic, tmp_path):
    signer = M.MAVLink(None, srcSystem=1, srcComponent=1)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.link_id = 0
    signer.signing.timestamp = 1
    signer.signing.sign_outgoing = True
    signed = _parse(M.MAVLink(None), signer.heartbeat_encode(2, 12, 0, 0, 3).pack(signer),
                    traffic[-1][1].time_ns + 1)
    assert signed and len(signed[0][1].raw) == 12 + 9 + 13
    items = traffic + signed
    path = tmp_path / "run.mcap"
    rec = McapRecorder.open(path, clock_unix_ns=lambda: UNIX0, flush_interval_s=None)
    for _, msg in items:
        rec.record(msg)
    rec.close()
    tlog = tmp_path / "run.tlog"
    with open(tlog, "wb") as out:
        assert export_tlog(path, out) == len(items)

    frames = _split_frames(tlog.read_bytes())
    assert [frame for _, frame in frames] == [msg.raw for _, msg in items]
    offset = UNIX0 - items[0][1].time_ns
    assert [usec for usec, _ in frames] == [(m.time_ns + offset) // 1000 for _, m in items]

    conn = mavutil.mavlink_connection(str(tlog), dialect="development")
    got = []
    while (m := conn.recv_match(blocking=False)) is not None:
        if m.get_type() != "BAD_DATA":
            got.append(m)
    conn.close()
    assert [m.get_type() for m in got] == [m.get_type() for m, _ in items]
    for mine, theirs in zip(got, (m for m, _ in items), strict=True):
        for name in theirs.get_fieldnames():
            a, b = getattr(mine, name), getattr(theirs, name)
            assert a == b or (a != a and b != b), (theirs.get_type(), name)
    assert got[0]._timestamp == pytest.approx((items[0][1].time_ns + offset) / 1e9, abs=1e-5)

    with open(path, "rb") as f, io.BytesIO() as out:  # from a stream, one system only
        assert export_tlog(f, out, sysid=1) == len(items)
        assert export_tlog(io.BytesIO(f.seek(0) or f.read()), io.BytesIO(), sysid=9) == 0


# ---------------------------------------------------------------------------- durability
def _readable_messages(data: bytes) -> list[Any]:
    """Messages a reader of a file that is still being written gets from it: mcap's
    StreamReader over the bytes on disk, stopping at the (expected) truncated end."""
    scan = Scan()
    from mcap.records import Message as McapMessage
    return [r for r in scan_records(io.BytesIO(data), scan) if isinstance(r, McapMessage)]


def test_flushed_within_a_second_while_the_writer_is_open(traffic, tmp_path):
    path = tmp_path / "live.mcap"
    rec = McapRecorder.open(path)  # the default: flushed at least once a second
    try:
        for _, msg in traffic[:200]:
            rec.record(msg)
        time.sleep(1.0)
        on_disk = _readable_messages(path.read_bytes())
        assert len(on_disk) == rec.messages_written == 2 * 200 + sum(
            m.name in ("ATTITUDE", "GLOBAL_POSITION_INT", "STATUSTEXT") for _, m in traffic[:200])
        copy = tmp_path / "copy.mcap"
        copy.write_bytes(path.read_bytes())
        assert log_info(copy)["complete"] is False
        result = recover(copy, tmp_path / "copy-recovered.mcap")
        assert result["messages"] == len(on_disk)
        rec.set_vehicle_info({"autopilot": "PX4"})
        time.sleep(1.0)
        assert any(r.__class__.__name__ == "Metadata" and r.name == "vehicle"
                   for r in scan_records(io.BytesIO(path.read_bytes()), Scan()))
    finally:
        rec.close()
    assert log_info(path)["complete"] is True


KILL_CHILD = textwrap.dedent("""
    import sys, time
    from pymavlink.dialects.v20 import development as mavlink
    from groundstation.link.messages import Message
    from groundstation.telemetry.recorder import McapRecorder

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = mavlink.MAVLink(None)
    samples = []
    for i in range(50):
        for m in (mav.attitude_encode(i, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0),
                  mav.global_position_int_encode(i, 230480000, 1134010000, 5000, 0, 1, 2, 3, 0),
                  mav.sys_status_encode(1, 1, 1, 250, 16000, 100, 90, 0, 0, 0, 0, 0, 0)):
            d = rx.parse_buffer(m.pack(mav))[0]
            names = d.get_fieldnames()
            samples.append((d.get_type(), d.get_msgId(), d.get_seq(), bytes(d.get_msgbuf()),
                            names, tuple(getattr(d, n) for n in names)))
    rec = McapRecorder.open(sys.argv[1])
    n = 0
    while True:
        for name, msg_id, seq, raw, names, values in samples:
            rec.record(Message(name, msg_id, 1, 1, seq, time.monotonic_ns(), raw, names, values))
            n += 1
        if n == len(samples):
            print("recording", flush=True)
        time.sleep(0.005)  # about 20,000 messages a second (60,000 MCAP records)
""")


def test_kill_9_loses_at_most_a_second(tmp_path):
    path = tmp_path / "killed.mcap"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    child = subprocess.Popen([sys.executable, "-c", KILL_CHILD, str(path)], env=env,
                             stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "recording"
        time.sleep(3.0)
        kill_ns = time.time_ns()
        os.kill(child.pid, signal.SIGKILL)
        child.wait(10)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
    assert child.returncode == -signal.SIGKILL
    damaged = log_info(path)
    assert damaged["complete"] is False and "recover" in damaged["problem"]
    out = tmp_path / "recovered.mcap"
    result = recover(path, out)
    assert result["messages"] > 10_000 and result["was_complete"] is False
    # log times are the link's monotonic clock moved to the Unix epoch at the first message:
    # allow the two clocks a few ms of drift over the run
    assert kill_ns - 1_000_000_000 <= result["last_ns"] <= kill_ns + 20_000_000
    info = log_info(out)
    assert info["complete"] is True and info["messages"] == result["messages"]
    assert info["end_ns"] == result["last_ns"]
    topics = {c["topic"] for c in info["channels"]}
    assert {"/mavlink/1/1/ATTITUDE", "/mavlink/raw", "/vehicle/1/tf"} <= topics
    assert [m["name"] for m in info["metadata"]] == ["recording"]
    with open(out, "rb") as f:  # and the recovered file is indexed
        summary = make_reader(f).get_summary()
        assert summary is not None and summary.chunk_indexes


def test_recover_drops_a_half_written_chunk(traffic, tmp_path):
    stream = io.BytesIO()
    rec = McapRecorder(stream, clock_unix_ns=lambda: UNIX0, flush_interval_s=None)
    for _, msg in traffic[:150]:
        rec.record(msg)
    rec.flush()
    first_chunk, first_end = rec.messages_written, rec.bytes_written
    for _, msg in traffic[150:300]:
        rec.record(msg)
    rec.flush()
    data = stream.getvalue()  # two chunks and their message indexes, no summary yet
    cut = tmp_path / "cut.mcap"
    for end in (first_end + (len(data) - first_end) // 3, len(data) - 1):
        cut.write_bytes(data[:end])  # inside chunk 2, then inside its last message index
        result = recover(cut, tmp_path / "fixed.mcap")
        expected = first_chunk if end < len(data) - 100 else rec.messages_written
        assert result["messages"] == expected and result["stopped_at"] is not None
        info = log_info(tmp_path / "fixed.mcap")
        assert info["complete"] and info["messages"] == expected
        for schema, _, message in _read(io.BytesIO((tmp_path / "fixed.mcap").read_bytes())):
            _validate(schema.data, json.loads(message.data))
    rec.close()


def test_chunks_and_indexes_stay_consistent_under_a_busy_flush_thread(traffic):
    """The flush thread closing chunks every 30 ms while messages pour in: every message is
    in the file once, chunk indexes give the right time range, and each message index entry
    points at its message."""
    import zstandard
    from mcap.records import Chunk, ChunkIndex, MessageIndex
    from mcap.records import Message as McapMessage
    from mcap.stream_reader import breakup_chunk

    stream = io.BytesIO()
    rec = McapRecorder(stream, flush_interval_s=0.001)
    sent = 0
    deadline = time.monotonic() + 0.4  # some ten flush cycles (10 ms + 20 ms grace)
    while time.monotonic() < deadline:
        for _, msg in traffic:
            rec.record(msg)
            sent += 1
    rec.close()
    stream.seek(0)
    chunks: dict[int, list[Any]] = {}
    indexes: list[tuple[int, MessageIndex]] = []
    chunk_indexes: list[ChunkIndex] = []
    reader = StreamReader(stream, emit_chunks=True, validate_crcs=True)
    position = 0
    last_chunk = -1
    plain: dict[int, bytes] = {}
    for record in reader.records:
        if isinstance(record, Chunk):
            last_chunk = position
            chunks[position] = breakup_chunk(record, validate_crc=True)
            plain[position] = zstandard.decompress(record.data, record.uncompressed_size)
        elif isinstance(record, MessageIndex):
            indexes.append((last_chunk, record))
        elif isinstance(record, ChunkIndex):
            chunk_indexes.append(record)
        position = reader._stream.count
    assert len(chunks) == len(chunk_indexes) >= 4
    messages = [r for records in chunks.values() for r in records if isinstance(r, McapMessage)]
    assert len(messages) == rec.messages_written
    assert sum(isinstance(r, McapMessage) for r in messages if r.channel_id == 1) == sent
    for chunk_index in chunk_indexes:
        records = chunks[chunk_index.chunk_start_offset]
        times = [r.log_time for r in records if isinstance(r, McapMessage)]
        assert (min(times), max(times)) == (chunk_index.message_start_time,
                                             chunk_index.message_end_time)
    entries = 0
    for chunk_at, index in indexes:
        data = plain[chunk_at]
        for log_time, offset in index.records:
            opcode, _, channel_id, _, at = struct.unpack_from("<BQHIQ", data, offset)
            assert (opcode, channel_id, at) == (0x05, index.channel_id, log_time)
            entries += 1
    assert entries == len(messages)
    stream.seek(0)
    assert sum(1 for _ in make_reader(stream).iter_messages()) == len(messages)


# ---------------------------------------------------------------------------- errors
class FullDisk(io.RawIOBase):
    """A file that takes `capacity` bytes, then fails like a full disk."""

    def __init__(self, capacity: int) -> None:
        self.capacity = capacity
        self.data = bytearray()

    def writable(self) -> bool:
        return True

    def write(self, b) -> int:  # type: ignore[override]
        if len(self.data) + len(b) > self.capacity:
            raise OSError(errno.ENOSPC, "No space left on device")
        self.data += b
        return len(b)


@pytest.mark.parametrize("thread", [False, True])
def test_a_full_disk_is_reported_once_and_never_raised(traffic, thread):
    errors: list[Exception] = []
    disk = FullDisk(20_000)
    # with the thread, only the flush thread writes (chunks never fill up); without it, the
    # ingest path itself meets the error when a full chunk is written
    rec = McapRecorder(disk, flush_interval_s=0.05 if thread else None, on_error=errors.append,
                       chunk_size=1 << 30 if thread else 4096)
    deadline = time.monotonic() + 5
    while not errors and time.monotonic() < deadline:
        for _, msg in traffic[:500]:
            rec.record(msg)  # never raises
        time.sleep(0.02 if thread else 0)
    written = rec.messages_written
    for _, msg in traffic:
        rec.record(msg)
    rec.record_action("arm", {}, ok=True)
    rec.set_parameters({"X": 1.0})
    rec.add_attachment("mission-0001.plan", "application/json", b"{}")
    rec.flush()
    rec.close()
    assert len(errors) == 1 and errors[0] is rec.error
    assert isinstance(rec.error, OSError) and rec.error.errno == errno.ENOSPC
    assert rec.messages_written == written and len(disk.data) <= 20_000


def test_an_open_failure_is_raised_but_a_broken_stream_is_not(tmp_path):
    with pytest.raises(OSError):
        McapRecorder.open(tmp_path / "no" / "such" / "dir.mcap")
    errors: list[Exception] = []
    rec = McapRecorder(FullDisk(0), on_error=errors.append)
    rec.close()
    assert len(errors) == 1 and rec.error is errors[0]


# ---------------------------------------------------------------------------- info
def test_log_info_describes_a_recording(traffic, tmp_path):
    path = tmp_path / "info.mcap"
    rec = McapRecorder.open(path, clock_unix_ns=lambda: UNIX0, flush_interval_s=None)
    for _, msg in traffic:
        rec.record(msg)
    rec.add_attachment("mission-0001.plan", "application/json", b"{}")
    rec.close()
    info = log_info(path)
    assert info["messages"] == rec.messages_written
    assert sum(c["count"] for c in info["channels"]) == info["messages"]
    counts = {c["topic"]: (c["schema"], c["count"]) for c in info["channels"]}
    assert counts["/mavlink/raw"] == ("mavlink.RawFrame", len(traffic))
    n_att = sum(m.name == "ATTITUDE" for _, m in traffic)
    assert counts["/mavlink/1/1/ATTITUDE"] == ("mavlink.ATTITUDE", n_att)
    assert counts["/vehicle/1/tf"] == ("foxglove.FrameTransform", n_att)
    assert info["start_ns"] == UNIX0
    assert info["duration_s"] == pytest.approx((traffic[-1][1].time_ns
                                                - traffic[0][1].time_ns) / 1e9)
    assert info["attachments"][0]["name"] == "mission-0001.plan"
    assert [m["name"] for m in info["metadata"]] == ["recording"]
    json.dumps(info)  # a --json command prints it as it is


@pytest.mark.parametrize("content", [b"", b"hello, not a log\n", os.urandom(4096),
                                     b"\x89MCAP0\r\n" + os.urandom(4096),
                                     b"\x89MCAP0\r\n\x01\x05"])
def test_log_info_on_garbage_raises_log_error(tmp_path, content):
    path = tmp_path / "garbage.mcap"
    path.write_bytes(content)
    with pytest.raises(LogError, match=str(path)):
        log_info(path)
    with pytest.raises(LogError, match=str(path)):
        recover(path, tmp_path / "out.mcap")
    with pytest.raises(LogError, match=str(path)), open(os.devnull, "wb") as out:
        export_tlog(path, out)


def test_log_info_on_a_missing_file(tmp_path):
    with pytest.raises(LogError, match="missing.mcap"):
        log_info(tmp_path / "missing.mcap")
