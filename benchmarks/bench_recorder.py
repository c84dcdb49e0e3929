"""Throughput of `McapRecorder.record()` on typical telemetry: the emulated firmware's own
message mix (ATTITUDE, GLOBAL_POSITION_INT, SYS_STATUS, BATTERY_STATUS, ... as decoded by
pymavlink), replayed as fresh `Message` objects (so `.fields` is built inside the timed
region, as on the real ingest path) into a file on disk with the flush thread running.

Prints one line per configuration and a JSON object as the last line. The ingest pipeline's
target is 50,000 msg/s on one core; the recorder's share must be well above that.

    python benchmarks/bench_recorder.py [--messages N] [--runs R] [--profile] [--baseline FILE]

--baseline FILE: a copy of another recorder module (say `git show
HEAD~1:groundstation/telemetry/recorder.py > /tmp/old_recorder.py`), measured beside this
tree's recorder in the same run, the runs of the two interleaved.
"""

from __future__ import annotations

import argparse
import cProfile
import gc
import importlib.util
import io
import json
import pstats
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from groundstation.dialect import mavlink
from groundstation.link.messages import Message
from groundstation.telemetry.recorder import McapRecorder
from sim_backend.firmware.runtime import Firmware

Sample = tuple[str, int, int, int, int, bytes, tuple[str, ...], tuple]


def telemetry_mix(steps: int = 1500) -> list[Sample]:
    """What the firmware sends in `steps` 20 ms periods, as (name, id, ..., names, values)."""
    fw = Firmware()
    rx = mavlink.MAVLink(None)
    rx.robust_parsing = True
    out: list[Sample] = []
    for _ in range(steps):
        fw.step()
        for m in rx.parse_buffer(fw.take_output()) or []:
            names = tuple(m.get_fieldnames())
            out.append((m.get_type(), m.get_msgId(), m.get_srcSystem(), m.get_srcComponent(),
                        m.get_seq(), bytes(m.get_msgbuf()), names,
                        tuple(getattr(m, n) for n in names)))
    return out


def fresh_messages(mix: list[Sample], n: int, t0: int) -> list[Message]:
    msgs = []
    for i in range(n):
        name, msg_id, sysid, compid, seq, raw, names, values = mix[i % len(mix)]
        msgs.append(Message(name, msg_id, sysid, compid, seq, t0 + i * 20_000, raw, names,
                            values))
    return msgs


def load_recorder(path: str) -> Any:
    """The McapRecorder class of a recorder module kept outside the tree."""
    spec = importlib.util.spec_from_file_location("baseline_recorder", path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up
    spec.loader.exec_module(module)
    return module.McapRecorder


def run_once(mix: list[Sample], n: int, target: str, recorder: Any = McapRecorder,
             **kw) -> float:
    """record() rate; each message is released after it was recorded, as on the link (the
    pre-built list is frozen out of the garbage collector's way)."""
    msgs: list[Message | None] = list(fresh_messages(mix, n, time.monotonic_ns()))
    gc.collect()
    gc.freeze()
    try:
        with tempfile.TemporaryDirectory() as tmp:
            if target == "file":
                rec = recorder.open(Path(tmp) / "bench.mcap", **kw)
            else:
                rec = recorder(io.BytesIO(), **kw)
            record = rec.record
            t = time.perf_counter()
            for i in range(n):
                m, msgs[i] = msgs[i], None
                record(m)  # type: ignore[arg-type]
            elapsed = time.perf_counter() - t
            rec.close()
            assert rec.error is None and rec.dropped == 0
    finally:
        gc.unfreeze()
    return n / elapsed


def measure(mix: list[Sample], n: int, runs: int, target: str, **kw) -> float:
    return statistics.median(run_once(mix, n, target, **kw) for _ in range(runs))


def measure_beside(mix: list[Sample], n: int, runs: int, target: str, baseline: Any,
                   **kw) -> tuple[float, float]:
    """Medians of this tree's recorder and the baseline, runs alternating (ABAB...)."""
    ours, theirs = [], []
    for _ in range(runs):
        ours.append(run_once(mix, n, target, **kw))
        theirs.append(run_once(mix, n, target, baseline, **kw))
    return statistics.median(ours), statistics.median(theirs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--messages", type=int, default=200_000)
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--profile", action="store_true", help="cProfile one run")
    parser.add_argument("--baseline", metavar="FILE",
                        help="another recorder module, measured beside this one")
    args = parser.parse_args()
    mix = telemetry_mix()
    kinds = sorted({s[0] for s in mix})
    print(f"telemetry mix: {len(mix)} messages of {len(kinds)} types, "
          f"{sum(len(s[5]) for s in mix) / len(mix):.0f} bytes a frame")
    if args.profile:
        prof = cProfile.Profile()
        prof.enable()
        run_once(mix, args.messages, "file")
        prof.disable()
        pstats.Stats(prof).sort_stats("tottime").print_stats(12)
    configs = {
        "file_zstd": ("file", {}),
        "file_lz4": ("file", {"compression": "lz4"}),
        "file_uncompressed": ("file", {"compression": "none"}),
        "memory_zstd_no_thread": ("memory", {"flush_interval_s": None}),
    }
    results: dict[str, float] = {}
    baseline_results: dict[str, float] = {}
    baseline = load_recorder(args.baseline) if args.baseline else None
    for label, (target, kw) in configs.items():
        if baseline is None:
            rate = measure(mix, args.messages, args.runs, target, **kw)
            print(f"{label:24s} {rate:12,.0f} msg/s  (median of {args.runs} x "
                  f"{args.messages:,})")
        else:
            rate, base = measure_beside(mix, args.messages, args.runs, target, baseline, **kw)
            baseline_results[label] = round(base)
            print(f"{label:24s} {rate:12,.0f} msg/s  baseline {base:12,.0f} msg/s  "
                  f"ratio {rate / base:5.3f}  (medians of {args.runs} x {args.messages:,})")
        results[label] = round(rate)
    report: dict[str, Any] = {
        "benchmark": "recorder", "unit": "msg/s", "messages": args.messages,
        "runs": args.runs, "msgs_per_s": results["file_zstd"], "configs": results,
        "target_pipeline_msgs_per_s": 50_000}
    if baseline is not None:
        report["baseline"] = {"file": args.baseline, "configs": baseline_results}
    print(json.dumps(report))


if __name__ == "__main__":
    main()
