"""The ground station's MCAP recorder: every received MAVLink message, as JSON and as the raw
frame, plus Foxglove views, operator actions, simulator truth, metadata and attachments.

The layout is in docs/mcap-layout.md. `McapRecorder.record` is the hot path: one orjson call
on the message's fields, one base64 of its frame, and two records appended to the chunk being
built in memory. A background thread closes the chunk and flushes the stream at least every
`flush_interval_s`, so a killed process loses at most that much (`log recover` rebuilds the
index). A failing stream (full disk, I/O error) sets `error`, calls `on_error` once, and the
recorder then drops everything quietly: it never raises into the ingest path.

The chunk writer is our own (the MCAP records themselves come from the `mcap` package): the
package's `Writer.add_message` costs several microseconds a message in Python, which alone would
eat most of the ingest budget.
"""

from __future__ import annotations

import atexit
import binascii
import errno
import logging
import math
import os
import struct
import sys
import threading
import time
import weakref
import zlib
from array import array
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any, BinaryIO

import orjson
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from pymavlink.dialects.v20 import development as mavlink

from groundstation.link.messages import Message
from groundstation.telemetry import schemas as S

log = logging.getLogger(__name__)

MAGIC = b"\x89MCAP0\r\n"
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log, publish
_MESSAGE_FIXED = 2 + 4 + 8 + 8
_OP_MESSAGE = int(Opcode.MESSAGE)
_ZERO9 = (0.0,) * 9
_CDEG_TO_RAD = math.pi / 18000.0
_cos, _sin = math.cos, math.sin
_MAX_PENDING_TEXTS = 16
_GRACE_S = 0.02  # how long the flush thread leaves a flush to the ingest path
_COMPONENTS = {value: entry.name.removeprefix("MAV_COMP_ID_")
               for value, entry in mavlink.enums.get("MAV_COMPONENT", {}).items()}

try:
    _VERSION = version("wukong-gcs")
except PackageNotFoundError:  # pragma: no cover - running from a bare checkout
    _VERSION = "0"


def _json_default(value: Any) -> Any:
    """orjson fallback for the odd value types a codec or a caller may hand us."""
    if isinstance(value, bytes | bytearray | memoryview):
        return bytes(value).decode("utf-8", "backslashreplace")
    if isinstance(value, float):
        return float(value)
    if isinstance(value, int):
        return int(value)
    if isinstance(value, set | frozenset | tuple):
        return list(value)
    return str(value)


_OPTIONS = orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS
_orjson_dumps = orjson.dumps  # the hot path's call: plain Python values, NaN -> null
_b64 = binascii.b2a_base64


def dumps(obj: Any) -> bytes:
    """JSON as the recorder writes it for any value: NaN and infinities become null, numpy
    values are numbers, bytes are text, anything else its str()."""
    return orjson.dumps(obj, default=_json_default, option=_OPTIONS)


def metadata_strings(values: Mapping[str, Any]) -> dict[str, str]:
    """MCAP metadata maps strings to strings: other values are stored as JSON."""
    return {str(k): v if isinstance(v, str) else dumps(v).decode() for k, v in values.items()}


def _u64_le(values: list[int]) -> bytes:
    packed = array("Q", values)
    if sys.byteorder != "little":
        packed.byteswap()
    return packed.tobytes()


def _record_bytes(record: McapRecord) -> bytes:
    builder = RecordBuilder()
    record.write(builder)
    return builder.end()


def _compressor(name: str, level: int) -> Callable[[bytes | bytearray], bytes] | None:
    if name == "zstd":
        import zstandard

        return zstandard.ZstdCompressor(level=level).compress
    if name == "lz4":
        import lz4.frame

        return lambda data: lz4.frame.compress(bytes(data))
    if name in ("", "none"):
        return None
    raise ValueError(f"unknown MCAP chunk compression {name!r} (zstd, lz4 or none)")


def quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of the body-to-NED rotation for ZYX Euler angles (MAVLink ATTITUDE)."""
    cr, sr = _cos(roll * 0.5), _sin(roll * 0.5)
    cp, sp = _cos(pitch * 0.5), _sin(pitch * 0.5)
    cy, sy = _cos(yaw * 0.5), _sin(yaw * 0.5)
    return (sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
            cr * cp * cy + sr * sp * sy)


@dataclass(slots=True)
class _Channel:
    """A channel of the recording and its message index in the chunk being built."""

    id: int
    topic: str
    index: list[int] = field(default_factory=list)  # log_time, offset, log_time, offset ...
    raw_prefix: bytes = b""  # the raw-frame JSON up to the base64 (MAVLink channels)
    derive: Callable[[McapRecorder, Message, int], None] | None = None


def _fix_template() -> dict[str, Any]:
    return {"timestamp": {"sec": 0, "nsec": 0}, "frame_id": "", "latitude": 0.0,
            "longitude": 0.0, "altitude": 0.0, "position_covariance": _ZERO9,
            "position_covariance_type": 0, "velocity": {"x": 0.0, "y": 0.0, "z": 0.0}}


def _transform_template() -> dict[str, Any]:
    return {"timestamp": {"sec": 0, "nsec": 0}, "parent_frame_id": "", "child_frame_id": "",
            "translation": {"x": 0.0, "y": 0.0, "z": 0.0},
            "rotation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}


@dataclass(slots=True)
class _Views:
    """The Foxglove views of one vehicle: channels, last local position, JSON objects."""

    location: _Channel
    tf: _Channel
    position: tuple[float, float, float] = (0.0, 0.0, 0.0)
    fix: dict[str, Any] = field(default_factory=_fix_template)
    transform: dict[str, Any] = field(default_factory=_transform_template)


@dataclass(slots=True)
class _Totals:
    """What the summary section's Statistics record reports."""

    messages: int = 0
    start: int = 0
    end: int = 0
    chunks: int = 0
    per_channel: dict[int, int] = field(default_factory=dict)


class McapRecorder:
    """Records a link's messages into an MCAP stream (see the module docstring).

    stream: any binary stream (a file, io.BytesIO); `open(path)` makes and owns a file.
    clock_unix_ns: the wall clock, read to anchor log times (the first record) and to time
        actions and attachments that carry no link time.
    flush_interval_s: the most a message waits in memory (the chunk is closed and the file
        flushed and fsynced every half interval); None: only on flush(), close() or a full
        chunk.
    on_error: called once with the exception that stopped the recording.
    compression ("zstd", "lz4", "none"), compression_level, chunk_size (bytes), fsync.

    `error`, `messages_written` (MCAP messages on disk, all channels), `bytes_written`,
    `dropped` (messages that could not be encoded) and `path` describe the recording.

    Thread-safe; one lock guards the chunk being built. Methods named `*_locked` expect the
    lock held and never take it. `on_error` is called without the lock held, from whichever
    thread met the error (the ingest thread or the flush thread).
    """

    def __init__(self, stream: BinaryIO, clock_unix_ns: Callable[[], int] = time.time_ns,
                 flush_interval_s: float | None = 1.0,
                 on_error: Callable[[Exception], None] | None = None, *,
                 compression: str = "zstd", compression_level: int = 1,
                 chunk_size: int = 4 * 1024 * 1024, fsync: bool = True) -> None:
        self.error: Exception | None = None
        self.messages_written = 0  # MCAP messages on all channels, as log_info counts them
        self.dropped = 0  # messages that could not be encoded (skipped, recording goes on)
        self.path: Path | None = None
        self._stream = stream
        self._clock = clock_unix_ns
        self._on_error = on_error
        self._undelivered: Exception | None = None
        self._compress = _compressor(compression, compression_level)
        self._compression = compression if self._compress is not None else ""
        self._chunk_size = chunk_size
        self._lock = threading.Lock()
        self._acquire = self._lock.acquire
        self._release = self._lock.release
        self._stopped = False  # after an error or close: everything is dropped
        self._closed = False
        self._own_stream = False
        self._pos = 0
        # the chunk being built
        self._buf = bytearray()
        self._pending = 0
        self._flush_due = False  # set by the flush thread, acted on by the next record()
        self._indexes: dict[int, list[int]] = {}
        # everything the summary repeats
        self._schemas: dict[str, Schema] = {}
        self._channels: dict[int, Channel] = {}
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._totals = _Totals()
        # the recorder's own state
        self._mav: dict[tuple[int, int, int], _Channel] = {}
        self._named: dict[str, _Channel] = {}
        self._raw_id = 0  # /mavlink/raw, registered with the first MAVLink channel
        self._raw_index: list[int] = []
        self._offset = 0  # unix ns minus link ns, set by the first timed record
        self._anchored = False
        self._meta: dict[str, dict[str, Any]] = {}
        self._meta_written: dict[str, dict[str, str]] = {}
        self._meta_dirty: set[str] = set()
        self._views: dict[int, _Views] = {}
        self._texts: dict[tuple[int, int, int], list[tuple[int, str]]] = {}
        self._drop_logged: set[str] = set()
        self._fd = self._fileno(stream) if fsync else None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._period = max((flush_interval_s or 0.0) / 2.0, 0.01)
        try:
            self._write(MAGIC + _record_bytes(Header(profile="", library=(
                f"wukong-gcs {_VERSION} recorder"))))
        except Exception as exc:  # noqa: BLE001 - reported, never raised
            self._fail(exc)
        self._deliver()
        if flush_interval_s and not self._stopped:
            self._thread = threading.Thread(target=self._run, name="mcap-flush", daemon=True)
            self._thread.start()
        atexit.register(_close_at_exit, weakref.ref(self))  # a forgotten close() still indexes

    @classmethod
    def open(cls, path: str | Path, **kw: Any) -> McapRecorder:
        """Record into a new file (truncated if it exists); the recorder closes it."""
        path = Path(path)
        stream = open(path, "wb")  # noqa: SIM115 - owned by the recorder, closed in close()
        recorder = cls(stream, **kw)
        recorder.path = path
        recorder._own_stream = True
        return recorder

    @property
    def bytes_written(self) -> int:
        return self._pos

    @property
    def offset_ns(self) -> int:
        """Log time minus link time (set by the first message)."""
        return self._offset

    # ------------------------------------------------------------------ the hot path
    def record(self, msg: Message) -> None:
        """The message as JSON on its own channel and its frame on /mavlink/raw."""
        if self._stopped:
            return
        try:
            ch = self._mav.get((msg.sysid, msg.compid, msg.msg_id))
            if ch is None:
                ch = self._mavlink_channel(msg)
            fields = msg.fields
            try:
                body = _orjson_dumps(fields)
            except TypeError:  # a value type orjson does not know by itself
                body = dumps(fields)
            link_ns = msg.time_ns
            data = (b'{"_time_ns":%d,%b' % (link_ns, body[1:]) if len(body) > 2 else
                    b'{"_time_ns":%d}' % link_ns)
            frame = ch.raw_prefix + _b64(msg.raw, newline=False) + b'"}'
            seq = msg.seq
            t = link_ns + self._offset
            head = _MESSAGE_HEAD.pack(_OP_MESSAGE, _MESSAGE_FIXED + len(data), ch.id, seq, t, t)
            raw_head = _MESSAGE_HEAD.pack(_OP_MESSAGE, _MESSAGE_FIXED + len(frame), self._raw_id,
                                          seq, t, t)
        except Exception as exc:  # noqa: BLE001 - one odd message must not stop the log
            self._drop(getattr(msg, "name", "a message"), exc)
            return
        self._acquire()
        try:
            buf = self._buf
            index = ch.index
            index.append(t)
            index.append(len(buf))
            buf += head
            buf += data
            index = self._raw_index
            index.append(t)
            index.append(len(buf))
            buf += raw_head
            buf += frame
            self._pending += 2
            if ch.derive is not None:
                try:
                    ch.derive(self, msg, t)
                except Exception as exc:  # noqa: BLE001 - the MAVLink record is kept anyway
                    self._drop(f"{msg.name} (Foxglove view)", exc)
            if len(buf) < self._chunk_size and not self._flush_due:
                return
            self._flush_locked()
        finally:
            self._release()
        self._deliver()

    # ------------------------------------------------------------------ other records
    def record_action(self, action: str, args: Mapping[str, Any], ok: bool, result: str = "",
                      reason: str = "", time_ns: int | None = None) -> None:
        """An operator action and its outcome on /gcs/actions (time: now, or `time_ns` on the
        link clock)."""
        self._record_json(S.ACTIONS_TOPIC, S.ACTION_SCHEMA, time_ns, {
            "action": str(action), "args": dict(args) if isinstance(args, Mapping) else {
                "value": args}, "ok": bool(ok), "result": str(result), "reason": str(reason)})

    def record_truth(self, time_ns: int, truth: Mapping[str, Any]) -> None:
        """Simulator ground truth at `time_ns` (link clock) on /sim/truth."""
        self._record_json(S.TRUTH_TOPIC, S.TRUTH_SCHEMA, time_ns,
                          {**truth, S.LINK_TIME_KEY: int(time_ns)})

    def set_vehicle_info(self, info: Mapping[str, Any]) -> None:
        """Metadata "vehicle" (autopilot, type, firmware version ...), merged with what was set
        before; written at the next flush, again whenever it changes."""
        with self._lock:
            self._set_meta_locked("vehicle", info)

    def set_parameters(self, params: Mapping[str, float]) -> None:
        """Metadata "parameters": the parameter snapshot, merged with what was set before;
        written at the next flush, again whenever it changes."""
        with self._lock:
            self._set_meta_locked("parameters", params)

    def add_attachment(self, name: str, media_type: str, data: bytes,
                       time_ns: int | None = None) -> None:
        """An attachment (an uploaded mission, say), written at once; its log time is now, or
        `time_ns` on the link clock."""
        with self._lock:
            if self._stopped:
                return
            try:
                log_time = self._log_time_locked(time_ns)
                self._finish_chunk_locked()
                self._write_indexed_locked(Attachment(
                    create_time=self._clock(), log_time=log_time, name=name,
                    media_type=media_type, data=bytes(data)))
                self._stream.flush()
            except Exception as exc:  # noqa: BLE001 - reported, never raised
                self._fail(exc)
        self._deliver()

    def flush(self) -> None:
        """Close the chunk being built, write pending metadata, flush (and fsync) the file."""
        with self._lock:
            if not self._stopped:
                self._flush_locked()
        self._sync()
        self._deliver()

    def close(self) -> None:
        """Write the summary and footer: the file is then complete and indexed."""
        if self._closed:
            return
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join()
        with self._lock:
            self._closed = True
            if not self._stopped:
                try:
                    self._finish_chunk_locked()
                    self._write_metadata_locked()
                    self._finish_locked()
                    self._stream.flush()
                except Exception as exc:  # noqa: BLE001 - reported, never raised
                    self._fail(exc)
            self._stopped = True
            self._buf = bytearray()
        self._sync()
        if self._own_stream:
            try:
                self._stream.close()
            except Exception as exc:  # noqa: BLE001 - reported, never raised
                self._fail(exc)
        self._deliver()

    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ channels
    def _mavlink_channel(self, msg: Message) -> _Channel:
        key = (msg.sysid, msg.compid, msg.msg_id)
        name = msg.name
        if S.known_message(name):
            schema = S.mavlink_schema(name)
        else:
            schema = S.generic_schema(name, msg.msg_id, list(msg.fieldnames))
        with self._lock:
            ch = self._mav.get(key)
            if ch is not None:
                return ch
            if not self._anchored:
                self._anchor_locked(msg.time_ns)
            if not self._raw_id:
                raw = self._named_channel_locked(S.RAW_TOPIC, S.RAW_SCHEMA)
                self._raw_id, self._raw_index = raw.id, raw.index
            ch = self._register_locked(
                S.mavlink_topic(*key[:2], name), f"mavlink.{name}", schema,
                {"sysid": str(key[0]), "compid": str(key[1]), "msg_id": str(key[2])})
            ch.raw_prefix = b'{"sysid":%d,"compid":%d,"msg_id":%d,"frame_b64":"' % key
            ch.derive = _DERIVED.get(name)
            self._mav[key] = ch
            return ch

    def _register_locked(self, topic: str, schema_name: str, schema: Mapping[str, Any],
                         metadata: Mapping[str, str] | None = None) -> _Channel:
        """Schema (once per name) and channel records go into the chunk being built, before
        the channel's first message, so every chunk that is complete on disk is readable."""
        known = self._schemas.get(schema_name)
        if known is None:
            known = Schema(id=len(self._schemas) + 1, name=schema_name,
                           encoding=S.SCHEMA_ENCODING, data=S.encode(schema))
            self._schemas[schema_name] = known
            self._buf += _record_bytes(known)
        channel = Channel(id=len(self._channels) + 1, topic=topic,
                          message_encoding=S.MESSAGE_ENCODING, schema_id=known.id,
                          metadata=dict(metadata or {}))
        self._channels[channel.id] = channel
        self._buf += _record_bytes(channel)
        ch = _Channel(channel.id, topic)
        self._indexes[ch.id] = ch.index
        return ch

    def _named_channel_locked(self, topic: str, schema_name: str) -> _Channel:
        ch = self._named.get(topic)
        if ch is None:
            ch = self._register_locked(topic, schema_name, S.FIXED_SCHEMAS[schema_name])
            self._named[topic] = ch
        return ch

    def _append_locked(self, ch: _Channel, seq: int, t: int, data: bytes) -> None:
        head = _MESSAGE_HEAD.pack(_OP_MESSAGE, _MESSAGE_FIXED + len(data), ch.id, seq, t, t)
        buf = self._buf
        ch.index += (t, len(buf))
        buf += head
        buf += data
        self._pending += 1

    def _record_json(self, topic: str, schema_name: str, time_ns: int | None,
                     obj: Mapping[str, Any]) -> None:
        if self._stopped:
            return
        try:
            data = dumps(obj)
        except Exception as exc:  # noqa: BLE001 - skipped, never raised
            self._drop(topic, exc)
            return
        with self._lock:
            if self._stopped:
                return
            try:
                t = self._log_time_locked(time_ns)
                self._append_locked(self._named_channel_locked(topic, schema_name), 0, t, data)
            except Exception as exc:  # noqa: BLE001 - skipped, never raised
                self._drop(topic, exc)
                return
            if len(self._buf) >= self._chunk_size:
                self._flush_locked()
        self._deliver()

    # ------------------------------------------------------------------ time
    def _anchor_locked(self, link_ns: int) -> None:
        """Log times are Unix ns: link time plus the offset measured at the first record."""
        unix_ns = self._clock()
        self._offset = unix_ns - link_ns
        self._anchored = True
        self._set_meta_locked("recording", {
            "start_unix_ns": str(unix_ns), "start_link_ns": str(link_ns),
            "offset_ns": str(self._offset),
            "log_time": "unix_ns = link time_ns + offset_ns",
            "recorder": f"wukong-gcs {_VERSION}"})

    def _log_time_locked(self, link_ns: int | None) -> int:
        if link_ns is None:
            return self._clock()
        if not self._anchored:
            self._anchor_locked(link_ns)
        return link_ns + self._offset

    # ------------------------------------------------------------------ Foxglove views
    # Called with the lock held, after the message's own record. The JSON objects of the
    # location and transform views are kept per vehicle and updated in place (cheaper than
    # building nested dicts for every message; only ever touched under the lock).
    def _views_locked(self, sysid: int) -> _Views:
        views = self._views.get(sysid)
        if views is None:
            views = _Views(
                location=self._named_channel_locked(S.location_topic(sysid), S.LOCATION_SCHEMA),
                tf=self._named_channel_locked(S.tf_topic(sysid), S.TF_SCHEMA))
            body = S.body_frame(sysid)
            views.fix["frame_id"] = body
            views.transform["parent_frame_id"] = S.local_frame(sysid)
            views.transform["child_frame_id"] = body
            self._views[sysid] = views
        return views

    def _location(self, msg: Message, t: int) -> None:
        f = msg.fields
        views = self._views_locked(msg.sysid)
        fix = views.fix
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
        self._append_locked(views.location, msg.seq, t, _orjson_dumps(fix))

    def _attitude(self, msg: Message, t: int) -> None:
        f = msg.fields
        roll, pitch, yaw = f["roll"], f["pitch"], f["yaw"]
        if not math.isfinite(roll + pitch + yaw):
            return
        views = self._views_locked(msg.sysid)
        transform = views.transform
        stamp = transform["timestamp"]
        stamp["sec"], stamp["nsec"] = divmod(t, 1_000_000_000)
        rotation = transform["rotation"]
        rotation["x"], rotation["y"], rotation["z"], rotation["w"] = quaternion(roll, pitch, yaw)
        translation = transform["translation"]
        translation["x"], translation["y"], translation["z"] = views.position
        self._append_locked(views.tf, msg.seq, t, _orjson_dumps(transform))

    def _local_position(self, msg: Message, t: int) -> None:
        f = msg.fields
        xyz = (f["x"], f["y"], f["z"])
        if math.isfinite(xyz[0] + xyz[1] + xyz[2]):
            self._views_locked(msg.sysid).position = xyz

    def _statustext(self, msg: Message, t: int) -> None:
        f = msg.fields
        text = f["text"]
        if not isinstance(text, str):
            text = bytes(text).decode("utf-8", "backslashreplace")
        text = text.rstrip("\x00")
        text_id = f.get("id", 0) or 0
        if text_id:  # MAVLink 2 long text: chunks of 50 bytes, the last one shorter
            key = (msg.sysid, msg.compid, text_id)
            parts = self._texts.setdefault(key, [])
            parts.append((f.get("chunk_seq", 0), text))
            if len(text.encode()) >= 50:
                while len(self._texts) > _MAX_PENDING_TEXTS:
                    self._texts.pop(next(iter(self._texts)))
                return
            del self._texts[key]
            text = "".join(part for _, part in sorted(parts))
        component = _COMPONENTS.get(msg.compid, str(msg.compid))
        sec, nsec = divmod(t, 1_000_000_000)
        self._append_locked(
            self._named_channel_locked(S.log_topic(msg.sysid), S.LOG_SCHEMA), msg.seq, t,
            dumps({"timestamp": {"sec": sec, "nsec": nsec},
                   "level": S.severity_level(f["severity"]), "message": text,
                   "name": f"sys{msg.sysid}/{component}", "file": "", "line": 0}))

    # ------------------------------------------------------------------ metadata
    def _set_meta_locked(self, name: str, values: Mapping[str, Any]) -> None:
        merged = {**self._meta.get(name, {}), **values}
        self._meta[name] = merged
        if metadata_strings(merged) != self._meta_written.get(name):
            self._meta_dirty.add(name)

    def _write_metadata_locked(self) -> None:
        for name in sorted(self._meta_dirty):
            strings = metadata_strings(self._meta[name])
            self._write_indexed_locked(Metadata(name=name, metadata=strings))
            self._meta_written[name] = strings
        self._meta_dirty.clear()

    # ------------------------------------------------------------------ writing
    def _run(self) -> None:
        """The flush thread: every half interval, when there is news, ask the ingest path to
        close the chunk (a flag it checks on its next record: a busy ingest thread would
        starve a thread waiting for the lock); do it here if the ingest path stays idle."""
        due = time.monotonic()
        while True:
            due += self._period  # a fixed rate: a slow fsync does not push the next flush back
            if self._stop.wait(max(due - time.monotonic(), 0.0)):
                break
            due = max(due, time.monotonic() - self._period)
            if self._stopped:
                break
            if not self._pending and not self._meta_dirty:
                continue
            self._flush_due = True
            if self._stop.wait(_GRACE_S):
                break  # close() flushes
            if self._flush_due:
                with self._lock:
                    if self._stopped:
                        break
                    if self._flush_due:
                        self._flush_locked()
            self._sync()
            self._deliver()
        self._deliver()

    def _flush_locked(self) -> None:
        self._flush_due = False
        try:
            self._finish_chunk_locked()
            self._write_metadata_locked()
            self._stream.flush()
        except Exception as exc:  # noqa: BLE001 - reported, never raised
            self._fail(exc)

    def _write(self, data: bytes | bytearray) -> None:
        self._stream.write(data)
        self._pos += len(data)

    def _write_indexed_locked(self, record: Attachment | Metadata) -> None:
        offset = self._pos
        data = _record_bytes(record)
        self._write(data)
        if isinstance(record, Attachment):
            self._attachment_indexes.append(AttachmentIndex(
                offset=offset, length=len(data), log_time=record.log_time,
                create_time=record.create_time, data_size=len(record.data), name=record.name,
                media_type=record.media_type))
        else:
            self._metadata_indexes.append(MetadataIndex(offset=offset, length=len(data),
                                                        name=record.name))

    def _finish_chunk_locked(self) -> None:
        """Compress the chunk being built, write it and its message indexes."""
        if not self._pending:
            return
        buf = self._buf
        crc = zlib.crc32(buf)
        payload = self._compress(buf) if self._compress is not None else bytes(buf)
        indexes = [(cid, lst) for cid, lst in self._indexes.items() if lst]
        start = min(min(lst[0::2]) for _, lst in indexes)
        end = max(max(lst[0::2]) for _, lst in indexes)
        compression = self._compression.encode()
        head = struct.pack("<QQQI", start, end, len(buf), crc)
        head += struct.pack("<I", len(compression)) + compression
        head += struct.pack("<Q", len(payload))
        chunk_start = self._pos
        self._write(struct.pack("<BQ", Opcode.CHUNK, len(head) + len(payload)) + head)
        self._write(payload)
        chunk_length = self._pos - chunk_start
        index_start = self._pos
        offsets: dict[int, int] = {}
        parts: list[bytes] = []
        size = 0
        totals = self._totals
        for cid, lst in indexes:
            times = lst[0::2]
            if times != sorted(times):  # readers expect each index in log-time order
                pairs = sorted(zip(times, lst[1::2], strict=True))
                lst[:] = [v for pair in pairs for v in pair]
            entries = _u64_le(lst)
            record = struct.pack("<BQHI", Opcode.MESSAGE_INDEX, 6 + len(entries), cid,
                                 len(entries)) + entries
            offsets[cid] = index_start + size
            size += len(record)
            parts.append(record)
            totals.per_channel[cid] = totals.per_channel.get(cid, 0) + len(lst) // 2
            lst.clear()
        self._write(b"".join(parts))
        self._chunk_indexes.append(ChunkIndex(
            message_start_time=start, message_end_time=end, chunk_start_offset=chunk_start,
            chunk_length=chunk_length, message_index_offsets=offsets, message_index_length=size,
            compression=self._compression, compressed_size=len(payload),
            uncompressed_size=len(buf)))
        totals.start = start if not totals.messages else min(totals.start, start)
        totals.end = max(totals.end, end)
        totals.messages += self._pending
        totals.chunks += 1
        self.messages_written = totals.messages
        self._buf = bytearray()
        self._pending = 0

    def _finish_locked(self) -> None:
        """Data end, the summary section (as mcap's Writer lays it out), footer, magic."""
        self._write(_record_bytes(DataEnd(data_section_crc=0)))
        summary_start = self._pos
        builder = RecordBuilder()
        offsets: list[SummaryOffset] = []
        totals = self._totals
        groups: list[tuple[Opcode, list[McapRecord]]] = [
            (Opcode.SCHEMA, list(self._schemas.values())),
            (Opcode.CHANNEL, list(self._channels.values())),
            (Opcode.STATISTICS, [Statistics(
                attachment_count=len(self._attachment_indexes),
                channel_count=len(self._channels),
                channel_message_counts=dict(totals.per_channel), chunk_count=totals.chunks,
                message_count=totals.messages, message_end_time=totals.end,
                message_start_time=totals.start, metadata_count=len(self._metadata_indexes),
                schema_count=len(self._schemas))]),
            (Opcode.CHUNK_INDEX, list(self._chunk_indexes)),
            (Opcode.ATTACHMENT_INDEX, list(self._attachment_indexes)),
            (Opcode.METADATA_INDEX, list(self._metadata_indexes)),
        ]
        for opcode, records in groups:
            if not records:
                continue
            group_start = builder.count
            for record in records:
                record.write(builder)
            offsets.append(SummaryOffset(group_opcode=opcode,
                                         group_start=summary_start + group_start,
                                         group_length=builder.count - group_start))
        summary_offset_start = summary_start + builder.count
        for offset in offsets:
            offset.write(builder)
        summary = builder.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start,
                                     summary_offset_start), crc)
        self._write(summary)
        self._write(_record_bytes(Footer(summary_start=summary_start,
                                         summary_offset_start=summary_offset_start,
                                         summary_crc=crc)) + MAGIC)

    # ------------------------------------------------------------------ errors
    def _fail(self, exc: Exception) -> None:
        """The stream failed: stop and drop everything from now on; `_deliver` reports it
        (once) when the lock is released."""
        self._stopped = True
        self._stop.set()
        self._buf = bytearray()
        self._pending = 0
        if self.error is None:
            self.error = exc
            self._undelivered = exc
            log.error("MCAP recording %s stopped: %s", self.path or "(stream)", exc)

    def _deliver(self) -> None:
        """Call on_error for a failure that was met with the lock held."""
        if self._undelivered is None:
            return
        with self._lock:
            exc, self._undelivered = self._undelivered, None
        if exc is not None and self._on_error is not None:
            try:
                self._on_error(exc)
            except Exception:  # noqa: BLE001 - a bad callback must not break the link
                log.exception("MCAP recorder on_error callback failed")

    def _drop(self, what: str, exc: Exception) -> None:
        self.dropped += 1
        if what not in self._drop_logged:
            self._drop_logged.add(what)
            log.warning("MCAP recorder skipped %s: %r", what, exc)

    @staticmethod
    def _fileno(stream: BinaryIO) -> int | None:
        try:
            return stream.fileno()
        except (AttributeError, OSError, ValueError):
            return None

    def _sync(self) -> None:
        """fsync, outside the lock (slow storage must not stall the ingest path)."""
        if self._fd is None or self._stopped and not self._closed:
            return
        try:
            os.fsync(self._fd)
        except OSError as exc:
            if exc.errno in (errno.EINVAL, errno.EBADF, errno.EROFS, errno.ENOTSUP):
                self._fd = None  # a pipe, a terminal, a closed file: nothing to sync
                return
            with self._lock:
                self._fail(exc)  # EIO, ENOSPC: the data did not reach the disk
        except ValueError:
            self._fd = None


def _close_at_exit(ref: weakref.ref[McapRecorder]) -> None:
    recorder = ref()
    if recorder is not None:
        recorder.close()


_DERIVED: dict[str, Callable[[McapRecorder, Message, int], None]] = {
    "GLOBAL_POSITION_INT": McapRecorder._location,
    "STATUSTEXT": McapRecorder._statustext,
    "ATTITUDE": McapRecorder._attitude,
    "LOCAL_POSITION_NED": McapRecorder._local_position,
}
