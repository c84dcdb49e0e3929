"""`sim://`: the emulated firmware in-process, reached through bytes only.

The firmware object lives in this process, but the ground station only ever writes bytes to
it and reads bytes from it, exactly as over a socket. The simulated clock is paced at
`speedup` times the host clock, or runs as fast as it can with `speedup=None` (lockstep).
Messages are stamped with the simulated clock (`Message.time_ns` = the vehicle's `t_ns` when
they arrive), so one clock feeds `time_boot_ms` and the MCAP log times (DESIGN).

URL options: `world` (a world name or GeoJSON file), `speedup` (> 0), `seed`, `signing` (a
key file: 32 bytes, 64 hex digits or a passphrase line; both ends then sign with it) and
`params` (the firmware's parameter file, loaded at start and saved on each change, as
`sim serve --params`). Any other option is an error.

This module is the only part of the ground station that imports the simulator; the core
reaches it through the link-scheme registry (`groundstation.link.schemes`).
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable
from pathlib import Path

from groundstation.dialect import mavlink
from groundstation.dialect.signing_keys import load_key, sign_outgoing
from groundstation.link.bus import MessageBus
from groundstation.link.messages import Message
from groundstation.link.transport_base import (
    DataCallback,
    LinkUrl,
    LinkUrlError,
    LostCallback,
    TaskTransport,
)
from groundstation.plugins.sim_url import parse_sim_url
from sim_backend.clock import Pacer
from sim_backend.firmware.runtime import Firmware
from sim_backend.vehicle import SimVehicle
from sim_backend.world import get_world


def sim_speedup(url: str) -> float:
    text = parse_sim_url(url).get("speedup", "1")
    try:
        speedup = float(text)
    except ValueError:
        speedup = math.nan
    if not (math.isfinite(speedup) and speedup > 0):
        raise LinkUrlError(f"{url}: speedup must be a positive number, got {text!r}")
    return speedup


def signing_key(url: str) -> bytes | None:
    """The key `?signing=FILE` names, or None."""
    path = parse_sim_url(url).get("signing")
    if path is None:
        return None
    try:
        return load_key(Path(path))
    except (OSError, ValueError) as exc:
        raise LinkUrlError(f"{url}: signing key: {exc}") from None


def make_firmware(url: str) -> Firmware:
    """The in-process firmware a sim:// URL describes."""
    opts = parse_sim_url(url)
    try:
        seed = int(opts.get("seed", "0"))
    except ValueError:
        raise LinkUrlError(f"{url}: seed must be a whole number, "
                           f"got {opts['seed']!r}") from None
    vehicle = SimVehicle(world=get_world(opts.get("world", "lake")), seed=seed)
    params = opts.get("params")
    return Firmware(vehicle, signing_key=signing_key(url),
                    params_path=Path(params) if params else None)


class SimTransport(TaskTransport):
    """sim://: the emulated firmware in this process, paced at `speedup`, bytes only."""

    def __init__(self, url: LinkUrl, on_data: DataCallback, on_lost: LostCallback,
                 firmware: Firmware | None = None, speedup: float | None = None) -> None:
        super().__init__(url, on_data, on_lost)
        self.speedup = speedup if speedup is not None else sim_speedup(url.raw)
        self.signing_key = signing_key(url.raw)  # the Connection signs with it too
        self.firmware = firmware if firmware is not None else make_firmware(url.raw)

    async def open(self) -> None:
        self._start()

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        fw = self.firmware
        pacer = Pacer(self.speedup, fw.vehicle.t_ns, clock=loop.time)
        while True:
            due = pacer.due(fw.vehicle.t_ns)
            for _ in range(due):
                fw.step()
                data = fw.take_output()
                if data:
                    self.on_data(data)
            await asyncio.sleep(0 if due else pacer.idle_s())

    def write(self, data: bytes) -> None:
        self.firmware.receive(data)

    def clock_ns(self) -> int:
        """The simulated clock: the Connection stamps received messages with it."""
        return self.firmware.vehicle.t_ns


class SimLink:
    """A LinkPort to an in-process firmware, without a Connection (tests, benchmarks, the
    performance trials); `run()` drives both the clock and the bytes. It signs when the
    firmware has a signing key."""

    def __init__(self, firmware: Firmware, speedup: float | None = 1.0, sysid: int = 255,
                 compid: int = 190, clock: Callable[[], float] = time.monotonic) -> None:
        self.firmware = firmware
        self.speedup = speedup
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        if firmware.signing is not None:
            sign_outgoing(self.mav, firmware.signing.key, time.time())
        self.rx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.rx.robust_parsing = True
        self.bus = MessageBus()
        self.target_system = 1
        self.target_component = 1
        self.clock = clock
        self.sent_bytes = 0
        self.received_bytes = 0
        self._stop = asyncio.Event()

    def send(self, msg: mavlink.MAVLink_message) -> None:
        data = msg.pack(self.mav)
        self.mav.seq = (self.mav.seq + 1) % 256
        self.sent_bytes += len(data)
        self.firmware.receive(data)

    def write(self, data: bytes) -> None:
        self.firmware.receive(data)

    def _drain(self) -> None:
        data = self.firmware.take_output()
        if not data:
            return
        self.received_bytes += len(data)
        now = self.firmware.vehicle.t_ns  # DESIGN: the simulated clock stamps what arrives
        for msg in self.rx.parse_buffer(data) or []:
            if msg.get_type() != "BAD_DATA":
                self.bus.publish(Message.from_pymavlink(msg, now))

    def step(self, periods: int = 1) -> None:
        """Advance the firmware by whole 20 ms periods and deliver what it sent."""
        for _ in range(periods):
            self.firmware.step()
            self._drain()

    async def run(self) -> None:
        """Pace the firmware until stop(); yields to the loop between periods."""
        fw = self.firmware
        pacer = Pacer(self.speedup, fw.vehicle.t_ns, clock=self.clock)
        while not self._stop.is_set():
            due = pacer.due(fw.vehicle.t_ns)
            self.step(due)
            await asyncio.sleep(0 if due else pacer.idle_s())

    def stop(self) -> None:
        self._stop.set()
