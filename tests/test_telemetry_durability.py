"""The MCAP recorder on disk: the tlog export, flushing while open, recovery after kill -9,
chunks and indexes under a busy flush thread, and write errors."""

from __future__ import annotations

import errno
import io
import json
import os
import signal
import struct
import subprocess
import sys
import textwrap
import time
from typing import Any

import pytest
import zstandard
from mcap.reader import make_reader
from mcap.records import Chunk, ChunkIndex, MessageIndex
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader, breakup_chunk
from pymavlink import mavutil
from telemetry_helpers import (
    ROOT,
    UNIX0,
    M,
    firmware_traffic,
    parse_frames,
    read_messages,
    validate,
)

from groundstation.link.messages import Message
from groundstation.telemetry.info import Scan, log_info, scan_records
from groundstation.telemetry.recorder import McapRecorder
from groundstation.telemetry.recover import recover
from groundstation.telemetry.tlog import export_tlog


@pytest.fixture(scope="module")
def traffic() -> list[tuple[Any, Message]]:
    """Twelve simulated seconds of the firmware's telemetry, plus answers to requests."""
    return firmware_traffic()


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
    signed = parse_frames(M.MAVLink(None), signer.heartbeat_encode(2, 12, 0, 0, 3).pack(signer),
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
    from groundstation.dialect import mavlink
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
        for schema, _, message in read_messages(io.BytesIO((tmp_path / "fixed.mcap").read_bytes())):
            validate(schema.data, json.loads(message.data))
    rec.close()


def test_chunks_and_indexes_stay_consistent_under_a_busy_flush_thread(traffic):
    """The flush thread closing chunks every 30 ms while messages pour in: every message is
    in the file once, chunk indexes give the right time range, and each message index entry
    points at its message."""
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


