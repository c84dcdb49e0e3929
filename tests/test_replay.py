"""`replay:FILE.mcap?speed=N`: a recording played into a real Connection (codec, bus) with
its recorded frames and times, paused, resumed, sought and sped up; bad URLs and files."""

from __future__ import annotations

import asyncio
import base64

import pytest
from log_helpers import mcap_messages, record_sim

from groundstation.link.connection import Connection, LinkState
from groundstation.link.schemes import LinkUrlError, parse_link_url
from groundstation.telemetry.recorder import McapRecorder

TIMEOUT_S = 30.0


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    return record_sim(tmp_path_factory.mktemp("replay") / "run.mcap", 20.0)


@pytest.fixture(scope="module")
def frames(log) -> list[tuple[int, bytes]]:
    return [(t, base64.b64decode(obj["frame_b64"])) for topic, t, obj in mcap_messages(log)
            if topic == "/mavlink/raw"]


async def wait_for(cond, what: str, timeout: float = TIMEOUT_S) -> None:
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout
    while not cond():
        if loop.time() > end:
            raise AssertionError(f"timed out waiting for {what}")
        await asyncio.sleep(0.01)


def run(coro):
    return asyncio.run(asyncio.wait_for(coro, 60))


def test_plays_every_frame_in_order_with_its_log_time(log, frames) -> None:
    async def main() -> list:
        got = []
        async with Connection(f"replay:{log}?speed=200") as conn:
            conn.bus.subscribe(lambda m: got.append((m.time_ns, m.raw)))
            assert await conn.wait_connected(TIMEOUT_S)
            await wait_for(lambda: conn.transport.finished, "the end of the log")
            assert conn.state == LinkState.LOST  # "replay: end of log"
        return got

    got = run(main())
    assert got == frames


def test_pause_resume_seek_and_speed(log, frames) -> None:
    async def main() -> None:
        got = []
        async with Connection(f"replay:{log}?speed=4") as conn:
            tr = conn.transport
            conn.bus.subscribe(lambda m: got.append(m))
            assert tr.speed == 4 and tr.duration_s == pytest.approx(
                (frames[-1][0] - frames[0][0]) / 1e9)
            await wait_for(lambda: tr.position_s > 1.0, "1 s of playback")
            tr.pause()
            assert tr.paused
            held = tr.position_s
            n = len([m for m in got if m.name != "HEARTBEAT"])
            # keepalive: the last HEARTBEAT again while paused, nothing else
            await wait_for(lambda: sum(m.name == "HEARTBEAT" for m in got[n:]) >= 2,
                           "two keepalive heartbeats")
            assert len([m for m in got if m.name != "HEARTBEAT"]) == n
            assert tr.position_s == held and conn.state == LinkState.CONNECTED
            tr.seek(15.0)
            assert tr.position_s == pytest.approx(15.0, abs=1e-6)
            mark = len(got)
            tr.resume()
            tr.speed = 50
            await wait_for(lambda: len(got) > mark + 20, "frames after the seek")
            target = frames[0][0] + 15_000_000_000
            assert all(m.time_ns >= target for m in got[mark:])
            await wait_for(lambda: tr.finished, "the end of the log")
            tr.seek(0.0)
            assert not tr.finished
            mark = len(got)
            await wait_for(lambda: len(got) > mark, "frames after seeking back")
            assert got[mark].time_ns == frames[0][0]
            with pytest.raises(ValueError):
                tr.speed = 0

    run(main())


@pytest.mark.parametrize("url, message", [
    ("replay:", "expected replay:FILE.mcap"),
    ("replay:x.mcap?speed=-2", "speed must be a positive number"),
    ("replay:x.mcap?speed=fast", "is not a number"),
    ("replay:x.mcap?loop=1", "unknown option"),
])
def test_bad_urls(url: str, message: str) -> None:
    assert parse_link_url(url).kind == "replay"

    async def main() -> None:
        with pytest.raises(LinkUrlError, match=message):
            Connection(url)

    run(main())


def test_bad_files(tmp_path) -> None:
    (tmp_path / "junk.mcap").write_bytes(b"not a log at all")
    empty = tmp_path / "empty.mcap"
    McapRecorder.open(empty, flush_interval_s=None).close()

    async def main() -> None:
        for path, message in ((tmp_path / "missing.mcap", "No such file"),
                              (tmp_path / "junk.mcap", "not an MCAP file"),
                              (empty, "no MAVLink frames")):
            conn = Connection(f"replay:{path}")
            with pytest.raises(OSError, match=message):
                await conn.start()
            await conn.close()

    run(main())
