"""Byte transports for ``wukong-gcs sim serve URL``: the emulated vehicle's side of a link.

Connection strings follow pymavlink / MAVProxy:

``udpin:HOST:PORT`` (alias ``udp:``)
    Bind and listen, like a flight controller on a UDP port (mavutil's ``udpin``). Replies go
    to every peer heard in the last ``peer_timeout`` seconds (10 s), so QGC and MAVProxy can
    be served at once. The most recent peer is kept even when it has gone quiet (as mavutil
    does), so a listen-only script keeps its telemetry. Writes before any peer are dropped.
``udpout:HOST:PORT``
    Send to that address from an ephemeral port; replies arrive on the same socket.
``tcpin:HOST:PORT``
    Listen and accept any number of clients. Bytes are read from every client, writes go to
    all of them; a client that disconnects is dropped silently.
``tcp:HOST:PORT``
    Connect out. The first connection is made in :func:`open_transport` (a refusal raises);
    if it drops later, a non-blocking reconnect is tried every second.
``/dev/ttyUSB0``, ``/dev/pts/5,921600``, ``serial:/dev/pts/5:921600``, ``COM3,57600``
    A serial device through pyserial, 921600 baud unless given.
``pipe:``
    An in-process byte pipe (see :func:`pipe_pair`); ``open_transport`` returns one end and
    the far end is its ``other`` attribute.

Every transport is non-blocking: ``read`` returns what is available now and ``write`` is best
effort. Neither raises because a peer went away. TCP and serial keep an unsent remainder in
an outgoing buffer flushed on the next read/write; when more than ``MAX_PENDING`` (1 MB) is
queued the link is considered stalled: a TCP client is dropped, a serial backlog discarded.
"""

from __future__ import annotations

import collections
import errno
import os
import re
import select
import selectors
import socket
import threading
import time
from collections.abc import Iterable
from typing import Protocol, runtime_checkable

import serial

DEFAULT_BAUD = 921600
PEER_TIMEOUT_S = 10.0
RECONNECT_S = 1.0
CONNECT_TIMEOUT_S = 3.0
MAX_PENDING = 1 << 20
POLL_S = 0.002
_UDP_MAX = 65507  # largest UDP payload over IPv4
_CHUNK = 65536


class TransportError(OSError):
    """A transport could not be opened; the message starts with the URL."""


@runtime_checkable
class Transport(Protocol):
    url: str

    def fileno(self) -> int | None: ...

    def read(self) -> bytes: ...

    def write(self, data: bytes) -> None: ...

    def close(self) -> None: ...

    @property
    def peers(self) -> int: ...


# --------------------------------------------------------------------------- URL parsing

_NET_SCHEMES = {  # mavutil's "udp:" listens, like udpin
    "udpin": "udpin",
    "udp": "udpin",
    "udpout": "udpout",
    "tcpin": "tcpin",
    "tcp": "tcp",
}
_WINDOWS_PORT = re.compile(r"COM\d+", re.IGNORECASE)


def parse_url(url: str) -> tuple[str | int, ...]:
    """Split a connection string into ``(kind, ...)``; ports and baud rates are ints.

    ``("udpin" | "udpout" | "tcpin" | "tcp", host, port)``, ``("serial", path, baud)`` or
    ``("pipe",)``. Raises :class:`TransportError` for anything malformed.
    """
    text = url.strip()
    if text == "pipe:" or text == "pipe":
        return ("pipe",)
    if text.startswith("serial:"):
        return _parse_serial(url, text[len("serial:") :], colon_baud=True)
    if text.startswith("/") or _WINDOWS_PORT.fullmatch(text.split(",")[0]):
        return _parse_serial(url, text, colon_baud=False)
    scheme, sep, rest = text.partition(":")
    if not sep:
        raise TransportError(f"{url}: malformed URL, expected SCHEME:HOST:PORT or a device path")
    if scheme not in _NET_SCHEMES:
        raise TransportError(
            f"{url}: unknown scheme {scheme!r} "
            "(expected udpin, udpout, tcpin, tcp, serial, pipe or a device path)"
        )
    kind = _NET_SCHEMES[scheme]
    host, port = _parse_host_port(url, rest, listen=kind in ("udpin", "tcpin"))
    return (kind, host, port)


def _parse_host_port(url: str, rest: str, listen: bool) -> tuple[str, int]:
    host, sep, port_text = rest.rpartition(":")
    if not sep:
        raise TransportError(f"{url}: malformed URL, expected HOST:PORT after the scheme")
    host = host.strip("[]")  # [::1]:14550
    if not host:
        if not listen:
            raise TransportError(f"{url}: missing host")
        host = "0.0.0.0"
    if not port_text.isdigit():
        raise TransportError(f"{url}: port {port_text!r} is not a number")
    port = int(port_text)
    low = 0 if listen else 1  # port 0 = any free port, only meaningful when binding
    if not low <= port <= 65535:
        raise TransportError(f"{url}: port {port} out of range {low}-65535")
    return host, port


def _parse_serial(url: str, text: str, colon_baud: bool) -> tuple[str, str, int]:
    path, baud_text = text, ""
    if "," in text:
        path, _, baud_text = text.rpartition(",")
    elif colon_baud and ":" in text:
        head, _, tail = text.rpartition(":")
        if tail.isdigit():
            path, baud_text = head, tail
    if not path:
        raise TransportError(f"{url}: missing serial device path")
    if not baud_text:
        return ("serial", path, DEFAULT_BAUD)
    if not baud_text.isdigit() or int(baud_text) <= 0:
        raise TransportError(f"{url}: baud rate {baud_text!r} is not a positive integer")
    return ("serial", path, int(baud_text))


def open_transport(url: str) -> Transport:
    """Open the vehicle side of ``url``; raises :class:`TransportError` naming the URL."""
    parts = parse_url(url)
    kind = parts[0]
    if kind == "pipe":
        return pipe_pair(url)[0]  # the far end is .other
    if kind == "serial":
        return SerialTransport(url, str(parts[1]), int(parts[2]))
    host, port = str(parts[1]), int(parts[2])
    factory = {"udpin": UdpIn, "udpout": UdpOut, "tcpin": TcpIn, "tcp": TcpOut}[str(kind)]
    return factory(url, host, port)


def _resolve(url: str, host: str, port: int, kind: socket.SocketKind) -> tuple:
    """First address for host:port as ``(family, sockaddr)``."""
    try:
        infos = socket.getaddrinfo(host, port, type=kind)
    except socket.gaierror as exc:
        raise TransportError(f"{url}: cannot resolve host {host!r}: {exc.strerror}") from exc
    family, _, _, _, sockaddr = infos[0]
    return family, sockaddr


def _bind_error(url: str, exc: OSError) -> TransportError:
    if exc.errno == errno.EADDRINUSE:
        reason = "address already in use (is another simulator or GCS on this port?)"
    elif exc.errno == errno.EADDRNOTAVAIL:
        reason = "address not available on this machine"
    elif exc.errno == errno.EACCES:
        reason = "permission denied (ports below 1024 need privileges)"
    else:
        reason = exc.strerror or str(exc)
    return TransportError(f"{url}: {reason}")


# --------------------------------------------------------------------------- UDP


class _UdpBase:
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
                data, addr = self._sock.recvfrom(_CHUNK)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # ECONNREFUSED / ECONNRESET / unreachable: a peer went away
                continue
            out.append((data, addr))
        return out

    def _send(self, data: bytes, addr: tuple) -> None:
        for start in range(0, len(data), _UDP_MAX):
            try:
                self._sock.sendto(data[start : start + _UDP_MAX], addr)
            except OSError:  # full buffer, ICMP error, unreachable: best effort
                return

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._sock.close()


class UdpIn(_UdpBase):
    """Listen on a UDP port; reply to the peers recently heard (see module doc)."""

    def __init__(self, url: str, host: str, port: int, peer_timeout: float = PEER_TIMEOUT_S):
        family, sockaddr = _resolve(url, host, port, socket.SOCK_DGRAM)
        super().__init__(url, family)
        try:
            self._sock.bind(sockaddr)
        except OSError as exc:
            self._sock.close()
            raise _bind_error(url, exc) from exc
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


class UdpOut(_UdpBase):
    """Send to a fixed address from an ephemeral port; receive replies on the same socket."""

    def __init__(self, url: str, host: str, port: int) -> None:
        family, self._dest = _resolve(url, host, port, socket.SOCK_DGRAM)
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


# --------------------------------------------------------------------------- TCP


class _TcpStream:
    """One non-blocking TCP connection with an outgoing backlog."""

    def __init__(self, sock: socket.socket) -> None:
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock = sock
        self.pending = bytearray()

    def recv(self) -> tuple[bytes, bool]:
        """``(bytes available now, still connected)``."""
        chunks = []
        while True:
            try:
                data = self.sock.recv(_CHUNK)
            except (BlockingIOError, InterruptedError):
                return b"".join(chunks), True
            except OSError:
                return b"".join(chunks), False
            if not data:
                return b"".join(chunks), False
            chunks.append(data)

    def send(self, data: bytes = b"") -> bool:
        """Queue and flush what the socket takes; False if the connection is dead or stalled."""
        self.pending += data
        while self.pending:
            try:
                sent = self.sock.send(self.pending)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                return False
            del self.pending[:sent]
        return len(self.pending) <= MAX_PENDING

    def close(self) -> None:
        self.sock.close()


class TcpIn:
    """Listen for TCP clients; read from all, write to all, drop the ones that go away."""

    def __init__(self, url: str, host: str, port: int) -> None:
        self.url = url
        family, sockaddr = _resolve(url, host, port, socket.SOCK_STREAM)
        self._listener = socket.socket(family, socket.SOCK_STREAM)
        try:
            self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._listener.bind(sockaddr)
            self._listener.listen(16)
        except OSError as exc:
            self._listener.close()
            raise _bind_error(url, exc) from exc
        self._listener.setblocking(False)
        # An epoll/kqueue selector has one fd that select() sees readable when the listener or
        # any client is: that is what fileno() hands out.
        self._selector = selectors.DefaultSelector()
        self._selector.register(self._listener, selectors.EVENT_READ)
        self._clients: list[_TcpStream] = []
        self._closed = False

    @property
    def local_address(self) -> tuple[str, int]:
        host, port = self._listener.getsockname()[:2]
        return host, port

    def fileno(self) -> int | None:
        selector_fileno = getattr(self._selector, "fileno", None)
        return None if self._closed or selector_fileno is None else selector_fileno()

    def _accept(self) -> None:
        while not self._closed:
            try:
                sock, _ = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ECONNABORTED: the client left before we accepted it
                continue
            client = _TcpStream(sock)
            self._clients.append(client)
            self._selector.register(sock, selectors.EVENT_READ)

    def _drop(self, client: _TcpStream) -> None:
        self._clients.remove(client)
        self._selector.unregister(client.sock)
        client.close()

    def read(self) -> bytes:
        self._accept()
        chunks = []
        for client in list(self._clients):
            data, alive = client.recv()
            chunks.append(data)
            if not alive or not client.send():
                self._drop(client)
        return b"".join(chunks)

    def write(self, data: bytes) -> None:
        self._accept()
        for client in list(self._clients):
            if not client.send(data):
                self._drop(client)

    @property
    def peers(self) -> int:
        self._accept()
        return len(self._clients)

    def close(self) -> None:
        if self._closed:
            return
        for client in list(self._clients):
            self._drop(client)
        self._closed = True
        self._selector.close()
        self._listener.close()


class TcpOut:
    """Connect to a TCP server; after a drop, retry every ``RECONNECT_S`` without blocking."""

    def __init__(self, url: str, host: str, port: int) -> None:
        self.url = url
        self._family, self._addr = _resolve(url, host, port, socket.SOCK_STREAM)
        sock = socket.socket(self._family, socket.SOCK_STREAM)
        sock.settimeout(CONNECT_TIMEOUT_S)
        try:
            sock.connect(self._addr)
        except OSError as exc:
            sock.close()
            raise TransportError(f"{url}: cannot connect: {exc.strerror or exc}") from exc
        self._stream: _TcpStream | None = _TcpStream(sock)
        self._connecting: socket.socket | None = None
        self._next_attempt = 0.0
        self._attempt_started = 0.0
        self._closed = False

    def fileno(self) -> int | None:
        return None if self._closed or self._stream is None else self._stream.sock.fileno()

    def _lost(self) -> None:
        if self._stream is not None:
            self._stream.close()
            self._stream = None
        self._next_attempt = time.monotonic() + RECONNECT_S

    def _reconnect(self) -> None:
        """Advance a non-blocking reconnect; called while there is no stream."""
        now = time.monotonic()
        if self._connecting is None:
            if now < self._next_attempt:
                return
            self._connecting = socket.socket(self._family, socket.SOCK_STREAM)
            self._connecting.setblocking(False)
            self._connecting.connect_ex(self._addr)
            self._attempt_started = now
        _, writable, _ = select.select([], [self._connecting], [], 0)
        if writable:
            failed = self._connecting.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
        elif now - self._attempt_started > CONNECT_TIMEOUT_S:
            failed = errno.ETIMEDOUT
        else:
            return
        sock, self._connecting = self._connecting, None
        if failed:
            sock.close()
            self._next_attempt = now + RECONNECT_S
        else:
            self._stream = _TcpStream(sock)

    def read(self) -> bytes:
        if self._closed:
            return b""
        if self._stream is None:
            self._reconnect()
            return b""
        data, alive = self._stream.recv()
        if not alive or not self._stream.send():
            self._lost()
        return data

    def write(self, data: bytes) -> None:
        if self._closed:
            return
        if self._stream is None:
            self._reconnect()
        if self._stream is not None and not self._stream.send(data):
            self._lost()

    @property
    def peers(self) -> int:
        return 0 if self._stream is None else 1

    def close(self) -> None:
        self._closed = True
        self._lost()
        if self._connecting is not None:
            self._connecting.close()
            self._connecting = None


# --------------------------------------------------------------------------- serial


class SerialTransport:
    """A serial port (or pty) through pyserial; raw non-blocking I/O on the fd where there is one.

    pyserial's own ``write`` spins on EAGAIN even with ``write_timeout=0``, so on POSIX the bytes
    go through ``os.write`` and a short write leaves the remainder in an outbox.
    """

    def __init__(self, url: str, path: str, baud: int) -> None:
        self.url = url
        try:
            self._port = serial.Serial(path, baud, timeout=0, write_timeout=0)
        except (OSError, ValueError) as exc:
            raise TransportError(f"{url}: {_serial_reason(path, exc)}") from exc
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
            return os.read(self._fd, _CHUNK)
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


# --------------------------------------------------------------------------- pipe


class PipeEnd:
    """One end of an in-process byte pipe; bytes written here become readable at the other end.

    Thread-safe. There is no file descriptor: :func:`wait_readable` polls ``pending()``.
    """

    def __init__(self, url: str = "pipe:") -> None:
        self.url = url
        self.other: PipeEnd | None = None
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


def pipe_pair(url: str = "pipe:") -> tuple[PipeEnd, PipeEnd]:
    """Two connected pipe ends: ``a.write(b)`` makes ``b`` readable at ``b_end.read()``."""
    a, b = PipeEnd(url), PipeEnd(url)
    a.other, b.other = b, a
    return a, b


# --------------------------------------------------------------------------- waiting


def wait_readable(transports: Iterable[Transport], timeout: float) -> None:
    """Sleep up to ``timeout`` s, returning early once any transport has bytes to read.

    Transports with a file descriptor are watched with ``select``; those without (pipes, a
    TCP client while reconnecting) are polled every ``POLL_S`` through ``pending()`` if they
    have it.
    """
    fds: list[int] = []
    polled: list[Transport] = []
    for transport in transports:
        fd = transport.fileno()
        if fd is None:
            polled.append(transport)
        else:
            fds.append(fd)
    deadline = time.monotonic() + max(timeout, 0.0)
    while True:
        if any(getattr(t, "pending", lambda: 0)() for t in polled):
            return
        left = deadline - time.monotonic()
        if left <= 0:
            return
        step = min(left, POLL_S) if polled else left
        if not fds:
            time.sleep(step)
            continue
        try:
            readable, _, _ = select.select(fds, [], [], step)
        except (OSError, ValueError):  # a transport closed under us: do not spin
            time.sleep(step)
            return
        if readable:
            return
