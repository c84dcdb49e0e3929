"""Export speed on a million-message recording: our CSV export against pymavlink's
`mavlogdump.py --format csv` on the same data as a tlog (measured in the same run), and our
Parquet export in messages per second.

The log: the emulated firmware's own telemetry (16 types, its default rates) recorded over
sim:// for --pool-s simulated seconds, then replayed through the MCAP recorder, cycle after
cycle with the time running on, until --messages MAVLink messages are recorded (so the file
has the layout of a live recording: per-type channels, /mavlink/raw, Foxglove views). The
tlog for mavlogdump is our tlog export of that file.

mavlogdump needs `--types` for CSV. It is run once with every type the log has (one pass,
one wide table: the fairest to it, it parses the tlog once); with --per-type it is also run
once per type (what an analyst does to get one table per type, as ours writes) and the sum
is reported. Our export writes one CSV per type in one pass.

    python benchmarks/bench_export.py [--messages 1000000] [--runs 3] [--per-type]
        [--log FILE.mcap (kept for the next run)] [--skip-mavlogdump]
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from groundstation.link.messages import Message
from groundstation.plugins.sim import SimLink, make_firmware
from groundstation.telemetry.export_csv import export_csv
from groundstation.telemetry.export_parquet import export_parquet
from groundstation.telemetry.export_tlog import export_tlog_file
from groundstation.telemetry.recorder import McapRecorder

MAVLOGDUMP = Path(sys.executable).with_name("mavlogdump.py")
if not MAVLOGDUMP.exists():
    MAVLOGDUMP = Path(shutil.which("mavlogdump.py") or MAVLOGDUMP)


def telemetry_pool(seconds: float) -> list[Message]:
    link = SimLink(make_firmware("sim://?seed=1"), speedup=None)
    pool: list[Message] = []
    link.bus.subscribe(pool.append)
    link.step(int(seconds * 50))
    return pool


def make_log(path: Path, messages: int, pool_s: float) -> None:
    pool = telemetry_pool(pool_s)
    span = pool[-1].time_ns - pool[0].time_ns + 20_000_000
    recorder = McapRecorder.open(path, flush_interval_s=None, fsync=False)
    n = 0
    cycle = 0
    while n < messages:
        shift = cycle * span
        for m in pool[:messages - n]:
            recorder.record(Message(m.name, m.msg_id, m.sysid, m.compid, m.seq,
                                    m.time_ns + shift, m.raw, m.fieldnames, m.values))
        n += min(len(pool), messages - n)
        cycle += 1
    recorder.close()


def timed(fn) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def timed_cpu(fn) -> tuple[float, float]:
    """(wall s, CPU s of this process, all threads): the CPU figure does not depend on what
    else the machine runs."""
    t0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - t0, time.process_time() - c0


def mavlogdump(tlog: Path, types: list[str], out: Path) -> float:
    env = {**os.environ, "MAVLINK20": "1"}
    with open(out, "w") as f:
        t0 = time.perf_counter()
        subprocess.run([sys.executable, str(MAVLOGDUMP), "--format", "csv", "--dialect",
                        "development", "--types", ",".join(types), str(tlog)], stdout=f,
                       env=env, check=True)
        return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--messages", type=int, default=1_000_000)
    ap.add_argument("--runs", type=int, default=3, help="runs of our exports (median)")
    ap.add_argument("--pool-s", type=float, default=300.0, help="simulated seconds recorded")
    ap.add_argument("--per-type", action="store_true", help="also mavlogdump once per type")
    ap.add_argument("--log", type=Path, help="use (or make, if missing) this log file")
    ap.add_argument("--skip-mavlogdump", action="store_true", help="our exports only")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        log = args.log or d / "million.mcap"
        if not log.exists():
            t = timed(lambda: make_log(log, args.messages, args.pool_s))
            print(f"log: {args.messages} MAVLink messages, {log.stat().st_size / 1e6:.0f} MB "
                  f"MCAP, written in {t:.1f} s")
        tlog = d / "million.tlog"
        result = export_tlog_file(log, tlog)
        print(f"tlog: {result['messages']} frames, {tlog.stat().st_size / 1e6:.0f} MB")

        csv_runs = [timed_cpu(lambda: export_csv(log, d / "csv")) for _ in range(args.runs)]
        ours = statistics.median(w for w, _ in csv_runs)
        files = export_csv(log, d / "csv")["files"]
        types = sorted(f["type"] for f in files)
        print(f"ours, CSV ({len(types)} files): {_runs(csv_runs, args.messages)}")
        if args.skip_mavlogdump:
            types = []
        else:
            theirs = mavlogdump(tlog, types, d / "mavlogdump.csv")
            print(f"mavlogdump.py --format csv --types <all {len(types)}> (one pass): "
                  f"{theirs:.2f} s -> {args.messages / theirs:,.0f} msg/s")
            print(f"ratio (mavlogdump one pass / ours, wall): {theirs / ours:.1f}x")
        if args.per_type and types:
            total = sum(mavlogdump(tlog, [ty], d / f"{ty}.csv") for ty in types)
            print(f"mavlogdump.py once per type ({len(types)} runs): {total:.2f} s; ratio "
                  f"{total / ours:.1f}x")

        pq_runs = [timed_cpu(lambda: export_parquet(log, d / "pq")) for _ in range(args.runs)]
        print(f"ours, Parquet: {_runs(pq_runs, args.messages)}")
        print(f"load average at the end: {', '.join(f'{x:.1f}' for x in os.getloadavg())} "
              f"({os.cpu_count()} cores)")


def _runs(runs: list[tuple[float, float]], messages: int) -> str:
    wall = statistics.median(w for w, _ in runs)
    cpu = statistics.median(c for _, c in runs)
    return (f"median {wall:.2f} s wall ({', '.join(f'{w:.2f}' for w, _ in runs)}) -> "
            f"{messages / wall:,.0f} msg/s; CPU {cpu:.2f} s -> {messages / cpu:,.0f} msg/s "
            f"of CPU time")


if __name__ == "__main__":
    main()
