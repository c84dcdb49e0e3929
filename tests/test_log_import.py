"""`log import`: tlogs become recordings with the channels of a live one, and come back out
byte for byte: tlog -> MCAP -> tlog, and simulated run -> MCAP -> tlog -> MCAP."""

from __future__ import annotations

import struct
from collections import Counter
from pathlib import Path

import pytest
from log_helpers import last_json, mcap_messages, record_sim, run_cli
from pymavlink import mavutil

from groundstation.dialect import mavlink


def write_tlog(path: Path) -> bytes:
    """A tlog as MAVProxy writes one (8-byte big-endian µs, then the frame): two vehicles,
    the GCS's own heartbeats, MAVLink 1 frames, signed frames and an id outside the dialect."""
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    other = mavlink.MAVLink(None, srcSystem=2, srcComponent=1)
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    signed = mavlink.MAVLink(None, srcSystem=3, srcComponent=1)
    signed.signing.secret_key = bytes(range(32))
    signed.signing.sign_outgoing = True
    signed.signing.timestamp = 1
    v1 = mavlink.MAVLink(None, srcSystem=4, srcComponent=1)
    v1.WIRE_PROTOCOL_VERSION = "1.0"
    t_us = 1_765_000_000_000_000
    out = bytearray()
    for i in range(400):
        t_us += 10_000 + (i * 7919) % 3000
        mav = (vehicle, other, gcs, signed, v1)[i % 5]
        if i % 5 == 2:
            msg = mav.heartbeat_encode(6, 8, 0, 0, 4)
        elif i % 3 == 0:
            msg = mav.attitude_encode(i * 10, 0.01 * i, -0.02 * i, 0.5, 0.0, 0.1, -0.1)
        else:
            msg = mav.global_position_int_encode(i * 10, 230480000 + i, 1134010000 - i, 12000,
                                                 -1500 if i % 7 == 0 else 500, 10, -20, 0, 9000)
        frame = msg.pack(mav)
        mav.seq = (mav.seq + 1) % 256
        out += struct.pack(">Q", t_us) + frame
    # a MAVLink 2 frame of an id the dialect does not have (CRC unknown, bytes kept)
    odd = bytes([0xFD, 3, 0, 0, 7, 1, 1]) + (40_000).to_bytes(3, "little") + b"abc" + b"\x12\x34"
    out += struct.pack(">Q", t_us + 1000) + odd
    path.write_bytes(bytes(out))
    return bytes(out)


def test_tlog_to_mcap_to_tlog_is_byte_exact(tmp_path) -> None:
    original = write_tlog(tmp_path / "in.tlog")
    code, out, err = run_cli("log", "import", tmp_path / "in.tlog", "-o", tmp_path / "in.mcap",
                             "--json")
    assert code == 0, err
    result = last_json(out)
    assert result["frames"] == 401 and result["unknown_ids"] == 1 and not result["problems"]
    code, out, _ = run_cli("log", "export", tmp_path / "in.mcap", "--format", "tlog", "--out",
                           tmp_path / "back")
    assert code == 0
    assert (tmp_path / "back" / "in.tlog").read_bytes() == original
    topics = {topic for topic, _, _ in mcap_messages(tmp_path / "in.mcap")}
    for sysid in (1, 2, 3, 4):
        assert f"/mavlink/{sysid}/1/ATTITUDE" in topics
    assert {"/mavlink/255/190/HEARTBEAT", "/mavlink/1/1/UNKNOWN_40000", "/mavlink/raw",
            "/vehicle/1/location", "/vehicle/1/tf"} <= topics


def test_imported_sim_run_has_the_live_channels(tmp_path) -> None:
    live = record_sim(tmp_path / "live.mcap", 12.0)
    assert run_cli("log", "export", live, "--format", "tlog", "--out", tmp_path)[0] == 0
    code, _, _ = run_cli("log", "import", tmp_path / "live.tlog", "-o", tmp_path / "again.mcap")
    assert code == 0
    a, b = mcap_messages(live), mcap_messages(tmp_path / "again.mcap")
    assert Counter(t for t, _, _ in a) == Counter(t for t, _, _ in b)
    # the same records in the same order, at the same times (a tlog keeps microseconds)
    assert [(topic, t // 1000) for topic, t, _ in a] == [(topic, t // 1000) for topic, t, _ in b]
    for (topic, _, x), (_, _, y) in zip(a, b, strict=True):
        if topic.startswith("/mavlink/"):
            x.pop("_time_ns", None), y.pop("_time_ns", None)  # link clock vs tlog clock
            assert x == y
    assert run_cli("log", "export", tmp_path / "again.mcap", "--format", "tlog", "--out",
                   tmp_path / "b")[0] == 0
    assert (tmp_path / "b" / "again.tlog").read_bytes() == (tmp_path / "live.tlog").read_bytes()
    log = mavutil.mavlink_connection(str(tmp_path / "b" / "again.tlog"), dialect="development")
    assert log.recv_match(type="HEARTBEAT") is not None


@pytest.mark.parametrize("cut", [0.5, 0.999])
def test_truncated_tlog_keeps_every_whole_frame(tmp_path, cut: float) -> None:
    data = write_tlog(tmp_path / "in.tlog")
    size = int(len(data) * cut)
    (tmp_path / "cut.tlog").write_bytes(data[:size])
    code, out, err = run_cli("log", "import", tmp_path / "cut.tlog", "-o", tmp_path / "cut.mcap",
                             "--json")
    assert code == 0
    assert "truncated" in err
    frames = last_json(out)["frames"]
    whole = 0
    pos = 0
    while pos + 11 <= size:  # count whole records of the prefix independently
        n = 12 + data[pos + 9] + (13 if data[pos + 10] & 1 else 0) if data[pos + 8] == 0xFD else (
            8 + data[pos + 9])
        if pos + 8 + n > size:
            break
        whole += 1
        pos += 8 + n
    assert frames == whole
