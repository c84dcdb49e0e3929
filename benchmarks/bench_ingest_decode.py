"""Ingest decode rate: pymavlink's parse_buffer against the ground station's MavlinkCodec.

The stream is real telemetry from the emulated firmware (about 100k frames by default). Each
side decodes the whole stream in one call (with --chunk, in pieces as datagrams would bring
it); the codec's figure includes building every message's `fields` dict, as the recorder does.
Median of interleaved runs; the last line is JSON.

    python benchmarks/bench_ingest_decode.py [--frames 100000] [--runs 5] [--chunk 0]
"""

from __future__ import annotations

import argparse
import gc
import json
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from groundstation.dialect import mavlink  # noqa: E402
from groundstation.link.codec import MavlinkCodec, x25_crc  # noqa: E402
from sim_backend.firmware.runtime import Firmware  # noqa: E402


def telemetry(frames: int) -> tuple[bytes, int]:
    """Step the firmware until it has sent at least `frames` frames."""
    fw = Firmware()
    out = bytearray()
    count = 0
    while count < frames:
        for _ in range(100):
            fw.step()
        chunk = fw.take_output()
        count += len(mavlink.MAVLink(None).parse_buffer(chunk) or [])
        out += chunk
    return bytes(out), count


def chunks(data: bytes, size: int) -> list[bytes]:
    if size <= 0:
        return [data]
    return [data[k:k + size] for k in range(0, len(data), size)]


def run_pymavlink(parts: list[bytes]) -> int:
    mav = mavlink.MAVLink(None)
    count = 0
    for part in parts:
        count += len(mav.parse_buffer(part) or [])
    return count


def run_codec(parts: list[bytes]) -> int:
    codec = MavlinkCodec()
    count = 0
    for part in parts:
        for msg in codec.feed(part):
            msg.fields  # noqa: B018 - the dict is part of the cost
            count += 1
    return count


def rates(fns: list[Callable[[list[bytes]], int]], parts: list[bytes],
          runs: int) -> list[tuple[float, int]]:
    """Median messages/s of each function; runs interleaved so that load elsewhere on the
    machine hits both sides alike."""
    seen: list[list[float]] = [[] for _ in fns]
    counts = [0] * len(fns)
    for _ in range(runs):
        for k, fn in enumerate(fns):
            gc.collect()
            t0 = time.perf_counter()
            counts[k] = fn(parts)
            seen[k].append(counts[k] / (time.perf_counter() - t0))
    return [(statistics.median(r), c) for r, c in zip(seen, counts, strict=True)]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=100_000)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--chunk", type=int, default=0,
                    help="feed in pieces of this many bytes (0: the whole stream at once)")
    args = ap.parse_args()
    data, frames = telemetry(args.frames)
    parts = chunks(data, args.chunk)
    print(f"stream: {frames} frames, {len(data)} bytes, chunk {args.chunk or 'all'}; "
          f"crc: {getattr(x25_crc, '__module__', '?')}.{x25_crc.__name__}")
    (ref_rate, ref_count), (codec_rate, codec_count) = rates([run_pymavlink, run_codec], parts,
                                                             args.runs)
    assert ref_count == codec_count == frames, (ref_count, codec_count, frames)
    ratio = codec_rate / ref_rate
    print(f"pymavlink parse_buffer: {ref_rate:12,.0f} msgs/s")
    print(f"MavlinkCodec.feed     : {codec_rate:12,.0f} msgs/s (with .fields)")
    print(f"ratio                 : {ratio:.2f}x")
    print(json.dumps({"frames": frames, "bytes": len(data), "chunk": args.chunk,
                      "runs": args.runs, "pymavlink_msgs_per_s": round(ref_rate),
                      "codec_msgs_per_s": round(codec_rate), "ratio": round(ratio, 2)}))


if __name__ == "__main__":
    main()
