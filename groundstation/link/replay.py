"""`replay:FILE.mcap?speed=N`: a recording played back as a link.

The recorded frames (`/mavlink/raw`, byte for byte) are fed to the Connection's `on_data` at
the log's own timing scaled by `speed`, so they go through the normal codec, bus, vehicle
state and TUI path exactly like live bytes. Each frame is delivered on its own, and the
transport's `clock_ns()` is the frame's log time while it is delivered, so messages carry
the recorded time. Writes (GCS heartbeats, requests) are dropped: a log does not answer.

Control (for the TUI; all take effect at once, from the event loop's thread):
`pause()`, `resume()`, `seek(t_s)` (seconds from the log's first frame, clamped),
`speed` (settable, > 0), and the read-only `position_s`, `duration_s`, `paused`,
`finished`. While paused, the last HEARTBEAT frame is sent again once a second so the
Connection does not declare the link lost. At the end of the log playback stops, `finished`
is set and `on_lost("replay: end of log")` reports it; a seek back plays on.
"""

from __future__ import annotations

import asyncio
import base64
import bisect
import contextlib
import math
from pathlib import Path
from urllib.parse import parse_qs

import orjson

from groundstation.link.transport_base import (
    DataCallback,
    LinkUrl,
    LinkUrlError,
    LostCallback,
    TaskTransport,
)
from groundstation.telemetry.info import LogError
from groundstation.telemetry.reader import LogReader

KEEPALIVE_S = 1.0
_MAX_SLEEP_S = 0.05  # control changes wake the player at once; this bounds a sleep anyway
_HEARTBEAT_ID = 0


def parse_replay_url(url: str) -> tuple[Path, float]:
    """`replay:PATH[?speed=N]` -> (path, speed)."""
    if not url.startswith("replay:"):
        raise LinkUrlError(f"{url}: not a replay: URL")
    body = url[len("replay:"):]
    if body.startswith("//"):
        body = body[2:]
    path, _, query = body.partition("?")
    if not path:
        raise LinkUrlError(f"{url}: expected replay:FILE.mcap[?speed=N]")
    options = {k: v[-1] for k, v in parse_qs(query).items()}
    unknown = set(options) - {"speed"}
    if unknown:
        raise LinkUrlError(f"{url}: unknown option(s) {', '.join(sorted(unknown))} "
                           f"(known: speed)")
    try:
        speed = float(options.get("speed", "1"))
    except ValueError:
        raise LinkUrlError(f"{url}: speed {options['speed']!r} is not a number") from None
    if not math.isfinite(speed) or speed <= 0:
        raise LinkUrlError(f"{url}: speed must be a positive number, got {speed:g}")
    return Path(path), speed


def load_frames(path: Path) -> tuple[list[int], list[bytes], list[int]]:
    """(log times ns, frames, msg ids) of the recording's raw channel, in file order."""
    times: list[int] = []
    frames: list[bytes] = []
    ids: list[int] = []
    try:
        for _ch, t, _seq, data in LogReader(path, lambda ch: ch.kind == "raw"):
            obj = orjson.loads(data)
            frame = base64.b64decode(obj["frame_b64"])
            if frame:
                times.append(t)
                frames.append(frame)
                ids.append(int(obj.get("msg_id", -1)))
    except LogError as exc:
        raise OSError(str(exc)) from None
    if not frames:
        raise OSError(f"{path}: no MAVLink frames to replay (no /mavlink/raw messages)")
    return times, frames, ids


class ReplayTransport(TaskTransport):
    def __init__(self, url: LinkUrl, on_data: DataCallback, on_lost: LostCallback,
                 speed: float | None = None) -> None:
        super().__init__(url, on_data, on_lost)
        self.path, url_speed = parse_replay_url(url.raw)
        self._speed = float(speed) if speed is not None else url_speed
        self._times: list[int] = []
        self._frames: list[bytes] = []
        self._ids: list[int] = []
        self._next = 0  # index of the next frame to deliver
        self._now_ns = 0
        self._paused = False
        self._finished = False
        self._anchor_log_ns = 0
        self._anchor_wall = 0.0
        self._wake = asyncio.Event()
        self.dropped_writes = 0

    # ------------------------------------------------------------------ Transport
    async def open(self) -> None:
        if self._task is not None:
            return
        if not self._frames:
            loop = asyncio.get_running_loop()
            self._times, self._frames, self._ids = await loop.run_in_executor(
                None, load_frames, self.path)
            self._now_ns = self._times[0]
        self._reanchor(self._times[self._next] if self._next < len(self._times)
                       else self._times[-1])
        self._start()

    def write(self, data: bytes) -> None:
        self.dropped_writes += 1


    def clock_ns(self) -> int:
        """The log time of the frame being delivered (the Connection stamps with it)."""
        return self._now_ns

    # ------------------------------------------------------------------ control
    @property
    def speed(self) -> float:
        return self._speed

    @speed.setter
    def speed(self, value: float) -> None:
        value = float(value)
        if not math.isfinite(value) or value <= 0:
            raise ValueError(f"replay speed must be a positive number, got {value!r}")
        self._reanchor(self._cursor_ns())
        self._speed = value
        self._wake.set()

    @property
    def paused(self) -> bool:
        return self._paused

    @property
    def finished(self) -> bool:
        return self._finished

    @property
    def duration_s(self) -> float:
        return (self._times[-1] - self._times[0]) / 1e9 if self._times else 0.0

    @property
    def position_s(self) -> float:
        """Playback position: seconds of log time from the first frame."""
        if not self._times:
            return 0.0
        return (min(self._cursor_ns(), self._times[-1]) - self._times[0]) / 1e9

    def pause(self) -> None:
        if not self._paused:
            self._reanchor(self._cursor_ns())
            self._paused = True
            self._wake.set()

    def resume(self) -> None:
        if self._paused:
            self._paused = False
            self._reanchor(self._anchor_log_ns)
            self._wake.set()

    def seek(self, t_s: float) -> None:
        """Go to `t_s` seconds from the log's first frame (clamped to the log)."""
        if not self._times:
            return
        t_s = min(max(float(t_s), 0.0), self.duration_s)
        target = self._times[0] + int(round(t_s * 1e9))
        self._next = bisect.bisect_left(self._times, target)
        self._finished = False
        self._reanchor(target)
        self._wake.set()

    # ------------------------------------------------------------------ playback
    def _wall(self) -> float:
        return asyncio.get_running_loop().time()

    def _reanchor(self, log_ns: int) -> None:
        self._anchor_log_ns = log_ns
        try:
            self._anchor_wall = self._wall()
        except RuntimeError:  # no running loop yet (before open)
            self._anchor_wall = 0.0

    def _cursor_ns(self) -> int:
        """Where playback is in log time now."""
        if self._paused or self._finished:
            return self._anchor_log_ns
        try:
            elapsed = self._wall() - self._anchor_wall
        except RuntimeError:
            return self._anchor_log_ns
        return self._anchor_log_ns + int(elapsed * self._speed * 1e9)

    def _deliver(self, i: int) -> None:
        self._now_ns = self._times[i]
        self.on_data(self._frames[i])

    def _last_heartbeat(self) -> int | None:
        for i in range(min(self._next, len(self._ids)) - 1, -1, -1):
            if self._ids[i] == _HEARTBEAT_ID:
                return i
        return None

    async def _run(self) -> None:
        times = self._times
        last_keepalive = self._wall()
        while True:
            self._wake.clear()
            if self._paused or self._finished:
                now = self._wall()
                if self._paused and now - last_keepalive >= KEEPALIVE_S:
                    last_keepalive = now
                    hb = self._last_heartbeat()
                    if hb is not None:
                        self._deliver(hb)
                await self._sleep(KEEPALIVE_S)
                continue
            cursor = self._cursor_ns()
            n = len(times)
            delivered = 0
            while self._next < n and times[self._next] <= cursor and delivered < 2000:
                self._deliver(self._next)
                self._next += 1
                delivered += 1
                if self._paused or self._wake.is_set():
                    break
            if self._next >= n:
                self._finished = True
                self._reanchor(times[-1])
                self.on_lost("replay: end of log")
                continue
            if delivered >= 2000 or self._wake.is_set():
                await asyncio.sleep(0)  # a fast replay: let the loop breathe, then go on
                continue
            last_keepalive = self._wall()
            wait = (times[self._next] - cursor) / 1e9 / self._speed
            await self._sleep(min(max(wait, 0.0), _MAX_SLEEP_S))

    async def _sleep(self, seconds: float) -> None:
        with contextlib.suppress(TimeoutError):
            await asyncio.wait_for(self._wake.wait(), seconds)
