"""`log export --format parquet`: one Parquet file per message type (and source) through
pyarrow, with typed columns: `timestamp` (timestamp[ns, UTC], the log time), `link_time_ns`
(int64), then each field with the arrow type of its C type (uint8 .. int64, float32,
float64, string for char arrays, list<T> for other arrays). Field units are in each field's
metadata (`units`), the schema name in the file's metadata. NaN stays null, as recorded.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import orjson
import pyarrow as pa
import pyarrow.json as pj
import pyarrow.parquet as pq

from groundstation.telemetry import schemas as S
from groundstation.telemetry.columns import EXPORTED_KINDS, Column, Namer, columns, with_extra_keys
from groundstation.telemetry.reader import ALL, ChannelInfo, Progress, Selection, open_selected

BATCH_ROWS = 65_536
_ARROW: dict[str, pa.DataType] = {
    "int8_t": pa.int8(), "uint8_t": pa.uint8(), "uint8_t_mavlink_version": pa.uint8(),
    "int16_t": pa.int16(), "uint16_t": pa.uint16(), "int32_t": pa.int32(),
    "uint32_t": pa.uint32(), "int64_t": pa.int64(), "uint64_t": pa.uint64(),
    "float": pa.float32(), "double": pa.float64(), "char": pa.string(), "string": pa.string(),
    "bool": pa.bool_(), "json": pa.string(),
}


def arrow_type(c: Column) -> pa.DataType:
    base = _ARROW.get(c.ctype, pa.string())
    return pa.list_(base) if c.length else base


class _Table:
    """One output file. MAVLink rows stay the recorded JSON text until a batch is written,
    then pyarrow's JSON reader parses the batch in C++ against the table's schema (no Python
    dict per message); other channels (free-form truth keys, action args) go through dicts."""

    def __init__(self, path: Path, ch: ChannelInfo, first: bytes) -> None:
        cols = columns(ch)
        self.fast = ch.kind == "mavlink"
        if not self.fast:
            cols = with_extra_keys(cols, orjson.loads(first))
        self.cols = cols
        self.path = path
        self.name = ch.msg_name or ch.topic
        self.fields = [pa.field(c.key, arrow_type(c), metadata={"units": c.units} if c.units
                                else None) for c in cols]
        self.schema = pa.schema([pa.field("timestamp", pa.timestamp("ns", tz="UTC")),
                                 pa.field("link_time_ns", pa.int64()), *self.fields],
                                metadata={"topic": ch.topic, "schema": ch.schema_name})
        self.parse = pj.ParseOptions(
            explicit_schema=pa.schema([pa.field(S.LINK_TIME_KEY, pa.int64()), *self.fields]),
            unexpected_field_behavior="ignore")
        self.writer = pq.ParquetWriter(path, self.schema, compression="zstd")
        self.times: list[int] = []
        self.docs: list[bytes] = []
        self.rows = 0
        self._json = [c.key for c in cols if c.ctype == "json"]

    def flush(self) -> None:
        if not self.docs:
            return
        stamps = pa.array(self.times, pa.timestamp("ns", tz="UTC"))
        parsed = None
        if self.fast:
            try:
                parsed = pj.read_json(pa.py_buffer(b"\n".join(self.docs)),
                                      parse_options=self.parse,
                                      read_options=pj.ReadOptions(block_size=1 << 24))
            except pa.ArrowInvalid:  # a value that does not fit its column: the slow path
                parsed = None
        if parsed is not None:
            arrays = [stamps, *(parsed.column(i).combine_chunks()
                                for i in range(parsed.num_columns))]
        else:
            arrays = [stamps, *self._python_columns()]
        self.writer.write_batch(pa.record_batch(arrays, schema=self.schema))
        self.rows += len(self.docs)
        self.times, self.docs = [], []

    def _python_columns(self) -> list[pa.Array]:
        objs = [orjson.loads(d) for d in self.docs]
        for key in self._json:  # free-form values (operator action args) as JSON text
            for o in objs:
                v = o.get(key)
                if v is not None and not isinstance(v, str):
                    o[key] = orjson.dumps(v).decode()
        arrays = [pa.array([o.get(S.LINK_TIME_KEY) for o in objs], pa.int64())]
        for c, f in zip(self.cols, self.fields, strict=True):
            arrays.append(pa.array([o.get(c.key) for o in objs], f.type))
        return arrays

    def close(self) -> None:
        self.writer.close()


def export_parquet(path: str | Path, out_dir: str | Path, selection: Selection = ALL,
                   progress: Progress | None = None) -> dict[str, Any]:
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    reader = open_selected(path, selection, EXPORTED_KINDS, progress)
    tables: dict[int, _Table] = {}
    namer = Namer()
    try:
        for batch in reader.batches():
            for ch, t, _seq, data in batch:
                table = tables.get(ch.id)
                if table is None:
                    table = tables[ch.id] = _Table(out / f"{namer.stem(ch)}.parquet", ch,
                                                   bytes(data))
                table.times.append(t)
                table.docs.append(data)
            for table in tables.values():
                if len(table.docs) >= BATCH_ROWS:
                    table.flush()
        for table in tables.values():
            table.flush()
    finally:
        for table in tables.values():
            table.close()
    return {"format": "parquet", "out_dir": str(out),
            "messages": sum(tb.rows for tb in tables.values()),
            "files": [{"path": str(tb.path), "type": tb.name, "rows": tb.rows}
                      for tb in tables.values()],
            "problems": reader.contents.problems}
