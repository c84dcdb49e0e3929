"""Byte endpoints for ``wukong-gcs sim serve URL``: the emulated vehicle's side of a link.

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
    Connect out. The first connection is made in :func:`open_endpoint` (a refusal raises);
    if it drops later, a non-blocking reconnect is tried every second.
``/dev/ttyUSB0``, ``/dev/pts/5,921600``, ``serial:/dev/pts/5:921600``, ``COM3,57600``
    A serial device through pyserial, 921600 baud unless given.
``pipe:``
    An in-process byte pipe (see :func:`pipe_pair`); ``open_endpoint`` returns one end and
    the far end is its ``other`` attribute.

Every endpoint is non-blocking: ``read`` returns what is available now and ``write`` is best
effort. Neither raises because a peer went away. TCP and serial keep an unsent remainder in
an outgoing buffer flushed on the next read/write; when more than ``MAX_PENDING`` (1 MB) is
queued the link is considered stalled: a TCP client is dropped, a serial backlog discarded.
"""

from __future__ import annotations

import select
import time
from collections.abc import Iterable

from sim_backend.firmware.endpoints.base import (
    DEFAULT_BAUD,
    MAX_PENDING,
    PEER_TIMEOUT_S,
    POLL_S,
    Endpoint,
    EndpointError,
)
from sim_backend.firmware.endpoints.pipe import PipeEndpoint, pipe_pair
from sim_backend.firmware.endpoints.serial_port import SerialEndpoint
from sim_backend.firmware.endpoints.tcp import TcpInEndpoint, TcpOutEndpoint
from sim_backend.firmware.endpoints.udp import UdpInEndpoint, UdpOutEndpoint
from sim_backend.firmware.endpoints.url import parse_url

__all__ = ["DEFAULT_BAUD", "MAX_PENDING", "PEER_TIMEOUT_S", "Endpoint", "EndpointError",
           "PipeEndpoint", "SerialEndpoint", "TcpInEndpoint", "TcpOutEndpoint", "UdpInEndpoint",
           "UdpOutEndpoint", "open_endpoint", "parse_url", "pipe_pair", "wait_readable"]


def open_endpoint(url: str) -> Endpoint:
    """Open the vehicle side of ``url``; raises :class:`EndpointError` naming the URL."""
    parts = parse_url(url)
    kind = parts[0]
    if kind == "pipe":
        return pipe_pair(url)[0]  # the far end is .other
    if kind == "serial":
        return SerialEndpoint(url, str(parts[1]), int(parts[2]))
    host, port = str(parts[1]), int(parts[2])
    factory = {"udpin": UdpInEndpoint, "udpout": UdpOutEndpoint, "tcpin": TcpInEndpoint,
               "tcp": TcpOutEndpoint}[str(kind)]
    return factory(url, host, port)


def wait_readable(endpoints: Iterable[Endpoint], timeout: float) -> None:
    """Sleep up to ``timeout`` s, returning early once any endpoint has bytes to read.

    Endpoints with a file descriptor are watched with ``select``; those without (pipes, a
    TCP client while reconnecting) are polled every ``POLL_S`` through ``pending()`` if they
    have it.
    """
    fds: list[int] = []
    polled: list[Endpoint] = []
    for endpoint in endpoints:
        fd = endpoint.fileno()
        if fd is None:
            polled.append(endpoint)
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
        except (OSError, ValueError):  # an endpoint closed under us: do not spin
            time.sleep(step)
            return
        if readable:
            return
