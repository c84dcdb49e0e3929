"""An in-process byte pipe (``pipe:``): two connected ends, for tests and embedding."""

from __future__ import annotations

import collections
import threading


class PipeEndpoint:
    """One end of an in-process byte pipe; bytes written here become readable at the other end.

    Thread-safe. There is no file descriptor: :func:`wait_readable` polls ``pending()``.
    """

    def __init__(self, url: str = "pipe:") -> None:
        self.url = url
        self.other: PipeEndpoint | None = None
        self._inbox: collections.deque[bytes] = collections.deque()
        self._size = 0
        self._lock = threading.Lock()
        self.closed = False

    def fileno(self) -> int | None:
        return None

    def pending(self) -> int:
        """Bytes waiting to be read at this end."""
        with self._lock:
            return self._size

    def _deliver(self, data: bytes) -> None:
        with self._lock:
            if self.closed:
                return
            self._inbox.append(data)
            self._size += len(data)

    def read(self) -> bytes:
        with self._lock:
            data = b"".join(self._inbox)
            self._inbox.clear()
            self._size = 0
        return data

    def write(self, data: bytes) -> None:
        if data and not self.closed and self.other is not None:
            self.other._deliver(bytes(data))

    @property
    def peers(self) -> int:
        return int(self.other is not None and not self.other.closed and not self.closed)

    def close(self) -> None:
        with self._lock:
            self.closed = True
            self._inbox.clear()
            self._size = 0


def pipe_pair(url: str = "pipe:") -> tuple[PipeEndpoint, PipeEndpoint]:
    """Two connected pipe ends: ``a.write(b)`` makes ``b`` readable at ``b_end.read()``."""
    a, b = PipeEndpoint(url), PipeEndpoint(url)
    a.other, b.other = b, a
    return a, b
