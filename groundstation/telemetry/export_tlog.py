"""`log export --format tlog`: the recorded frames byte for byte (see tlog.py for the
format), here with the `--types` and `--start/--end` filters of the other exports. Without
filters the output is exactly `export_tlog`'s.
"""

from __future__ import annotations

import base64
import struct
from pathlib import Path
from typing import Any

import orjson

from groundstation.dialect import mavlink
from groundstation.telemetry.reader import ALL, Progress, Selection, open_selected

_STAMP = struct.Struct(">Q")
_NAMES = {mid: cls.msgname for mid, cls in mavlink.mavlink_map.items()}


def export_tlog_file(path: str | Path, out_file: str | Path, selection: Selection = ALL,
                     progress: Progress | None = None) -> dict[str, Any]:
    types = selection.types
    raw_only = Selection(None, selection.start_s, selection.end_s)
    reader = open_selected(path, raw_only, frozenset({"raw"}), progress)
    out = Path(out_file)
    out.parent.mkdir(parents=True, exist_ok=True)
    frames = 0
    loads, b64 = orjson.loads, base64.b64decode
    with open(out, "wb") as f:
        write = f.write
        for batch in reader.batches():
            for _ch, t, _seq, data in batch:
                obj = loads(data)
                if types is not None and _NAMES.get(obj.get("msg_id"), "") not in types:
                    continue
                frame = b64(obj["frame_b64"])
                if frame:
                    write(_STAMP.pack(t // 1000) + frame)
                    frames += 1
    return {"format": "tlog", "out_dir": str(out.parent), "messages": frames,
            "files": [{"path": str(out), "type": "*", "rows": frames}],
            "problems": reader.contents.problems}
