"""TCP endpoints: listen for any number of clients (``tcpin:``) or connect out (``tcp:``)."""

from __future__ import annotations

import errno
import select
import selectors
import socket
import time

from sim_backend.firmware.endpoints.base import (
    CHUNK,
    CONNECT_TIMEOUT_S,
    MAX_PENDING,
    RECONNECT_S,
    EndpointError,
    bind_error,
    resolve,
)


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
                data = self.sock.recv(CHUNK)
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


class TcpInEndpoint:
    """Listen for TCP clients; read from all, write to all, drop the ones that go away."""

    def __init__(self, url: str, host: str, port: int) -> None:
        self.url = url
        family, sockaddr = resolve(url, host, port, socket.SOCK_STREAM)
        self._listener = socket.socket(family, socket.SOCK_STREAM)
        try:
            self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._listener.bind(sockaddr)
            self._listener.listen(16)
        except OSError as exc:
            self._listener.close()
            raise bind_error(url, exc) from exc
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


class TcpOutEndpoint:
    """Connect to a TCP server; after a drop, retry every ``RECONNECT_S`` without blocking."""

    def __init__(self, url: str, host: str, port: int) -> None:
        self.url = url
        self._family, self._addr = resolve(url, host, port, socket.SOCK_STREAM)
        sock = socket.socket(self._family, socket.SOCK_STREAM)
        sock.settimeout(CONNECT_TIMEOUT_S)
        try:
            sock.connect(self._addr)
        except OSError as exc:
            sock.close()
            raise EndpointError(f"{url}: cannot connect: {exc.strerror or exc}") from exc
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
