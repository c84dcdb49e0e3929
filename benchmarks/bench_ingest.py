"""The ground station's ingest pipeline on one core: decode (codec), vehicle state, MCAP record,
against pymavlink's bare parse_buffer on the same frames in the same run; then memory over a
simulated hour at 2,000 messages a second.

    python benchmarks/bench_ingest.py            # throughput, median of 5
    python benchmarks/bench_ingest.py --hour     # plus the one-hour memory soak (~2 min)
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

from groundstation.dialect import mavlink
from groundstation.link.codec import MavlinkCodec
from groundstation.telemetry.recorder import McapRecorder
from groundstation.vehicle_state import VehicleState
from sim_backend.firmware.runtime import Firmware


def telemetry_frames(seconds: float = 600.0) -> bytes:
    fw = Firmware()
    out = bytearray()
    for _ in range(int(seconds * 50)):
        fw.step()
        out += fw.take_output()
    return bytes(out) * 4  # about 100,000 messages


def pipeline_rate(data: bytes, chunk: int, tmpdir: Path) -> tuple[float, int]:
    codec = MavlinkCodec()
    state = VehicleState()
    recorder = McapRecorder.open(tmpdir / "ingest.mcap")
    n = 0
    start = time.perf_counter()
    for i in range(0, len(data), chunk):
        for msg in codec.feed(data[i:i + chunk]):
            state.handle(msg)
            recorder.record(msg)
            n += 1
    elapsed = time.perf_counter() - start
    recorder.close()
    return n / elapsed, n


def pymavlink_rate(data: bytes, chunk: int) -> float:
    mav = mavlink.MAVLink(None)
    n = 0
    start = time.perf_counter()
    for i in range(0, len(data), chunk):
        n += len(mav.parse_buffer(data[i:i + chunk]) or [])
    return n / (time.perf_counter() - start)


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def hour_soak(data: bytes, tmpdir: Path, rate_hz: float = 2000.0) -> dict:
    """Feed an hour's worth of 2,000 msg/s through the pipeline (as fast as it goes, on a
    simulated clock), recording to a file; RSS after the first minute and at the end."""
    frames_per_pass = len(MavlinkCodec().feed(data))
    codec = MavlinkCodec()
    state = VehicleState()
    recorder = McapRecorder.open(tmpdir / "soak.mcap")
    total = int(rate_hz * 3600)
    done = 0
    at_minute = None
    while done < total:
        for i in range(0, len(data), 1400):
            for msg in codec.feed(data[i:i + 1400]):
                state.handle(msg)
                recorder.record(msg)
            done_now = done + frames_per_pass * i // max(len(data), 1)
            if at_minute is None and done_now >= rate_hz * 60:
                at_minute = rss_mb()
        done += frames_per_pass
    end = rss_mb()
    recorder.close()
    size = os.path.getsize(tmpdir / "soak.mcap") / 1e6
    return {"messages": done, "rss_after_minute_mb": round(at_minute or end, 1),
            "rss_after_hour_mb": round(end, 1), "log_mb": round(size, 1)}


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--hour", action="store_true")
    args = parser.parse_args()
    data = telemetry_frames()
    with tempfile.TemporaryDirectory() as tmp:
        tmpdir = Path(tmp)
        ours, bare = [], []
        for _ in range(5):
            rate, n = pipeline_rate(data, 1400, tmpdir)
            ours.append(rate)
            bare.append(pymavlink_rate(data, 1400))
        out = {"messages": n, "pipeline_msgs_per_s": round(statistics.median(ours)),
               "pymavlink_parse_buffer_msgs_per_s": round(statistics.median(bare))}
        out["ratio_to_pymavlink"] = round(out["pipeline_msgs_per_s"]
                                          / out["pymavlink_parse_buffer_msgs_per_s"], 2)
        print(f"ingest pipeline (decode + state + MCAP): {out['pipeline_msgs_per_s']:,} msg/s")
        print(f"pymavlink parse_buffer alone:            "
              f"{out['pymavlink_parse_buffer_msgs_per_s']:,} msg/s")
        print(f"ratio {out['ratio_to_pymavlink']}")
        if args.hour:
            out["hour"] = hour_soak(data, tmpdir)
            print(f"one hour at 2,000 msg/s: {out['hour']}")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
