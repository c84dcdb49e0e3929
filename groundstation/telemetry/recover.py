"""`log recover`: a recording whose writer died (kill -9, power loss, full disk) has no
summary and maybe a half-written last chunk; this reads every whole record up to the first
damaged one and writes them again, with mcap's Writer, into a complete, indexed file.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from mcap.records import Attachment, Channel, DataEnd, Header, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from groundstation.telemetry.info import LogError, Scan, scan_records


def recover(path: str | Path, out_path: str | Path) -> dict[str, Any]:
    """Rewrite what is readable of `path` into `out_path`; returns {"messages", "channels",
    "last_ns", ...}. Raises LogError when `path` is not MCAP or cannot be opened."""
    src, dst = Path(path), Path(out_path)
    try:
        if dst.exists() and os.path.samefile(src, dst):
            raise LogError(f"{src}: the output must be another file")
        with open(src, "rb") as f:
            if f.read(8) != b"\x89MCAP0\r\n":
                raise LogError(f"{src}: not an MCAP file (bad magic)")
            f.seek(0)
            with open(dst, "wb") as out:
                result = _copy(f, out, str(src))
    except LogError:
        raise
    except OSError as exc:
        raise LogError(f"{exc.filename or src}: {exc.strerror or exc}") from None
    return result


def _copy(f: Any, out: Any, name: str) -> dict[str, Any]:
    scan = Scan()
    writer: Writer | None = None
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    messages = 0
    last_ns: int | None = None
    first_ns: int | None = None
    metadata = attachments = 0

    def started() -> Writer:
        nonlocal writer
        if writer is None:
            writer = Writer(out, compression=CompressionType.ZSTD)
            writer.start()
        return writer

    for record in scan_records(f, scan, name):
        if isinstance(record, Header):
            if writer is None:
                writer = Writer(out, compression=CompressionType.ZSTD)
                writer.start(profile=record.profile, library=record.library)
        elif isinstance(record, DataEnd):
            break  # the summary repeats what was read
        elif isinstance(record, Schema):
            if record.id not in schema_ids:
                schema_ids[record.id] = started().register_schema(record.name, record.encoding,
                                                                  record.data)
        elif isinstance(record, Channel):
            if record.id not in channel_ids:
                channel_ids[record.id] = started().register_channel(
                    record.topic, record.message_encoding, schema_ids.get(record.schema_id, 0),
                    dict(record.metadata))
        elif isinstance(record, Message):
            cid = channel_ids.get(record.channel_id)
            if cid is None:
                continue  # its channel record was lost with a damaged chunk
            started().add_message(cid, record.log_time, record.data, record.publish_time,
                                  record.sequence)
            messages += 1
            last_ns = record.log_time if last_ns is None else max(last_ns, record.log_time)
            first_ns = record.log_time if first_ns is None else min(first_ns, record.log_time)
        elif isinstance(record, Metadata):
            started().add_metadata(record.name, dict(record.metadata))
            metadata += 1
        elif isinstance(record, Attachment):
            started().add_attachment(record.create_time, record.log_time, record.name,
                                     record.media_type, record.data)
            attachments += 1
    started().finish()
    return {"messages": messages, "channels": len(channel_ids), "schemas": len(schema_ids),
            "first_ns": first_ns, "last_ns": last_ns, "metadata": metadata,
            "attachments": attachments, "was_complete": scan.data_end,
            "read_bytes": scan.good_bytes, "stopped_at": scan.error}
