"""`log export --format jsonl`: one JSON object a line, in log order, as
`mavlogdump.py --format json --show-source` prints them:
`{"meta": {"type": "ATTITUDE", "timestamp": 1765540000.123456, "srcSystem": 1,
"srcComponent": 1}, "data": {...fields}}`. The one difference: NaN is `null` (mavlogdump
prints `NaN`, which is not JSON). Simulator truth and operator actions are included when
`--types` names them (`SIM_TRUTH`, `GCS_ACTIONS`), with the source 0/0.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from groundstation.telemetry.reader import ALL, Progress, Selection, open_selected

_TIME_PREFIX = b'{"_time_ns":'


def _data(raw: bytes) -> bytes:
    """The recorded JSON without its leading `_time_ns` (the recorder writes it first)."""
    if raw.startswith(_TIME_PREFIX):
        comma = raw.find(b",", len(_TIME_PREFIX))
        return b"{" + raw[comma + 1:] if comma > 0 else b"{}"
    return raw


def export_jsonl(path: str | Path, out_file: str | Path, selection: Selection = ALL,
                 progress: Progress | None = None) -> dict[str, Any]:
    kinds = frozenset({"mavlink"} if selection.types is None else
                      {"mavlink", "truth", "actions"})
    reader = open_selected(path, selection, kinds, progress)
    out = Path(out_file)
    out.parent.mkdir(parents=True, exist_ok=True)
    prefixes: dict[int, bytes] = {}
    lines = 0
    with open(out, "wb") as f:
        write = f.write
        for batch in reader.batches():
            for ch, t, _seq, data in batch:
                prefix = prefixes.get(ch.id)
                if prefix is None:
                    kind = ch.msg_name or {"truth": "SIM_TRUTH", "actions": "GCS_ACTIONS"}.get(
                        ch.kind, ch.topic)
                    prefix = prefixes[ch.id] = (b'{"meta":{"type":"%s","srcSystem":%d,'
                                                b'"srcComponent":%d,"timestamp":'
                                                % (kind.encode(), ch.sysid, ch.compid))
                sec, usec = divmod(t // 1000, 1_000_000)
                write(b'%b%d.%06d},"data":%b}\n' % (prefix, sec, usec, _data(bytes(data))))
                lines += 1
    return {"format": "jsonl", "out_dir": str(out.parent), "messages": lines,
            "files": [{"path": str(out), "type": "*", "rows": lines}],
            "problems": reader.contents.problems}
