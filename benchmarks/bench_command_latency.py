"""Command-to-ACK latency over UDP loopback: `sim serve` (the full firmware at 1x) against a
bare pymavlink echo (parse, answer COMMAND_ACK at once) measured in the same run."""

from __future__ import annotations

import json
import socket
import statistics
import threading
import time

from groundstation.dialect import mavlink
from sim_backend.firmware.runtime import Firmware
from sim_backend.firmware.serve import serve

N = 300


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _echo_server(port: int, stop: threading.Event) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port))
    sock.settimeout(0.1)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    while not stop.is_set():
        try:
            data, addr = sock.recvfrom(65536)
        except TimeoutError:
            continue
        for msg in mav.parse_buffer(data) or []:
            if msg.get_type() == "COMMAND_LONG":
                ack = mav.command_ack_encode(msg.command, 0, 0, 0, 255, 190)
                sock.sendto(ack.pack(mav), addr)
    sock.close()


def measure(port: int, n: int = N) -> list[float]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(2.0)
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    addr = ("127.0.0.1", port)
    sock.sendto(gcs.heartbeat_encode(6, 8, 0, 0, 0).pack(gcs), addr)
    out = []
    for i in range(n + 20):
        cmd = gcs.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                      mavlink.MAVLINK_MSG_ID_ATTITUDE, 100000, 0, 0, 0, 0, 0)
        t0 = time.perf_counter()
        sock.sendto(cmd.pack(gcs), addr)
        got = False
        while not got:
            data = sock.recv(65536)
            for msg in gcs.parse_buffer(data) or []:
                if msg.get_type() == "COMMAND_ACK" and msg.command == cmd.command:
                    got = True
        if i >= 20:  # warm-up excluded
            out.append((time.perf_counter() - t0) * 1000.0)
    sock.close()
    return out


def _stats(ms: list[float]) -> dict:
    ms = sorted(ms)
    return {"median_ms": round(statistics.median(ms), 3),
            "p99_ms": round(ms[int(0.99 * (len(ms) - 1))], 3)}


def main() -> None:
    stop = threading.Event()
    echo_port, fw_port = _free_port(), _free_port()
    threading.Thread(target=_echo_server, args=(echo_port, stop), daemon=True).start()
    fw = Firmware()
    threading.Thread(target=serve, args=(f"udpin:127.0.0.1:{fw_port}", fw),
                     kwargs={"stop": stop, "handle_signals": False}, daemon=True).start()
    time.sleep(1.0)
    echo = _stats(measure(echo_port))
    firmware = _stats(measure(fw_port))
    stop.set()
    out = {"firmware": firmware, "pymavlink_echo": echo,
           "median_ratio": round(firmware["median_ms"] / echo["median_ms"], 2)}
    print(f"firmware        median {firmware['median_ms']:.3f} ms  p99 {firmware['p99_ms']:.3f} ms")
    print(f"pymavlink echo  median {echo['median_ms']:.3f} ms  p99 {echo['p99_ms']:.3f} ms")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
