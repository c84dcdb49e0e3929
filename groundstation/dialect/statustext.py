"""STATUSTEXT reassembly: MAVLink 2 sends a text longer than 50 bytes as chunks sharing an
`id`, numbered by `chunk_seq`; the last chunk is shorter than 50 bytes (or empty)."""

from __future__ import annotations

from collections.abc import Hashable

CHUNK_BYTES = 50  # bytes of text in one STATUSTEXT


def text_of(field: str | bytes | bytearray) -> str:
    """The text field as str, trailing NULs removed (pymavlink gives str or bytes)."""
    if not isinstance(field, str):
        field = bytes(field).decode("utf-8", "backslashreplace")
    return field.rstrip("\x00")


class StatusTextAssembler:
    """Collects chunks per (sender, id) and returns each text once it is complete.

    `add` returns the whole text when a message completes one (a text without an id is
    complete at once), else None. At most `max_pending` unfinished texts are kept, the oldest
    dropped first, so a sender that never finishes cannot grow memory."""

    def __init__(self, max_pending: int = 64) -> None:
        self.max_pending = max_pending
        self._parts: dict[Hashable, dict[int, str]] = {}

    def add(self, sender: Hashable, text: str | bytes, text_id: int = 0,
            chunk_seq: int = 0) -> str | None:
        text = text_of(text)
        if not text_id:
            return text
        key = (sender, text_id)
        parts = self._parts.setdefault(key, {})
        parts[chunk_seq] = text
        if len(text.encode()) >= CHUNK_BYTES:
            while len(self._parts) > self.max_pending:
                self._parts.pop(next(iter(self._parts)))
            return None
        del self._parts[key]
        return "".join(parts[k] for k in sorted(parts))

    def pending(self) -> list[tuple[Hashable, str]]:
        """(sender, text so far) of every unfinished text, oldest first."""
        return [(key[0], "".join(p[k] for k in sorted(p))) for key, p in self._parts.items()]
