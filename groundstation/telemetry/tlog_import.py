"""`log import FILE.tlog -o FILE.mcap`: a telemetry log of QGroundControl, MAVProxy or our own
export becomes a recording with the channels of a live one (the recorder writes it).

A tlog is, for each frame, an 8-byte big-endian Unix time in µs and the frame as received.
Each frame is decoded with the ground station's codec and recorded at its tlog time (the
recording's offset is 0: log time = tlog time), so `log export --format tlog` gives the same
bytes back. A frame of a message id outside the dialect keeps its bytes (channel
`/mavlink/<sys>/<comp>/UNKNOWN_<id>`, no fields); a frame whose CRC fails is left out and
counted. Damage between frames is skipped up to the next plausible record and reported; a
file cut inside its last frame keeps every whole frame.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from groundstation.link.codec import DECODERS, MavlinkCodec, x25_crc
from groundstation.link.messages import Message
from groundstation.telemetry.info import LogError
from groundstation.telemetry.recorder import McapRecorder

_STAMP = struct.Struct(">Q")
_RESYNC_WINDOW_US = 24 * 3600 * 1_000_000  # a record's time must be within a day of the last
_YEAR_2000_US, _YEAR_2100_US = 946_684_800_000_000, 4_102_444_800_000_000


@dataclass
class ImportStats:
    frames: int = 0
    unknown_ids: int = 0
    bad_crc: int = 0
    skipped_bytes: int = 0
    problems: list[str] = field(default_factory=list)


def frame_length(buf: bytes, at: int) -> int | None:
    """Length of the frame starting at `at` from its header, None if it is no frame start."""
    if at + 3 > len(buf):
        return None
    magic = buf[at]
    if magic == 0xFD:
        return 12 + buf[at + 1] + (13 if buf[at + 2] & 0x01 else 0)
    if magic == 0xFE:
        return 8 + buf[at + 1]
    return None


def _crc_ok(frame: bytes) -> bool | None:
    """True/False for a known message id, None when the dialect does not know the id."""
    if frame[0] == 0xFD:
        msg_id = frame[7] | frame[8] << 8 | frame[9] << 16
        end = 10 + frame[1]
    else:
        msg_id = frame[5]
        end = 6 + frame[1]
    decoder = DECODERS.get(msg_id)
    if decoder is None:
        return None
    return x25_crc(frame[1:end] + decoder.crc_extra) == frame[end] | frame[end + 1] << 8


class _TlogScanner:
    """Yields (time_us, frame) of a tlog buffer, resyncing after damage."""

    def __init__(self, buf: bytes, name: str, stats: ImportStats) -> None:
        self.buf, self.name, self.stats = buf, name, stats

    def _plausible(self, at: int, last_us: int | None) -> bool:
        """A record to start or resync at: a time within a day of the last one (or in
        2000..2100 for the first) and a frame whose CRC checks (a known message id)."""
        n = frame_length(self.buf, at + 8)
        if n is None or at + 8 + n > len(self.buf):
            return False
        t = _STAMP.unpack_from(self.buf, at)[0]
        if last_us is not None and abs(t - last_us) > _RESYNC_WINDOW_US:
            return False
        if last_us is None and not _YEAR_2000_US <= t <= _YEAR_2100_US:
            return False
        return _crc_ok(self.buf[at + 8:at + 8 + n]) is True

    def frames(self):
        buf, stats = self.buf, self.stats
        pos, last_us = 0, None
        while pos < len(buf):
            if len(buf) - pos < 8 + 3:
                stats.problems.append(f"truncated: {len(buf) - pos} bytes after byte {pos} "
                                      f"are not a whole record")
                return
            n = frame_length(buf, pos + 8)
            if n is not None and pos + 8 + n > len(buf):
                stats.problems.append(f"truncated: the last frame (at byte {pos}) is cut short")
                return
            if n is None or (last_us is None and not self._plausible(pos, None)):
                start = pos
                pos += 1
                while pos < len(buf) - 10 and not self._plausible(pos, last_us):
                    pos += 1
                if pos >= len(buf) - 10:
                    if last_us is None:
                        raise LogError(f"{self.name}: not a tlog (no timestamped MAVLink frame "
                                       f"found)")
                    stats.problems.append(f"damaged from byte {start} to the end: skipped")
                    stats.skipped_bytes += len(buf) - start
                    return
                stats.skipped_bytes += pos - start
                stats.problems.append(f"damaged bytes {start}..{pos - 1} skipped")
                continue
            t = _STAMP.unpack_from(buf, pos)[0]
            yield t, buf[pos + 8:pos + 8 + n]
            last_us = t
            pos += 8 + n


def import_tlog(path: str | Path, out_path: str | Path) -> dict[str, Any]:
    src, dst = Path(path), Path(out_path)
    if dst.exists() and src.exists() and dst.resolve() == src.resolve():
        raise LogError(f"{src}: the output must be another file")
    try:
        buf = src.read_bytes()
    except OSError as exc:
        raise LogError(f"{src}: {exc.strerror or exc}") from None
    if not buf:
        raise LogError(f"{src}: not a tlog (empty)")
    stats = ImportStats()
    frames = _TlogScanner(buf, str(src), stats).frames()
    first = next(frames, None)
    if first is None:
        raise LogError(f"{src}: not a tlog (no whole record)")
    now = [first[0] * 1000]
    codec = MavlinkCodec(clock_ns=lambda: now[0])
    try:
        recorder = McapRecorder.open(dst, clock_unix_ns=lambda: first[0] * 1000,
                                     flush_interval_s=None, fsync=False)
    except OSError as exc:
        raise LogError(f"{dst}: {exc.strerror or exc}") from None
    start_us = end_us = first[0]
    try:
        recorder.set_vehicle_info({"imported_from": src.name})

        def one(t_us: int, frame: bytes) -> None:
            nonlocal end_us
            now[0] = t_us * 1000
            end_us = t_us
            ok = _crc_ok(frame)
            if ok is None:
                recorder.record(_unknown(frame, now[0]))
                stats.unknown_ids += 1
                stats.frames += 1
                return
            msgs = codec.feed(frame)
            codec.reset()
            if not msgs or msgs[0].raw != frame:
                stats.bad_crc += 1
                return
            recorder.record(msgs[0])
            stats.frames += 1

        one(*first)
        for t_us, frame in frames:
            one(t_us, frame)
    finally:
        recorder.close()
    if recorder.error is not None:
        raise LogError(f"{dst}: {recorder.error}")
    if stats.bad_crc:
        stats.problems.append(f"{stats.bad_crc} frame(s) with a bad CRC left out")
    return {"ok": True, "output": str(dst), "frames": stats.frames,
            "unknown_ids": stats.unknown_ids, "bad_crc": stats.bad_crc,
            "skipped_bytes": stats.skipped_bytes, "start_us": start_us, "end_us": end_us,
            "problems": stats.problems}


def _unknown(frame: bytes, t_ns: int) -> Message:
    if frame[0] == 0xFD:
        seq, sysid, compid = frame[4], frame[5], frame[6]
        msg_id = frame[7] | frame[8] << 8 | frame[9] << 16
    else:
        seq, sysid, compid, msg_id = frame[2], frame[3], frame[4], frame[5]
    return Message(f"UNKNOWN_{msg_id}", msg_id, sysid, compid, seq, t_ns, bytes(frame), (), ())
