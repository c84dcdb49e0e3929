"""A serial device or pty endpoint (``/dev/ttyUSB0``, ``serial:PATH:BAUD``, ``COM3,57600``)."""

from __future__ import annotations

import errno
import os

import serial

from sim_backend.firmware.endpoints.base import CHUNK, MAX_PENDING, EndpointError


class SerialEndpoint:
    """A serial port (or pty) through pyserial; raw non-blocking I/O on the fd where there is one.

    pyserial's own ``write`` spins on EAGAIN even with ``write_timeout=0``, so on POSIX the bytes
    go through ``os.write`` and a short write leaves the remainder in an outbox.
    """

    def __init__(self, url: str, path: str, baud: int) -> None:
        self.url = url
        try:
            self._port = serial.Serial(path, baud, timeout=0, write_timeout=0)
        except (OSError, ValueError) as exc:
            raise EndpointError(f"{url}: {_serial_reason(path, exc)}") from exc
        try:
            self._fd: int | None = self._port.fileno()
        except (AttributeError, OSError):
            self._fd = None
        self._outbox = bytearray()
        self._closed = False

    def fileno(self) -> int | None:
        return None if self._closed else self._fd

    def read(self) -> bytes:
        if self._closed:
            return b""
        self._flush()
        try:
            if self._fd is None:
                return self._port.read(self._port.in_waiting or 1)
            return os.read(self._fd, CHUNK)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:  # EIO: the other end of a pty closed, or a USB adapter unplugged
            return b""

    def write(self, data: bytes) -> None:
        if self._closed:
            return
        self._outbox += data
        self._flush()
        if len(self._outbox) > MAX_PENDING:  # the far side stopped reading: drop the backlog
            self._outbox.clear()

    def _flush(self) -> None:
        while self._outbox:
            try:
                if self._fd is None:
                    sent = self._port.write(bytes(self._outbox)) or 0
                else:
                    sent = os.write(self._fd, self._outbox)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                return
            if sent <= 0:
                return
            del self._outbox[:sent]

    @property
    def peers(self) -> int:
        return 1

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._port.close()


def _serial_reason(path: str, exc: Exception) -> str:
    code = getattr(exc, "errno", None)
    if code == errno.ENOENT or (code is None and not os.path.exists(path)):
        return f"no such serial device {path}"
    if code == errno.EACCES:
        return f"permission denied on {path} (is the user in the dialout group?)"
    if code == errno.EBUSY:
        return f"{path} is busy (opened by another program?)"
    return f"cannot open {path}: {exc}"
