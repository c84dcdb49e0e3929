"""`wukong-gcs mission ...`: plan files on a vehicle link (upload, download)."""

from __future__ import annotations


def register(sub) -> None:
    from groundstation import cli_vehicle as cv

    mission = sub.add_parser("mission", help="mission upload and download")
    msub = mission.add_subparsers(dest="action", required=True)
    for name, help_text in (("upload", "plan file to upload (.plan, .waypoints)"),
                            ("download", "file to write (.plan, .waypoints)")):
        p = msub.add_parser(name)
        p.add_argument("file", help=help_text)
        cv.add_link_options(p)
        p.set_defaults(func=cv.cmd_mission)
