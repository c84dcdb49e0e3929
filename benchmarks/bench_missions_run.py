"""`mission run` of the lake field mission: simulated seconds per host second (x real time),
beside the bare `sim scenario field-mission` (the same mission stepped in-process without the
firmware's MAVLink endpoint or a ground station) measured in the same run.

Each is run `--repeats` times (after one warm-up); medians are printed. The mission run is
timed two ways: the whole `run_mission` call (connect, parameters, validation, upload, arm,
mission) and the mission alone (start_mission to its end, vehicle seconds over host seconds).

    python benchmarks/bench_missions_run.py [--repeats 3] [--speedup 1000]
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

from missions.run import run_mission
from sim_backend.scenarios import run_scenario

FIELD = Path(__file__).resolve().parent.parent / "missions" / "examples" / (
    "lake-field-mission.mission.yaml")
TARGET_X = 50.0


def scenario_x() -> tuple[float, float]:
    t0 = time.perf_counter()
    result = run_scenario("field-mission")
    wall = time.perf_counter() - t0
    return result.metrics["duration_s"] / wall, result.metrics["duration_s"]


def mission_x(url: str) -> tuple[float, float, float]:
    """(x real time of the whole call, x real time of the mission alone, simulated s)."""
    t0 = time.perf_counter()
    result = run_mission(FIELD, url)
    wall = time.perf_counter() - t0
    if not result.success:
        raise SystemExit(f"mission run failed: {result.reason}")
    return result.duration_s / wall, result.duration_s / result.mission_wall_s, (
        result.duration_s)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--speedup", type=float, default=1000.0,
                    help="sim:// pacing; above what the host can do it runs flat out")
    args = ap.parse_args()
    url = f"sim://?speedup={args.speedup:g}"
    mission_x(url)  # warm-up: numba caches, the validator's performance table
    scenario_x()
    whole, alone, bare = [], [], []
    for _ in range(args.repeats):
        w, a, sim_s = mission_x(url)
        whole.append(w)
        alone.append(a)
        b, scen_s = scenario_x()
        bare.append(b)
    out = {"url": url, "repeats": args.repeats, "mission_sim_s": round(sim_s, 1),
           "scenario_sim_s": round(scen_s, 1),
           "mission_run_x": round(statistics.median(whole), 1),
           "mission_alone_x": round(statistics.median(alone), 1),
           "scenario_x": round(statistics.median(bare), 1)}
    out["ratio_to_scenario"] = round(out["mission_run_x"] / out["scenario_x"], 3)
    out["meets_target"] = out["mission_run_x"] >= TARGET_X
    print(f"mission run (whole call)  {out['mission_run_x']:7.1f} x real time "
          f"({sim_s:.0f} s simulated)")
    print(f"mission run (mission)     {out['mission_alone_x']:7.1f} x real time")
    print(f"sim scenario field-mission {out['scenario_x']:6.1f} x real time "
          f"({scen_s:.0f} s simulated)")
    print(f"ratio mission run / scenario {out['ratio_to_scenario']:.3f}; target "
          f">= {TARGET_X:g} x: {'met' if out['meets_target'] else 'NOT met'}")
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
