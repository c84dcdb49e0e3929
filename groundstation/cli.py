"""The `wukong-gcs` command line. Each sub-command that prints a result takes --json and then
prints one JSON object as the last line of stdout; errors are one line on stderr, exit 2."""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence


def _parse_sets(items: Sequence[str]) -> dict[str, str]:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise ValueError(f"--set expects key=value, got {item!r}")
        out[key.strip()] = value.strip()
    return out


def _fmt(value) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        return f"{value:.3g}" if abs(value) < 1e4 else f"{value:.0f}"
    return str(value)


def _clean(obj):
    """JSON has no NaN: report a metric that could not be computed as null."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, dict):
        return {k: _clean(v) for k, v in obj.items()}
    return obj


def cmd_sim_scenario(args: argparse.Namespace) -> int:
    from sim_backend.scenarios import run_scenario

    world = None
    if args.world:
        from sim_backend.world import get_world

        world = get_world(args.world)
    result = run_scenario(args.name, _parse_sets(args.set), world)
    if not args.json or args.verbose:
        print(f"scenario {result.scenario}")
        print(f"  {'metric':<26}{'simulated':>12}{'paper':>12}")
        for key, value in result.metrics.items():
            paper = result.paper.get(key, "")
            print(f"  {key:<26}{_fmt(value):>12}{_fmt(paper):>12}")
    if args.json:
        print(json.dumps(_clean(result.as_json())))
    return 0


def cmd_sim_bench(args: argparse.Namespace) -> int:
    from sim_backend.bench import run_bench

    result = run_bench(seconds=args.seconds)
    if not args.json:
        for domain, rtf in result["rtf"].items():
            print(f"  {domain:<12} real-time factor {rtf:8.1f}")
        print(f"  minimum      {result['min_rtf']:8.1f}")
    else:
        print(json.dumps(result))
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="wukong-gcs", description=__doc__)
    sub = parser.add_subparsers(dest="command")
    sim = sub.add_parser("sim", help="the simulated vehicle").add_subparsers(dest="sim_command")
    sc = sim.add_parser("scenario", help="run a section-6 experiment and print its metrics")
    sc.add_argument("name")
    sc.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    sc.add_argument("--world", help="'lake' (default) or a GeoJSON world file")
    sc.add_argument("--json", action="store_true")
    sc.add_argument("-v", "--verbose", action="store_true", help="the table too with --json")
    sc.set_defaults(func=cmd_sim_scenario)
    bench = sim.add_parser("bench", help="real-time factor of the full vehicle in each domain")
    bench.add_argument("--json", action="store_true")
    bench.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per domain")
    bench.set_defaults(func=cmd_sim_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        if args.command is None:
            # Until the TUI exists the main job is the field mission on the simulator.
            args = parser.parse_args(["sim", "scenario", "field-mission"])
        else:
            parser.print_help()
            return 2
    try:
        return args.func(args)
    except (KeyError, ValueError, RuntimeError, OSError) as exc:
        msg = str(exc) if not isinstance(exc, KeyError) or exc.args else repr(exc)
        print(f"wukong-gcs: error: {msg.strip(chr(39))}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
