"""The TUI under a telemetry flood, driven by textual's Pilot (headless, 100 x 30).

A synthetic vehicle on loopback UDP streams 2,000 messages a second (ATTITUDE,
GLOBAL_POSITION_INT, VFR_HUD, SYS_STATUS, ... and a HEARTBEAT several times a second) to the
app's `udpout:` link, answers every COMMAND_LONG with an ACK and notes when each arrived.

Measured, in one run:
1. key -> command sent: the time from a key event ('h', mission pause: no dialog) entering
   the app to its COMMAND_LONG arriving at the vehicle's socket (median, p95, N presses);
2. widget refresh rate while flooded (snapshots shown per second), and the app loop's lag
   (how late a 10 ms sleep on the UI loop wakes up: median, p99);
3. peak RSS (ru_maxrss) after the message count of 10 minutes at 2,000/s (1.2 M), of 30
   (3.6 M) and of 60 minutes (7.2 M). Time is compressed: those counts are sent as fast as the app
   ingests them (the sender keeps at most 20,000 messages ahead of the service's count), so
   "an hour" takes minutes. What fills by wall time (the plot series, 2 minutes) is filled
   at 2,000/s before the flood starts, as ten real minutes would have filled it.
   `--scale 0.1` sends a tenth of each count for a quick run.
   Recording is off (the MCAP recorder is benchmarked on its own in bench_recorder.py).

Run: python benchmarks/bench_tui.py [--scale 1.0] [--json]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import resource
import socket
import statistics
import threading
import time
import unicodedata

from textual import events
from textual.keys import REPLACED_KEYS, _character_to_key, _get_unicode_name_from_key

from groundstation.dialect import mavlink
from groundstation.tui.app import WukongApp

M = mavlink
RATE = 2000.0
RING = 2560  # pre-encoded frames: 10 turns of the 8-bit sequence, so no false loss
LAT0, LON0 = 23.0480, 113.4010
CUSTOM_LAND_HOLD = (4 << 16) | (3 << 24) | 1  # AUTO LOITER in the land domain


def _frames() -> list[bytes]:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    for i in range(RING):
        a = 2 * math.pi * i / RING
        east, north = 50 + 30 * math.cos(a), 30 * math.sin(a)
        lat, lon = LAT0 + north / 111_320.0, LON0 + east / (111_320.0 * math.cos(
            math.radians(LAT0)))
        k = i % 8
        if i == 7:
            msg = mav.statustext_encode(M.MAV_SEVERITY_INFO, b"bench: one text per ring")
        elif i % 400 == 0:
            msg = mav.heartbeat_encode(M.MAV_TYPE_QUADROTOR, M.MAV_AUTOPILOT_PX4,
                                       M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, CUSTOM_LAND_HOLD,
                                       M.MAV_STATE_STANDBY)
        elif k in (0, 1, 2):
            # A constant boot time: the ring repeats, and a boot clock going back would
            # read as a vehicle restart.
            msg = mav.attitude_encode(1000, 0.01 * math.sin(a), 0.02, a, 0.0, 0.0, 0.1)
        elif k in (3, 4):
            msg = mav.global_position_int_encode(i, int(lat * 1e7), int(lon * 1e7), 500,
                                                 0, 100, 0, 0, int(math.degrees(a) * 100))
        elif k == 5:
            msg = mav.vfr_hud_encode(1.0, 1.0, int(math.degrees(a)) % 360, 20, 0.5, 0.0)
        elif k == 6:
            msg = mav.sys_status_encode(0, 0, 0, 500, 16000, 170, 90, 0, 0, 0, 0, 0, 0)
        else:
            msg = mav.local_position_ned_encode(i, north, east, -0.5, 0.0, 1.0, 0.0)
        out.append(msg.pack(mav))
        mav.seq = (mav.seq + 1) % 256
    return out


class Vehicle:
    """The synthetic vehicle: a UDP socket, a sender thread, a receiver thread."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.frames = _frames()
        self.gcs: tuple[str, int] | None = None
        self.sent = 0
        self.rate = RATE  # messages per second; None = as fast as allowed
        self.ahead_limit: int | None = None
        self.received_count = lambda: 0  # the app's count (set by the bench)
        self.commands: list[tuple[float, int]] = []  # (arrival monotonic time, command)
        self.stop = threading.Event()
        self.ack_mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self._lock = threading.Lock()

    def start(self) -> None:
        threading.Thread(target=self._recv, daemon=True).start()
        threading.Thread(target=self._send, daemon=True).start()

    def _recv(self) -> None:
        parser = mavlink.MAVLink(None)
        parser.robust_parsing = True
        while not self.stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            now = time.monotonic()
            self.gcs = addr
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() != "COMMAND_LONG":
                    continue
                self.commands.append((now, msg.command))
                result = (M.MAV_RESULT_ACCEPTED if msg.command == M.MAV_CMD_DO_PAUSE_CONTINUE
                          else M.MAV_RESULT_UNSUPPORTED)
                with self._lock:
                    ack = self.ack_mav.command_ack_encode(msg.command, result, 0, 0,
                                                          msg.get_srcSystem(),
                                                          msg.get_srcComponent())
                    self.sock.sendto(ack.pack(self.ack_mav), addr)

    def _send(self) -> None:
        batch_s = 0.005
        t_next = time.monotonic()
        i = 0
        while not self.stop.is_set():
            if self.gcs is None:
                time.sleep(0.05)
                continue
            if self.rate is None:
                n = 50
                if self.ahead_limit and self.sent - self.received_count() > self.ahead_limit:
                    time.sleep(0.002)
                    continue
            else:
                n = max(int(self.rate * batch_s), 1)
                t_next += batch_s
                delay = t_next - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                elif delay < -0.5:  # far behind: give up the deficit rather than burst
                    t_next = time.monotonic()
            for _ in range(n):
                self.sock.sendto(self.frames[i % RING], self.gcs)
                i += 1
            self.sent += n


async def _key(app, key: str) -> None:
    """One key event into the app's driver (as a terminal delivers it), without Pilot's
    wait-for-idle, which never returns early while the flood keeps the process busy."""
    if len(key) == 1 and not key.isalnum():
        key = _character_to_key(key)
    try:
        char = unicodedata.lookup(_get_unicode_name_from_key(REPLACED_KEYS.get(key, key)))
    except KeyError:
        char = key if len(key) == 1 else None
    event = events.Key(key, char)
    event.set_sender(app)
    app._driver.send_message(event)


def _peak_rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _rss_mb() -> float:
    """The resident set now (Linux /proc), to see growth that the peak would hide."""
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * resource.getpagesize() / 2**20


def _pct(values: list[float], q: float) -> float:
    s = sorted(values)
    return s[min(int(q * (len(s) - 1) + 0.5), len(s) - 1)]


async def _until(cond, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            return False
        await asyncio.sleep(0.02)
    return True


async def run(scale: float, presses: int) -> dict:
    vehicle = Vehicle()
    vehicle.start()
    app = WukongApp(f"udpout:127.0.0.1:{vehicle.port}", None)
    out: dict = {}
    async with app.run_test(size=(100, 30)):
        try:
            assert await _until(lambda: app.service is not None and app.service.session
                                is not None and app.snapshot is not None, 20), "no link"
            vehicle.received_count = lambda: app.service.messages_total
            await asyncio.sleep(2.0)  # warm up at 2,000/s
            # 1 + 2: key -> command, refresh rate, loop lag, all under the 2,000/s flood
            lags: list[float] = []
            stop_lag = asyncio.Event()

            async def lag_probe() -> None:
                while not stop_lag.is_set():
                    t0 = time.monotonic()
                    await asyncio.sleep(0.01)
                    lags.append((time.monotonic() - t0 - 0.01) * 1000.0)

            probe = asyncio.get_running_loop().create_task(lag_probe())
            costs: list[float] = []
            apply = app.apply_snapshot

            def timed_apply(snap) -> None:
                t = time.perf_counter()
                apply(snap)
                costs.append((time.perf_counter() - t) * 1000.0)

            app.apply_snapshot = timed_apply
            r0, m0, t0 = app.refreshes, app.service.messages_total, time.monotonic()
            s0 = vehicle.sent
            latencies = []
            for _ in range(presses):
                before = len(vehicle.commands)
                t_key = time.monotonic()
                await _key(app, "h")
                ok = await _until(lambda b=before: any(
                    c == M.MAV_CMD_DO_PAUSE_CONTINUE for _, c in vehicle.commands[b:]), 5)
                if ok:
                    t_cmd = next(t for t, c in vehicle.commands[before:]
                                 if c == M.MAV_CMD_DO_PAUSE_CONTINUE)
                    latencies.append((t_cmd - t_key) * 1000.0)
                await asyncio.sleep(0.2)
            elapsed = time.monotonic() - t0
            stop_lag.set()
            await probe
            out["rate_msgs_per_s"] = round((app.service.messages_total - m0) / elapsed, 1)
            out["sent_msgs_per_s"] = round((vehicle.sent - s0) / elapsed, 1)
            out["key_to_command_ms"] = {"n": len(latencies), "lost": presses - len(latencies),
                                        "median": round(statistics.median(latencies), 2),
                                        "p95": round(_pct(latencies, 0.95), 2)}
            out["refresh_hz"] = round((app.refreshes - r0) / elapsed, 2)
            out["ui_loop_lag_ms"] = {"median": round(statistics.median(lags), 2),
                                     "p99": round(_pct(lags, 0.99), 2)}
            out["refresh_cost_ms"] = {"median": round(statistics.median(costs), 2),
                                      "p99": round(_pct(costs, 0.99), 2)}
            # 3: memory after 10 and 60 minutes' worth of messages, time compressed. What
            # fills by wall time (the plot series, one sample per 0.2 s) is filled first at
            # 2,000/s, as ten real minutes would have filled it.
            series_len = app.service.history.t.maxlen
            while len(app.service.history.t) < series_len:
                await asyncio.sleep(0.5)
            vehicle.rate, vehicle.ahead_limit = None, 20_000
            t_flood = time.monotonic()
            for minutes in (10, 30, 60):
                target = m0 + int(RATE * 60 * minutes * scale)
                while app.service.messages_total < target:
                    await asyncio.sleep(0.5)
                out[f"wall_s_at_{minutes}_min"] = round(time.monotonic() - t_flood, 1)
                out[f"peak_rss_mb_after_{minutes}_min"] = round(_peak_rss_mb(), 1)
                out[f"rss_mb_after_{minutes}_min"] = round(_rss_mb(), 1)
                out[f"messages_after_{minutes}_min"] = app.service.messages_total
            flood_s = time.monotonic() - t_flood
            out["flood_msgs_per_s"] = round((app.service.messages_total - m0) / flood_s, 0)
            out["history_lengths"] = {"track": len(app.snapshot.track),
                                      "series": len(app.snapshot.series.t),
                                      "texts": len(app.snapshot.texts)}
        finally:
            vehicle.stop.set()
            await app.stop_service()
    out["scale"] = scale
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scale", type=float, default=1.0,
                    help="share of the 10/60-minute message counts to send (default 1)")
    ap.add_argument("--presses", type=int, default=40)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    res = asyncio.run(run(args.scale, args.presses))
    k = res["key_to_command_ms"]
    print(f"telemetry in            {res['rate_msgs_per_s']:.0f} msg/s "
          f"(sent {res['sent_msgs_per_s']:.0f} msg/s)")
    print(f"key -> command sent     median {k['median']:.1f} ms  p95 {k['p95']:.1f} ms "
          f"(n={k['n']}, lost {k['lost']})")
    print(f"widget refresh          {res['refresh_hz']:.1f} Hz")
    print(f"one widget refresh      median {res['refresh_cost_ms']['median']:.1f} ms  "
          f"p99 {res['refresh_cost_ms']['p99']:.1f} ms")
    print(f"UI loop lag             median {res['ui_loop_lag_ms']['median']:.1f} ms  "
          f"p99 {res['ui_loop_lag_ms']['p99']:.1f} ms")
    print(f"peak RSS after 10 min   {res['peak_rss_mb_after_10_min']:.1f} MB "
          f"(now {res['rss_mb_after_10_min']:.1f} MB, {res['messages_after_10_min']} messages)")
    print(f"peak RSS after 30 min   {res['peak_rss_mb_after_30_min']:.1f} MB "
          f"(now {res['rss_mb_after_30_min']:.1f} MB, {res['messages_after_30_min']} messages)")
    print(f"peak RSS after 60 min   {res['peak_rss_mb_after_60_min']:.1f} MB "
          f"(now {res['rss_mb_after_60_min']:.1f} MB, {res['messages_after_60_min']} messages,"
          f" flood {res['flood_msgs_per_s']:.0f} msg/s, scale {res['scale']:g})")
    print(json.dumps(res))


if __name__ == "__main__":
    main()
