"""UDP endpoints: listen (``udpin:``, ``udp:``) or send to a fixed address (``udpout:``)."""

from __future__ import annotations

import socket
import time

from sim_backend.firmware.endpoints.base import CHUNK, PEER_TIMEOUT_S, UDP_MAX, bind_error, resolve


class _UdpEndpoint:
    def __init__(self, url: str, family: int) -> None:
        self.url = url
        self._sock = socket.socket(family, socket.SOCK_DGRAM)
        self._sock.setblocking(False)
        if hasattr(socket, "SIO_UDP_CONNRESET"):  # Windows: no ECONNRESET from ICMP errors
            self._sock.ioctl(socket.SIO_UDP_CONNRESET, False)
        self._closed = False

    @property
    def local_address(self) -> tuple[str, int]:
        host, port = self._sock.getsockname()[:2]
        return host, port

    def fileno(self) -> int | None:
        return None if self._closed else self._sock.fileno()

    def _receive(self) -> list[tuple[bytes, tuple]]:
        """All datagrams waiting now; ICMP errors reported by the OS are skipped."""
        out: list[tuple[bytes, tuple]] = []
        if self._closed:
            return out
        for _ in range(10_000):  # bounded so a flood cannot stall the caller
            try:
                data, addr = self._sock.recvfrom(CHUNK)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ECONNREFUSED / ECONNRESET / unreachable: a peer went away
                continue
            out.append((data, addr))
        return out

    def _send(self, data: bytes, addr: tuple) -> None:
        for start in range(0, len(data), UDP_MAX):
            try:
                self._sock.sendto(data[start : start + UDP_MAX], addr)
            except OSError:  # full buffer, ICMP error, unreachable: best effort
                return

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._sock.close()


class UdpInEndpoint(_UdpEndpoint):
    """Listen on a UDP port; reply to the peers recently heard (see module doc)."""

    def __init__(self, url: str, host: str, port: int, peer_timeout: float = PEER_TIMEOUT_S):
        family, sockaddr = resolve(url, host, port, socket.SOCK_DGRAM)
        super().__init__(url, family)
        try:
            self._sock.bind(sockaddr)
        except OSError as exc:
            self._sock.close()
            raise bind_error(url, exc) from exc
        self.peer_timeout = peer_timeout
        self._heard: dict[tuple, float] = {}
        self._last: tuple | None = None

    def read(self) -> bytes:
        chunks = []
        now = time.monotonic()
        for data, addr in self._receive():
            self._heard[addr] = now
            self._last = addr
            chunks.append(data)
        return b"".join(chunks)

    def _targets(self) -> list[tuple]:
        cutoff = time.monotonic() - self.peer_timeout
        self._heard = {a: t for a, t in self._heard.items() if t >= cutoff or a == self._last}
        return list(self._heard)

    def write(self, data: bytes) -> None:
        if self._closed or not data:
            return
        for addr in self._targets():
            self._send(data, addr)

    @property
    def peers(self) -> int:
        return len(self._targets())


class UdpOutEndpoint(_UdpEndpoint):
    """Send to a fixed address from an ephemeral port; receive replies on the same socket."""

    def __init__(self, url: str, host: str, port: int) -> None:
        family, self._dest = resolve(url, host, port, socket.SOCK_DGRAM)
        super().__init__(url, family)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        self._sock.bind(("::" if family == socket.AF_INET6 else "0.0.0.0", 0))

    def read(self) -> bytes:
        return b"".join(data for data, _ in self._receive())

    def write(self, data: bytes) -> None:
        if not self._closed and data:
            self._send(data, self._dest)

    @property
    def peers(self) -> int:
        return 1
