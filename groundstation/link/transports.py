"""asyncio byte transports for the ground station: UDP, TCP, serial (pyserial) and sim://.

Each transport opens, delivers bytes to `on_data`, writes without blocking, and calls `on_lost`
when the other side goes away (TCP close, serial unplug). Reopening is the Connection's job:
it calls `open()` again, so a transport holds no reconnect policy of its own.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
from collections.abc import Callable
from dataclasses import dataclass

DataCallback = Callable[[bytes], None]
LostCallback = Callable[[str], None]


class LinkUrlError(ValueError):
    pass


@dataclass(frozen=True)
class LinkUrl:
    kind: str  # udpin, udpout, tcp, tcpin, serial, sim
    host: str = ""
    port: int = 0
    path: str = ""
    baud: int = 921600
    raw: str = ""


def parse_link_url(url: str) -> LinkUrl:
    """Connection strings as pymavlink and MAVProxy write them, plus sim:// and replay:."""
    if url.startswith("sim://"):
        return LinkUrl("sim", raw=url)
    if url.startswith("replay:"):
        return LinkUrl("replay", raw=url)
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
    if not sep or kind not in ("udpin", "udpout", "udp", "tcp", "tcpin"):
        raise LinkUrlError(f"{url}: expected udpin:, udpout:, tcp:, tcpin:, a serial device "
                           "path or sim://")
    host, sep, port_text = rest.rpartition(":")
    if not sep or not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise LinkUrlError(f"{url}: expected {kind}:HOST:PORT with a port 0-65535")
    return LinkUrl("udpin" if kind == "udp" else kind, host or "0.0.0.0", int(port_text),
                   raw=url)


class Transport:
    def __init__(self, url: LinkUrl, on_data: DataCallback, on_lost: LostCallback) -> None:
        self.url = url
        self.on_data = on_data
        self.on_lost = on_lost
        self.is_open = False

    async def open(self) -> None:
        raise NotImplementedError

    def write(self, data: bytes) -> None:
        raise NotImplementedError

    async def close(self) -> None:
        self.is_open = False

    @property
    def reconnects_by_reopening(self) -> bool:
        """True where a lost link needs open() again (stream links), False for UDP."""
        return True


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
        import serial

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


class TaskTransport(Transport):
    """A link served by one task of this process (sim://, replay:): open() starts `_run`,
    close() cancels it; never lost, so nothing to reopen."""

    def __init__(self, url: LinkUrl, on_data: DataCallback, on_lost: LostCallback) -> None:
        super().__init__(url, on_data, on_lost)
        self._task: asyncio.Task | None = None

    def _start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._run())
        self.is_open = True

    async def _run(self) -> None:
        raise NotImplementedError

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        self._task = None
        await super().close()

    @property
    def reconnects_by_reopening(self) -> bool:
        return False


class SimTransport(TaskTransport):
    """sim://: the emulated firmware in this process, paced at `speedup`, bytes only."""

    def __init__(self, url: LinkUrl, on_data: DataCallback, on_lost: LostCallback,
                 firmware=None, speedup: float | None = None) -> None:
        super().__init__(url, on_data, on_lost)
        from groundstation.link.sim_link import make_firmware, parse_sim_url

        opts = parse_sim_url(url.raw)
        self.firmware = firmware if firmware is not None else make_firmware(url.raw)
        if speedup is None:
            speedup = float(opts.get("speedup", "1"))
        self.speedup = speedup

    async def open(self) -> None:
        self._start()

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        fw = self.firmware
        wall0, sim0 = loop.time(), fw.vehicle.t_ns
        while True:
            target = sim0 + int((loop.time() - wall0) * self.speedup * 1e9)
            due = (target - fw.vehicle.t_ns) // 20_000_000
            for _ in range(int(min(due, 25))):
                fw.step()
                data = fw.take_output()
                if data:
                    self.on_data(data)
            if due > 25:
                wall0, sim0 = loop.time(), fw.vehicle.t_ns
            await asyncio.sleep(0.02 / self.speedup if due <= 0 else 0)

    def write(self, data: bytes) -> None:
        self.firmware.receive(data)

    def clock_ns(self) -> int:
        """The simulated clock: the Connection stamps received messages with it."""
        return self.firmware.vehicle.t_ns



def make_transport(url: str, on_data: DataCallback, on_lost: LostCallback, **kw) -> Transport:
    parsed = parse_link_url(url)
    if parsed.kind in ("udpin", "udpout"):
        return UdpTransport(parsed, on_data, on_lost)
    if parsed.kind in ("tcp", "tcpin"):
        return TcpTransport(parsed, on_data, on_lost)
    if parsed.kind == "serial":
        return SerialTransport(parsed, on_data, on_lost)
    if parsed.kind == "replay":
        from groundstation.link.replay import ReplayTransport

        return ReplayTransport(parsed, on_data, on_lost, **kw)
    return SimTransport(parsed, on_data, on_lost, **kw)
