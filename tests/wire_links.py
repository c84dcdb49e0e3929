"""Real links for the firmware wire tests: a free UDP port, `serve()` in a thread, a lossy UDP
proxy, a pty bridge and a pymavlink mavutil GCS. Test code: MAVLink to the firmware only."""

from __future__ import annotations

import contextlib
import os
import pty
import random
import select
import socket
import threading
import time
import tty
from collections.abc import Iterator

from pymavlink import mavutil
from pymavlink.dialects.v20 import development as mavlink
from wire import GCS_COMPID, GCS_SYSID, LOCAL, GcsLink

from sim_backend.firmware.runtime import Firmware
from sim_backend.firmware.serve import serve


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((LOCAL, 0))
        return s.getsockname()[1]


@contextlib.contextmanager
def serving(url: str, firmware: Firmware | None = None, speedup: float = 1.0
            ) -> Iterator[Firmware]:
    """`serve(url, firmware)` in a thread; stopped (and joined) on exit."""
    fw = firmware if firmware is not None else Firmware()
    stop = threading.Event()
    ready = threading.Event()
    errors: list[BaseException] = []

    def run() -> None:
        try:
            serve(url, fw, speedup, stop=stop, on_ready=ready.set, handle_signals=False)
        except BaseException as exc:  # noqa: BLE001 - reported to the test
            errors.append(exc)
            ready.set()

    thread = threading.Thread(target=run, name=f"serve {url}", daemon=True)
    thread.start()
    assert ready.wait(10), "serve() never became ready"
    if errors:
        raise errors[0]
    try:
        yield fw
    finally:
        stop.set()
        thread.join(5)
        assert not thread.is_alive(), "serve() did not stop"
        if errors:
            raise errors[0]


class LossyUdpProxy:
    """Forward UDP datagrams between one client and a server, dropping `loss` of them in each
    direction (seeded). The client talks to `port`; the proxy talks to the server's port."""

    def __init__(self, server_port: int, loss: float = 0.2, seed: int = 0) -> None:
        self.server = (LOCAL, server_port)
        self.loss = loss
        self.rng_up = random.Random(seed)
        self.rng_down = random.Random(seed + 1)
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind((LOCAL, 0))
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind((LOCAL, 0))
        self.port = self.front.getsockname()[1]
        self.client: tuple | None = None
        self.forwarded = [0, 0]
        self.dropped = [0, 0]
        # (time, "up"/"down", message, seq or result, dropped) of the mission messages
        self.trace: list[tuple] = []
        self._parsers = [mavlink.MAVLink(None), mavlink.MAVLink(None)]
        for parser in self._parsers:
            parser.robust_parsing = True
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="lossy proxy", daemon=True)

    def __enter__(self) -> LossyUdpProxy:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(2)
        self.front.close()
        self.back.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            readable, _, _ = select.select([self.front, self.back], [], [], 0.05)
            for sock in readable:
                try:
                    data, addr = sock.recvfrom(65536)
                except OSError:
                    continue
                if sock is self.front:
                    self.client = addr
                    self._forward(0, self.rng_up, self.back, data, self.server)
                elif self.client is not None:
                    self._forward(1, self.rng_down, self.front, data, self.client)

    def _forward(self, way: int, rng: random.Random, sock: socket.socket, data: bytes,
                 dest: tuple) -> None:
        drop = rng.random() < self.loss
        for m in self._parsers[way].parse_buffer(data) or []:
            name = m.get_type()
            if name.startswith("MISSION_") and name != "MISSION_CURRENT":
                self.trace.append((round(time.monotonic(), 3), ("up", "down")[way], name[8:],
                                   getattr(m, "seq", getattr(m, "type", None)), drop))
        if drop:
            self.dropped[way] += 1
            return
        self.forwarded[way] += 1
        with contextlib.suppress(OSError):
            sock.sendto(data, dest)


def raw_pty() -> tuple[int, int]:
    master, slave = pty.openpty()
    tty.setraw(slave)
    return master, slave


class PtyBridge:
    """Two pty pairs joined master to master: each slave path is a serial port, and what one
    side writes the other reads, like a null-modem cable between two serial devices."""

    def __init__(self) -> None:
        self.a_master, self.a_slave = raw_pty()
        self.b_master, self.b_slave = raw_pty()
        self.a_path = os.ttyname(self.a_slave)
        self.b_path = os.ttyname(self.b_slave)
        for fd in (self.a_master, self.b_master):
            os.set_blocking(fd, False)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="pty bridge", daemon=True)

    def __enter__(self) -> PtyBridge:
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join(2)
        for fd in (self.a_master, self.b_master, self.a_slave, self.b_slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    def _run(self) -> None:
        peer = {self.a_master: self.b_master, self.b_master: self.a_master}
        pending = {self.a_master: bytearray(), self.b_master: bytearray()}  # to write to key
        while not self._stop.is_set():
            wants = [fd for fd, buf in pending.items() if buf]
            try:
                readable, writable, _ = select.select(list(peer), wants, [], 0.05)
            except (OSError, ValueError):
                return
            for fd in readable:
                with contextlib.suppress(BlockingIOError, OSError):
                    pending[peer[fd]] += os.read(fd, 65536)
            for fd in writable:
                with contextlib.suppress(BlockingIOError, OSError):
                    del pending[fd][:os.write(fd, pending[fd])]


def mavutil_link(url: str, signing_key: bytes | None = None, source_system: int = GCS_SYSID,
                 **kwargs) -> GcsLink:
    """A pymavlink mavutil connection as a GCS (255/190 by default, development dialect)."""
    # mavutil picks the MAVLink 2 build of a dialect only when MAVLINK20 is set; without it
    # the client would start in MAVLink 1 (no mission_type, no signing).
    before = os.environ.get("MAVLINK20")
    os.environ["MAVLINK20"] = "1"
    try:
        conn = mavutil.mavlink_connection(url, dialect="development",
                                          source_system=source_system,
                                          source_component=GCS_COMPID, **kwargs)
    finally:
        if before is None:
            del os.environ["MAVLINK20"]
    assert conn.WIRE_PROTOCOL_VERSION == "2.0", conn.WIRE_PROTOCOL_VERSION
    if signing_key is not None:
        conn.setup_signing(signing_key, sign_outgoing=True, link_id=1)
    link = GcsLink(conn)
    link.url = url
    return link
