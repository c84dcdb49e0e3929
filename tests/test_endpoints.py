"""Byte endpoints of ``sim serve``: real sockets on 127.0.0.1, a real pty, pymavlink peers."""

from __future__ import annotations

import contextlib
import os
import pty
import select
import socket
import threading
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import development

from sim_backend.firmware.endpoints import (
    DEFAULT_BAUD,
    Endpoint,
    EndpointError,
    UdpInEndpoint,
    open_endpoint,
    parse_url,
    pipe_pair,
    wait_readable,
)

LOCAL = "127.0.0.1"


def heartbeat(system: int = 1, custom_mode: int = 0) -> bytes:
    mav = development.MAVLink(None, srcSystem=system, srcComponent=1)
    msg = mav.heartbeat_encode(
        development.MAV_TYPE_GROUND_ROVER, development.MAV_AUTOPILOT_GENERIC, 0, custom_mode, 4
    )
    return msg.pack(mav)


def parse(data: bytes) -> list:
    return development.MAVLink(None).parse_buffer(data) or []


def read_until(endpoint: Endpoint, min_bytes: int = 1, timeout: float = 5.0) -> bytes:
    data = b""
    deadline = time.monotonic() + timeout
    while len(data) < min_bytes and time.monotonic() < deadline:
        wait_readable([endpoint], 0.05)
        data += endpoint.read()
    return data


def free_port(kind: int = socket.SOCK_DGRAM) -> int:
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind((LOCAL, 0))
        return s.getsockname()[1]


def recv_exact(sock: socket.socket, n: int, timeout: float = 5.0) -> bytes:
    sock.settimeout(timeout)
    out = bytearray()
    while len(out) < n:
        chunk = sock.recv(n - len(out))
        assert chunk, "peer closed"
        out += chunk
    return bytes(out)


@pytest.fixture
def closing():
    opened: list = []
    yield opened.append
    for thing in opened:
        thing.close()


# --------------------------------------------------------------------------- parsing


@pytest.mark.parametrize(
    ("url", "parts"),
    [
        ("udpin:0.0.0.0:14550", ("udpin", "0.0.0.0", 14550)),
        ("udp:127.0.0.1:14550", ("udpin", "127.0.0.1", 14550)),
        ("udpin::14550", ("udpin", "0.0.0.0", 14550)),
        ("udpout:10.0.0.5:14550", ("udpout", "10.0.0.5", 14550)),
        ("tcpin:0.0.0.0:5760", ("tcpin", "0.0.0.0", 5760)),
        ("tcp:[::1]:5760", ("tcp", "::1", 5760)),
        ("/dev/ttyUSB0", ("serial", "/dev/ttyUSB0", DEFAULT_BAUD)),
        ("/dev/pts/5,57600", ("serial", "/dev/pts/5", 57600)),
        ("serial:/dev/pts/5:921600", ("serial", "/dev/pts/5", 921600)),
        ("serial:/dev/pts/5", ("serial", "/dev/pts/5", DEFAULT_BAUD)),
        ("COM3,115200", ("serial", "COM3", 115200)),
        ("pipe:", ("pipe",)),
    ],
)
def test_parse_url(url, parts):
    assert parse_url(url) == parts


@pytest.mark.parametrize(
    "url",
    [
        "",
        "nonsense",
        "udpin:",
        "udpin:14550",
        "udpin:127.0.0.1:abc",
        "udpin:127.0.0.1:70000",
        "udpout:127.0.0.1:0",
        "udpout::14550",
        "tcp:127.0.0.1:-1",
        "ftp:127.0.0.1:21",
        "serial:",
        "/dev/ttyUSB0,fast",
        "/dev/ttyUSB0,0",
    ],
)
def test_malformed_urls_name_the_url(url):
    with pytest.raises(EndpointError) as err:
        open_endpoint(url)
    assert str(err.value).startswith(f"{url}: ")


def test_busy_udp_port(closing):
    first = open_endpoint(f"udpin:{LOCAL}:0")
    closing(first)
    url = f"udpin:{LOCAL}:{first.local_address[1]}"
    with pytest.raises(EndpointError, match="already in use") as err:
        open_endpoint(url)
    assert url in str(err.value)


def test_busy_tcp_port(closing):
    first = open_endpoint(f"tcpin:{LOCAL}:0")
    closing(first)
    url = f"tcpin:{LOCAL}:{first.local_address[1]}"
    with pytest.raises(EndpointError, match="already in use") as err:
        open_endpoint(url)
    assert url in str(err.value)


def test_missing_serial_device():
    url = "/dev/wukong-no-such-device,57600"
    with pytest.raises(EndpointError, match="no such serial device") as err:
        open_endpoint(url)
    assert str(err.value).startswith(url)


def test_tcp_connect_refused_raises():
    url = f"tcp:{LOCAL}:{free_port(socket.SOCK_STREAM)}"
    with pytest.raises(EndpointError, match="cannot connect") as err:
        open_endpoint(url)
    assert url in str(err.value)


# --------------------------------------------------------------------------- UDP


def test_udpin_with_mavutil_client(closing):
    vehicle = open_endpoint(f"udpin:{LOCAL}:0")
    closing(vehicle)
    assert vehicle.peers == 0
    vehicle.write(heartbeat())  # no peer yet: dropped without error
    port = vehicle.local_address[1]
    gcs = mavutil.mavlink_connection(f"udpout:{LOCAL}:{port}", source_system=255)
    closing(gcs)
    gcs.mav.heartbeat_send(development.MAV_TYPE_GCS, development.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    msgs = parse(read_until(vehicle))
    assert [m.get_type() for m in msgs] == ["HEARTBEAT"]
    assert msgs[0].get_srcSystem() == 255
    assert vehicle.peers == 1

    vehicle.write(heartbeat(system=1, custom_mode=7))
    reply = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
    assert reply is not None
    assert reply.get_srcSystem() == 1 and reply.custom_mode == 7


def test_udpin_serves_every_recent_peer(closing):
    vehicle = UdpInEndpoint(f"udpin:{LOCAL}:0", LOCAL, 0, peer_timeout=0.3)
    closing(vehicle)
    addr = vehicle.local_address
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    closing(a)
    closing(b)
    a.sendto(b"from-a", addr)
    b.sendto(b"from-b", addr)
    data = read_until(vehicle, 12)
    assert sorted([data[:6], data[6:]]) == [b"from-a", b"from-b"]
    assert vehicle.peers == 2
    vehicle.write(b"hello")
    for peer in (a, b):
        peer.settimeout(5)
        assert peer.recv(100) == b"hello"

    time.sleep(0.4)  # both stale: only the most recent (b) is still served
    assert vehicle.peers == 1
    vehicle.write(b"again")
    assert b.recv(100) == b"again"
    a.setblocking(False)
    with pytest.raises(BlockingIOError):
        a.recv(100)


def test_udpin_peer_gone_icmp_unreachable(closing):
    vehicle = open_endpoint(f"udpin:{LOCAL}:0")
    closing(vehicle)
    peer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    peer.sendto(heartbeat(system=255), vehicle.local_address)
    assert read_until(vehicle)
    peer.close()  # the next datagrams to it bounce with ICMP port unreachable
    for _ in range(5):
        vehicle.write(heartbeat())
        time.sleep(0.01)
        assert vehicle.read() == b""
    assert vehicle.peers == 1


def test_udpout_with_mavutil_listener(closing):
    port = free_port()
    gcs = mavutil.mavlink_connection(f"udpin:{LOCAL}:{port}", source_system=255)
    closing(gcs)
    vehicle = open_endpoint(f"udpout:{LOCAL}:{port}")
    closing(vehicle)
    assert vehicle.peers == 1

    vehicle.write(heartbeat(system=1, custom_mode=3))
    msg = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
    assert msg is not None and msg.get_srcSystem() == 1 and msg.custom_mode == 3

    gcs.mav.heartbeat_send(development.MAV_TYPE_GCS, development.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    msgs = parse(read_until(vehicle))
    assert [m.get_srcSystem() for m in msgs] == [255]


def test_udpout_without_listener_never_raises(closing):
    vehicle = open_endpoint(f"udpout:{LOCAL}:{free_port()}")
    closing(vehicle)
    for _ in range(5):
        vehicle.write(heartbeat())
        time.sleep(0.01)
        assert vehicle.read() == b""


# --------------------------------------------------------------------------- TCP


def test_tcpin_two_mavutil_clients(closing):
    vehicle = open_endpoint(f"tcpin:{LOCAL}:0")
    closing(vehicle)
    url = f"tcp:{LOCAL}:{vehicle.local_address[1]}"
    first = mavutil.mavlink_connection(url, source_system=254)
    second = mavutil.mavlink_connection(url, source_system=255)
    closing(first)
    assert vehicle.peers == 2

    vehicle.write(heartbeat(custom_mode=1))
    for gcs in (first, second):
        msg = gcs.recv_match(type="HEARTBEAT", blocking=True, timeout=5)
        assert msg is not None and msg.custom_mode == 1

    first.mav.heartbeat_send(development.MAV_TYPE_GCS, development.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    second.mav.heartbeat_send(development.MAV_TYPE_GCS, development.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    data = b""
    deadline = time.monotonic() + 5
    while len(parse(data)) < 2 and time.monotonic() < deadline:
        wait_readable([vehicle], 0.05)
        data += vehicle.read()
    assert sorted(m.get_srcSystem() for m in parse(data)) == [254, 255]

    second.close()
    deadline = time.monotonic() + 5
    while vehicle.peers > 1 and time.monotonic() < deadline:
        vehicle.write(heartbeat(custom_mode=2))
        vehicle.read()
        time.sleep(0.01)
    assert vehicle.peers == 1
    vehicle.write(heartbeat(custom_mode=3))
    msg = first.recv_match(
        type="HEARTBEAT", blocking=True, timeout=5, condition="HEARTBEAT.custom_mode==3"
    )
    assert msg is not None


def test_tcpin_large_write_is_buffered_then_flushed(closing):
    vehicle = open_endpoint(f"tcpin:{LOCAL}:0")
    closing(vehicle)
    client = socket.create_connection(vehicle.local_address)
    closing(client)
    payload = bytes(range(256)) * 2048  # 512 KiB, more than one socket buffer holds
    vehicle.write(payload)
    received = bytearray()
    client.settimeout(0.05)
    deadline = time.monotonic() + 10
    while len(received) < len(payload) and time.monotonic() < deadline:
        vehicle.read()  # flushes the backlog
        with contextlib.suppress(TimeoutError):
            received += client.recv(1 << 16)
    assert bytes(received) == payload
    assert vehicle.peers == 1


def test_tcpin_drops_a_stalled_client(closing):
    vehicle = open_endpoint(f"tcpin:{LOCAL}:0")
    closing(vehicle)
    client = socket.create_connection(vehicle.local_address)
    client.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
    closing(client)
    assert vehicle.peers == 1
    chunk = b"x" * 65536
    for _ in range(200):  # 12.5 MiB never read by the client
        vehicle.write(chunk)
        if vehicle.peers == 0:
            break
    assert vehicle.peers == 0


def test_tcpin_fileno_wakes_on_client_data(closing):
    vehicle = open_endpoint(f"tcpin:{LOCAL}:0")
    closing(vehicle)
    client = socket.create_connection(vehicle.local_address)
    closing(client)
    assert vehicle.peers == 1
    start = time.monotonic()
    wait_readable([vehicle], 0.2)
    assert time.monotonic() - start >= 0.15  # nothing to read yet
    client.sendall(b"ping")
    start = time.monotonic()
    wait_readable([vehicle], 2.0)
    assert time.monotonic() - start < 1.0
    assert vehicle.read() == b"ping"


def test_tcp_out_reconnects(closing):
    server = socket.create_server((LOCAL, 0))
    closing(server)
    vehicle = open_endpoint(f"tcp:{LOCAL}:{server.getsockname()[1]}")
    closing(vehicle)
    conn, _ = server.accept()
    vehicle.write(b"one")
    assert recv_exact(conn, 3) == b"one"
    conn.sendall(b"up")
    assert read_until(vehicle, 2) == b"up"

    conn.close()
    deadline = time.monotonic() + 5
    while vehicle.peers and time.monotonic() < deadline:
        vehicle.read()
        time.sleep(0.01)
    assert vehicle.peers == 0
    vehicle.write(b"lost")  # no connection: dropped

    server.setblocking(False)
    again = None
    deadline = time.monotonic() + 5
    while vehicle.peers == 0 and time.monotonic() < deadline:
        vehicle.read()
        time.sleep(0.02)
        if again is None:
            with contextlib.suppress(BlockingIOError):
                again, _ = server.accept()
    assert vehicle.peers == 1 and again is not None
    closing(again)
    vehicle.write(b"two")
    assert recv_exact(again, 3) == b"two"


# --------------------------------------------------------------------------- serial


def test_serial_over_pty(closing):
    master, slave = pty.openpty()
    vehicle = open_endpoint(os.ttyname(slave) + ",921600")
    closing(vehicle)
    assert vehicle.fileno() is not None and vehicle.peers == 1

    raw = bytes(range(256))  # raw mode: no CR/LF translation, no signals, no XON/XOFF
    os.write(master, raw)
    assert read_until(vehicle, len(raw)) == raw

    os.write(master, heartbeat(system=255))
    msgs = parse(read_until(vehicle))
    assert [m.get_srcSystem() for m in msgs] == [255]

    frame = heartbeat(system=1, custom_mode=9)
    vehicle.write(frame)
    got = b""
    while len(got) < len(frame) and select.select([master], [], [], 5)[0]:
        got += os.read(master, 1024)
    (msg,) = parse(got)
    assert msg.get_srcSystem() == 1 and msg.custom_mode == 9

    os.close(master)  # the far end goes away: reads and writes stay quiet
    assert vehicle.read() == b""
    vehicle.write(frame)
    os.close(slave)


# --------------------------------------------------------------------------- pipe


def test_pipe_pair_both_directions_from_two_threads():
    left, right = pipe_pair()
    assert left.fileno() is None and left.peers == 1
    count = 2000
    got: dict[str, bytes] = {}

    def run(end, name: str, tag: bytes) -> None:
        data = b""
        expected = len(tag) * count
        for i in range(count):
            end.write(tag)
            if i % 100 == 0:
                data += end.read()
        deadline = time.monotonic() + 5
        while len(data) < expected and time.monotonic() < deadline:
            wait_readable([end], 0.05)
            data += end.read()
        got[name] = data

    threads = [
        threading.Thread(target=run, args=(left, "left", b"L->R;")),
        threading.Thread(target=run, args=(right, "right", b"R->L;")),
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    assert got["left"] == b"R->L;" * count
    assert got["right"] == b"L->R;" * count


def test_pipe_url_and_close():
    end = open_endpoint("pipe:")
    far = end.other
    end.write(heartbeat())
    assert parse(far.read())[0].get_type() == "HEARTBEAT"
    assert far.read() == b""
    far.close()
    assert end.peers == 0
    end.write(b"into the void")  # no error


def test_wait_readable_polls_pipes_and_times_out():
    left, right = pipe_pair()
    start = time.monotonic()
    wait_readable([right], 0.1)
    assert time.monotonic() - start >= 0.09

    threading.Timer(0.05, left.write, args=(b"x",)).start()
    start = time.monotonic()
    wait_readable([right], 2.0)
    assert time.monotonic() - start < 1.0
    assert right.read() == b"x"


def test_serial_backlog_is_bounded_when_nobody_reads(closing):
    master, slave = pty.openpty()
    vehicle = open_endpoint(os.ttyname(slave))
    closing(vehicle)
    start = time.monotonic()
    for _ in range(48):  # 3 MiB into a pty whose master never reads
        vehicle.write(b"y" * 65536)
    assert time.monotonic() - start < 2.0  # never blocks
    assert len(vehicle._outbox) <= (1 << 20) + 65536
    os.close(master)
    os.close(slave)
