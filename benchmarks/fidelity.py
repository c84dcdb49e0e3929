"""Print the fidelity table of docs/fidelity.md: paper, default run, two variants each."""

from __future__ import annotations

import math

from sim_backend.scenarios import run_scenario

VARIANTS = {
    "land-cruise": ({"speed_mps": 2.0}, {"seed": 7, "wind_mps": 3}),
    "air-square": ({"side_m": 30}, {"altitude_m": 5, "speed_mps": 3}),
    "depth-hold": ({"depth": 2.5}, {"manoeuvre": 0}),
    "underwater-attitude": ({"roll_deg": 20}, {"yaw_rate_dps": 90}),
    "water-air": ({"depth": 2.5}, {"altitude_m": 5}),
    "land-air": ({"altitude_m": 20}, {"speed_mps": 2.0}),
    "field-mission": ({"dive_depth": 2.5}, {"seed": 3, "wind_mps": 3}),
    "thrust-curves": ({"voltage": 14.8}, {"mass_kg": 5.0}),
}


def fmt(v) -> str:
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, float):
        return "-" if math.isnan(v) else f"{v:.3g}"
    return str(v)


def main() -> None:
    for name, (va, vb) in VARIANTS.items():
        base = run_scenario(name)
        a = run_scenario(name, va)
        b = run_scenario(name, vb)
        label = lambda d: ", ".join(f"{k}={v}" for k, v in d.items())  # noqa: E731
        print(f"\n### {name}\n")
        print(f"| metric | paper | simulated | {label(va)} | {label(vb)} |")
        print("|---|---|---|---|---|")
        for key, value in base.metrics.items():
            print(f"| {key} | {fmt(base.paper.get(key, ''))} | {fmt(value)} | "
                  f"{fmt(a.metrics[key])} | {fmt(b.metrics[key])} |")


if __name__ == "__main__":
    main()
