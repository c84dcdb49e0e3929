"""A received MAVLink message as the ground station passes it around.

Decoded values are kept as the codec produced them (a tuple in field order) and turned into
a dict only when someone asks, so the ingest path pays for a dict once, where it is needed
(the recorder's JSON), and not per subscriber.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any


class Message:
    __slots__ = ("name", "msg_id", "sysid", "compid", "seq", "time_ns", "raw", "signed",
                 "_names", "_values", "_fields")

    def __init__(self, name: str, msg_id: int, sysid: int, compid: int, seq: int, time_ns: int,
                 raw: bytes, names: Sequence[str], values: Sequence[Any],
                 signed: bool = False) -> None:
        self.name = name
        self.msg_id = msg_id
        self.sysid = sysid
        self.compid = compid
        self.seq = seq
        self.time_ns = time_ns  # when it arrived, on the link's clock
        self.raw = raw  # the whole frame as received, signature included
        self.signed = signed
        self._names = names
        self._values = values
        self._fields: dict[str, Any] | None = None

    @property
    def fields(self) -> dict[str, Any]:
        if self._fields is None:
            self._fields = dict(zip(self._names, self._values, strict=True))
        return self._fields

    @property
    def values(self) -> Sequence[Any]:
        return self._values

    @property
    def fieldnames(self) -> Sequence[str]:
        return self._names

    def __getitem__(self, key: str) -> Any:
        return self.fields[key]

    def get(self, key: str, default: Any = None) -> Any:
        return self.fields.get(key, default)

    def __repr__(self) -> str:
        return f"Message({self.name} from {self.sysid}/{self.compid}: {self.fields})"

    @classmethod
    def from_pymavlink(cls, msg, time_ns: int) -> Message:
        """Wrap a pymavlink message (for sources that already decoded with pymavlink)."""
        names = msg.get_fieldnames()
        return cls(msg.get_type(), msg.get_msgId(), msg.get_srcSystem(), msg.get_srcComponent(),
                   msg.get_seq(), time_ns, bytes(msg.get_msgbuf()), names,
                   tuple(getattr(msg, n) for n in names),
                   signed=bool(getattr(msg, "_signed", False)))
