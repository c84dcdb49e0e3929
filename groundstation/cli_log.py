"""`wukong-gcs log ...`: MCAP logs (info, recover)."""

from __future__ import annotations

import argparse
import json


def cmd_log(args: argparse.Namespace) -> int:
    from groundstation.telemetry.info import log_info
    from groundstation.telemetry.recover import recover

    if args.log_command == "info":
        info = log_info(args.file)
        if args.json:
            print(json.dumps(info))
            return 0
        print(f"{args.file}: {info['messages']} messages, {info['duration_s']:.1f} s")
        for ch in info["channels"]:
            print(f"  {ch['topic']:<48} {ch['count']:>8}  {ch['schema']}")
        return 0
    result = recover(args.file, args.output)
    if args.json:
        print(json.dumps({"ok": True, **result}))
    else:
        print(f"recovered {result['messages']} messages into {args.output}")
    return 0


def register(sub) -> None:
    log = sub.add_parser("log", help="MCAP logs").add_subparsers(dest="log_command",
                                                                 required=True)
    info = log.add_parser("info", help="channels, counts and time span")
    info.add_argument("file")
    info.add_argument("--json", action="store_true")
    info.set_defaults(func=cmd_log)
    rec = log.add_parser("recover", help="make a truncated log complete and indexed")
    rec.add_argument("file")
    rec.add_argument("-o", "--output", required=True)
    rec.add_argument("--json", action="store_true")
    rec.set_defaults(func=cmd_log)
