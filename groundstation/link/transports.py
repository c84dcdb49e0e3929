"""The built-in transports of the ground station: UDP, TCP and serial (pyserial).

Connection strings are pymavlink's and MAVProxy's; other schemes (sim://, replay:) are
plug-ins (`groundstation.link.schemes`).
"""

from __future__ import annotations

import asyncio
import contextlib
import os

import serial

from groundstation.link.transport_base import (
    DataCallback,
    LinkUrl,
    LinkUrlError,
    LostCallback,
    Transport,
)

BUILTIN_KINDS = ("udpin", "udpout", "udp", "tcp", "tcpin")


def parse_builtin_url(url: str, plugins: tuple[str, ...] = ()) -> LinkUrl:
    """Connection strings as pymavlink and MAVProxy write them: UDP, TCP and serial.
    `plugins` names the plug-in schemes, for the error message."""
    if url.startswith(("/", "COM")) or url.startswith("serial:"):
        body = url[len("serial:"):] if url.startswith("serial:") else url
        path, _, baud = body.partition(",")
        if not baud and body.count(":") == 1 and url.startswith("serial:"):
            path, _, baud = body.partition(":")
        try:
            rate = int(baud) if baud else 921600
        except ValueError:
            raise LinkUrlError(f"{url}: baud rate {baud!r} is not a number") from None
        return LinkUrl("serial", path=path, baud=rate, raw=url)
    kind, sep, rest = url.partition(":")
    if not sep or kind not in BUILTIN_KINDS:
        more = "".join(f", {name}:" for name in plugins)
        raise LinkUrlError(f"{url}: expected udpin:, udpout:, tcp:, tcpin:, a serial device "
                           f"path{more}")
    host, sep, port_text = rest.rpartition(":")
    if not sep or not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise LinkUrlError(f"{url}: expected {kind}:HOST:PORT with a port 0-65535")
    return LinkUrl("udpin" if kind == "udp" else kind, host or "0.0.0.0", int(port_text),
                   raw=url)


def make_builtin_transport(url: LinkUrl, on_data: DataCallback,
                           on_lost: LostCallback) -> Transport:
    if url.kind in ("udpin", "udpout"):
        return UdpTransport(url, on_data, on_lost)
    if url.kind in ("tcp", "tcpin"):
        return TcpTransport(url, on_data, on_lost)
    if url.kind == "serial":
        return SerialTransport(url, on_data, on_lost)
    raise LinkUrlError(f"{url.raw}: {url.kind} is not a built-in transport")


class _Datagram(asyncio.DatagramProtocol):
    def __init__(self, owner: UdpTransport) -> None:
        self.owner = owner

    def datagram_received(self, data: bytes, addr) -> None:
        self.owner.peer = addr
        self.owner.on_data(data)

    def error_received(self, exc: Exception) -> None:
        pass  # ICMP port unreachable while the peer restarts: keep going


class UdpTransport(Transport):
    """udpin: listen and answer the last sender; udpout: send to the given address."""

    def __init__(self, url: LinkUrl, on_data: DataCallback, on_lost: LostCallback) -> None:
        super().__init__(url, on_data, on_lost)
        self.peer: tuple[str, int] | None = None
        self._transport: asyncio.DatagramTransport | None = None

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        if self.url.kind == "udpin":
            try:
                self._transport, _ = await loop.create_datagram_endpoint(
                    lambda: _Datagram(self), local_addr=(self.url.host, self.url.port))
            except OSError as exc:
                raise OSError(f"{self.url.raw}: {exc.strerror or exc}") from None
        else:
            self.peer = (self.url.host, self.url.port)
            self._transport, _ = await loop.create_datagram_endpoint(
                lambda: _Datagram(self), local_addr=("0.0.0.0", 0))
        self.is_open = True

    @property
    def local_port(self) -> int:
        return self._transport.get_extra_info("sockname")[1] if self._transport else 0

    def write(self, data: bytes) -> None:
        if self._transport is None or self.peer is None:
            return
        if self.url.kind == "udpout":
            self.peer = (self.url.host, self.url.port)
        self._transport.sendto(data, self.peer)

    async def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
        self._transport = None
        await super().close()

    @property
    def reconnects_by_reopening(self) -> bool:
        return False


class _Stream(asyncio.Protocol):
    def __init__(self, owner: TcpTransport) -> None:
        self.owner = owner

    def data_received(self, data: bytes) -> None:
        self.owner.on_data(data)

    def connection_lost(self, exc: Exception | None) -> None:
        self.owner._stream_lost(exc)


class TcpTransport(Transport):
    """tcp: connect out; tcpin: listen and take the latest client."""

    def __init__(self, url: LinkUrl, on_data: DataCallback, on_lost: LostCallback) -> None:
        super().__init__(url, on_data, on_lost)
        self._transport: asyncio.Transport | None = None
        self._server: asyncio.base_events.Server | None = None

    async def open(self) -> None:
        loop = asyncio.get_running_loop()
        if self.url.kind == "tcp":
            try:
                self._transport, _ = await loop.create_connection(
                    lambda: _Stream(self), self.url.host, self.url.port)
            except OSError as exc:
                raise OSError(f"{self.url.raw}: {exc.strerror or exc}") from None
        elif self._server is None:
            def factory() -> _Stream:
                return _Accepted(self)

            self._server = await loop.create_server(factory, self.url.host, self.url.port)
        self.is_open = True

    def _accepted(self, transport: asyncio.Transport) -> None:
        if self._transport is not None:
            self._transport.close()
        self._transport = transport

    def _stream_lost(self, exc: Exception | None) -> None:
        self._transport = None
        if self.url.kind == "tcp":
            self.is_open = False
        self.on_lost(f"{self.url.raw}: connection closed" + (f" ({exc})" if exc else ""))

    def write(self, data: bytes) -> None:
        if self._transport is not None and not self._transport.is_closing():
            self._transport.write(data)

    async def close(self) -> None:
        if self._transport is not None:
            self._transport.close()
        if self._server is not None:
            self._server.close()
            await self._server.wait_closed()
        self._transport = self._server = None
        await super().close()

    @property
    def reconnects_by_reopening(self) -> bool:
        return self.url.kind == "tcp"


class _Accepted(_Stream):
    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.owner._accepted(transport)  # type: ignore[arg-type]


class SerialTransport(Transport):
    """A serial port (or a pty) through pyserial, read by the event loop's reader."""

    def __init__(self, url: LinkUrl, on_data: DataCallback, on_lost: LostCallback) -> None:
        super().__init__(url, on_data, on_lost)
        self._port = None
        self._fd: int | None = None

    async def open(self) -> None:
        try:
            self._port = serial.Serial(self.url.path, self.url.baud, timeout=0, write_timeout=0)
        except (serial.SerialException, OSError) as exc:
            raise OSError(f"{self.url.raw}: {exc}") from None
        self._fd = self._port.fileno()
        asyncio.get_running_loop().add_reader(self._fd, self._readable)
        self.is_open = True

    def _readable(self) -> None:
        try:
            data = os.read(self._fd, 65536) if self._fd is not None else b""
        except BlockingIOError:
            return
        except OSError as exc:
            self._lost(f"{self.url.raw}: {exc.strerror or exc}")
            return
        if not data:
            self._lost(f"{self.url.raw}: device closed")
            return
        self.on_data(data)

    def _lost(self, reason: str) -> None:
        self._drop()
        self.on_lost(reason)

    def _drop(self) -> None:
        if self._fd is not None:
            with contextlib.suppress(Exception):
                asyncio.get_running_loop().remove_reader(self._fd)
        if self._port is not None:
            with contextlib.suppress(Exception):
                self._port.close()
        self._port = None
        self._fd = None
        self.is_open = False

    def write(self, data: bytes) -> None:
        if self._fd is None:
            return
        try:
            os.write(self._fd, data)
        except BlockingIOError:
            pass  # the port is full: telemetry is lossy by nature, commands are retried
        except OSError as exc:
            self._lost(f"{self.url.raw}: {exc.strerror or exc}")

    async def close(self) -> None:
        self._drop()
        await super().close()
