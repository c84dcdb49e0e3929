"""Helpers of the log analysis tests: real recordings of the emulated firmware, the CLI run
in-process with its exit code, stdout and stderr, and the MCAP read back with `mcap`."""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

from mcap.reader import make_reader

from groundstation.cli import main
from groundstation.plugins.sim import SimLink, make_firmware
from groundstation.telemetry.recorder import McapRecorder


def record_sim(path: Path, seconds: float, seed: int = 1, chunk_size: int = 4 << 20) -> Path:
    """`seconds` of the firmware's telemetry over sim:// (lockstep), recorded to `path`."""
    link = SimLink(make_firmware(f"sim://?seed={seed}"), speedup=None)
    recorder = McapRecorder.open(path, flush_interval_s=None, fsync=False, chunk_size=chunk_size)
    link.bus.subscribe(recorder.record)
    link.step(int(seconds * 50))
    recorder.close()
    return path


def run_cli(*argv: str) -> tuple[int, str, str]:
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main([str(a) for a in argv])
    return code, out.getvalue(), err.getvalue()


def last_json(stdout: str) -> dict:
    return json.loads(stdout.strip().splitlines()[-1])


def mcap_messages(path: Path) -> list[tuple[str, int, dict]]:
    """(topic, log_time, decoded JSON) of every message, with the mcap package's reader."""
    out = []
    with open(path, "rb") as f:
        for _schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out.append((channel.topic, message.log_time, json.loads(message.data)))
    return out
