"""Predicted vs simulated energy and duration of every shipped example mission.

Each example goes through `mission run` (missions.run.run_mission) on sim:// at a speed-up:
validated from where the vehicle is (missions.validate's prediction), uploaded, armed, run to
its end. Prints one line per mission and a JSON object last; `--md` prints the markdown table
of docs/missions.md instead of the lines.

    python benchmarks/mission_budget.py [--md] [--speedup 200]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from missions.run import RunResult, run_mission

EXAMPLES = Path(__file__).resolve().parent.parent / "missions" / "examples"
ENERGY_TOL, DURATION_TOL = 0.15, 0.20


def error(predicted: float | None, simulated: float) -> float | None:
    if predicted is None or not simulated:
        return None
    return (predicted - simulated) / simulated


def row(name: str, r: RunResult) -> dict:
    return {"mission": name, "success": r.success, "items": r.items,
            "energy_wh": round(r.energy_wh, 3),
            "predicted_energy_wh": None if r.predicted_energy_wh is None
            else round(r.predicted_energy_wh, 3),
            "energy_error": error(r.predicted_energy_wh, r.energy_wh),
            "duration_s": round(r.duration_s, 1),
            "predicted_duration_s": None if r.predicted_duration_s is None
            else round(r.predicted_duration_s, 1),
            "duration_error": error(r.predicted_duration_s, r.duration_s),
            "per_domain_s": r.per_domain_s, "wall_s": round(r.wall_s, 2),
            "reason": r.reason}


def num(x: float | None, fmt: str) -> str:
    return "n/a" if x is None else format(x, fmt)


def pct(x: float | None) -> str:
    return "n/a" if x is None else f"{x * 100:+.1f} %"


def markdown(rows: list[dict]) -> str:
    lines = ["| mission | items | simulated Wh | predicted Wh | error | simulated s | "
             "predicted s | error | time per domain (s) |",
             "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        domains = ", ".join(f"{k} {v:.0f}" for k, v in r["per_domain_s"].items())
        lines.append(f"| {r['mission']} | {r['items']} | {r['energy_wh']:.2f} | "
                     f"{num(r['predicted_energy_wh'], '.2f')} | {pct(r['energy_error'])} | "
                     f"{r['duration_s']:.1f} | {num(r['predicted_duration_s'], '.1f')} | "
                     f"{pct(r['duration_error'])} | {domains} |")
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--md", action="store_true", help="print the markdown table")
    ap.add_argument("--speedup", type=float, default=200.0)
    args = ap.parse_args()
    url = f"sim://?speedup={args.speedup:g}"
    rows = []
    for path in sorted(EXAMPLES.glob("*.mission.yaml")):
        name = path.name.removesuffix(".mission.yaml")
        r = row(name, run_mission(path, url))
        rows.append(r)
        if not args.md:
            print(f"{name:<26} {'ok  ' if r['success'] else 'FAIL'} "
                  f"energy {r['energy_wh']:6.2f} Wh predicted {r['predicted_energy_wh']} "
                  f"({pct(r['energy_error'])})  duration {r['duration_s']:6.1f} s predicted "
                  f"{r['predicted_duration_s']} ({pct(r['duration_error'])})  "
                  f"{r['reason']}")
    within = all(r["success"] and r["energy_error"] is not None
                 and abs(r["energy_error"]) <= ENERGY_TOL
                 and abs(r["duration_error"]) <= DURATION_TOL for r in rows)
    if args.md:
        print(markdown(rows))
    print(json.dumps({"url": url, "missions": rows, "all_within_bounds": within}))
    return 0 if within else 1


if __name__ == "__main__":
    raise SystemExit(main())
