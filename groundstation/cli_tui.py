"""`wukong-gcs tui --url URL`: the operator's terminal UI (the default command)."""

from __future__ import annotations

import argparse


def cmd_tui(args: argparse.Namespace) -> int:
    from groundstation.tui.app import run_app

    return run_app(args.url, log=args.log, record=not args.no_log)


def register(sub) -> None:
    p = sub.add_parser("tui", help="the operator's terminal UI (default: on sim://)")
    p.add_argument("--url", default="sim://", help="vehicle link (default sim://)")
    p.add_argument("--log", help="record to this MCAP file (default: a timestamped file in "
                   "the user data directory)")
    p.add_argument("--no-log", action="store_true", help="do not record this session")
    p.set_defaults(func=cmd_tui)
