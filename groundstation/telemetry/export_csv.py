"""`log export --format csv`: one CSV file per message type (and source), columns from the
channel's schema with units in the header (`roll [rad]`), arrays spread over `name[i]`
columns; the first column is `timestamp`, the log time in Unix seconds (µs resolution), as
mavlogdump writes it. NaN and infinities, which the recording keeps as null, are empty cells.
"""

from __future__ import annotations

import csv
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

import orjson

from groundstation.telemetry.columns import EXPORTED_KINDS, Column, Namer, columns, with_extra_keys
from groundstation.telemetry.reader import ALL, ChannelInfo, Progress, Selection, open_selected


def header(cols: list[Column]) -> list[str]:
    out = ["timestamp"]
    for c in cols:
        unit = f" [{c.units}]" if c.units else ""
        if c.length:
            out.extend(f"{c.key}[{i}]{unit}" for i in range(c.length))
        else:
            out.append(f"{c.key}{unit}")
    return out


def row_maker(cols: list[Column]) -> Callable[[dict[str, Any]], list[Any]]:
    """obj -> the cells after the timestamp. Scalars only: one list comprehension."""
    keys = [c.key for c in cols]
    if not any(c.length or c.ctype == "json" for c in cols):
        return lambda obj: [obj.get(k) for k in keys]
    spec = [(c.key, c.length, c.ctype == "json") for c in cols]

    def make(obj: dict[str, Any]) -> list[Any]:
        cells: list[Any] = []
        for key, length, is_json in spec:
            value = obj.get(key)
            if length:
                values = list(value) if isinstance(value, list) else []
                cells.extend(values[:length] + [None] * (length - len(values)))
            elif is_json and isinstance(value, dict | list):
                cells.append(orjson.dumps(value).decode())
            else:
                cells.append(value)
        return cells

    return make


class _Table:
    def __init__(self, path: Path, ch: ChannelInfo, first: dict[str, Any]) -> None:
        cols = columns(ch)
        if ch.kind != "mavlink":
            cols = with_extra_keys(cols, first)
        self.path = path
        self.name = ch.msg_name or ch.topic
        self.file: TextIO = open(path, "w", newline="", encoding="utf-8")  # noqa: SIM115
        self.writer = csv.writer(self.file)
        self.writer.writerow(header(cols))
        self.make = row_maker(cols)
        self.rows = 0


def export_csv(path: str | Path, out_dir: str | Path, selection: Selection = ALL,
               progress: Progress | None = None) -> dict[str, Any]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    reader = open_selected(path, selection, EXPORTED_KINDS, progress)
    tables: dict[int, _Table] = {}
    namer = Namer()
    loads = orjson.loads
    messages = 0
    try:
        for batch in reader.batches():
            for ch, t, _seq, data in batch:
                obj = loads(data)
                table = tables.get(ch.id)
                if table is None:
                    table = tables[ch.id] = _Table(out / f"{namer.stem(ch)}.csv", ch, obj)
                row = table.make(obj)
                sec, usec = divmod(t // 1000, 1_000_000)
                row.insert(0, f"{sec}.{usec:06d}")  # exact µs
                table.writer.writerow(row)
                table.rows += 1
        messages = sum(tb.rows for tb in tables.values())
    finally:
        for table in tables.values():
            table.file.close()
    return {"format": "csv", "out_dir": str(out), "messages": messages,
            "files": [{"path": str(tb.path), "type": tb.name, "rows": tb.rows}
                      for tb in tables.values()],
            "problems": reader.contents.problems}
