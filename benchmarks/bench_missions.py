"""Validation speed: a 500-item cross-domain plan with its energy and time budget.

Prints the cold time (empty performance-table cache: the trial missions are simulated, the
compiled kernels loaded), the time to read a cached table from disk, the median of warm
validations of the 500-item plan, and, as the peer, how long simulating one 21-item field
mission through the firmware's navigator takes against validating it. JSON last.

    python benchmarks/bench_missions.py [--repeats 9]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path

from missions.formats import load
from missions.model import Fence, FencePolygon, Plan, local_to_geodetic
from missions.performance import TableCache, run_items
from missions.validate import validate
from sim_backend.world import lake

EXAMPLES = Path(__file__).resolve().parent.parent / "missions" / "examples"


def big_plan(n_items: int = 500) -> tuple[Plan, Plan]:
    """The lake field mission (21 items, all four domains, ends at home) repeated to n items,
    inside an inclusion fence."""
    base = load(EXAMPLES / "lake-field-mission.mission.yaml")
    items = [base.items[i % len(base.items)] for i in range(n_items)]
    world = lake()
    ring = tuple(local_to_geodetic(e, n, world) for e, n in ((-20, -70), (130, -70), (130, 70),
                                                               (-20, 70)))
    return base, Plan(items=items, fence=Fence((FencePolygon(ring, True),)), name="bench-500")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=9)
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as cache:
        os.environ["WUKONG_GCS_CACHE_DIR"] = cache  # a cold cache, not the user's (read per use)
        base, plan = big_plan()
        t0 = time.perf_counter()
        report = validate(plan)
        cold = time.perf_counter() - t0
        t0 = time.perf_counter()
        table = TableCache(directory=Path(cache)).get()  # another process: read from disk
        disk = time.perf_counter() - t0
        warm = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            validate(plan)
            warm.append(time.perf_counter() - t0)
        small = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            validate(base)
            small.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        trace = run_items(base.mission_items(), limit_s=2000)
        simulate = time.perf_counter() - t0
    median = statistics.median(warm)
    print(f"cold (empty cache: {table.sim_s:.0f} s of trial missions simulated): {cold:.2f} s")
    print(f"cached table read from disk: {disk * 1000:.1f} ms")
    print(f"500-item plan, warm: median {median * 1000:.1f} ms over {args.repeats} "
          f"({len(report.legs)} legs, {len(report.errors)} errors, "
          f"{report.energy_wh:.0f} Wh)")
    print(f"21-item field mission: validate {statistics.median(small) * 1000:.1f} ms, "
          f"simulate {simulate:.2f} s ({trace.t_end:.0f} s of mission): validation is "
          f"{simulate / statistics.median(small):.0f}x faster")
    print(json.dumps({"cold_s": round(cold, 3), "disk_load_ms": round(disk * 1000, 2),
                      "warm_500_median_ms": round(median * 1000, 2),
                      "warm_21_median_ms": round(statistics.median(small) * 1000, 2),
                      "simulate_21_s": round(simulate, 3), "trial_sim_s": round(table.sim_s, 1),
                      "under_1s": median < 1.0}))


if __name__ == "__main__":
    main()
