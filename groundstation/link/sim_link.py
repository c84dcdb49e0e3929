"""`sim://`: the emulated firmware in-process, reached through bytes only.

The firmware object lives in this process, but the ground station only ever writes bytes to
it and reads bytes from it, exactly as over a socket. The simulated clock is paced at
`speedup` times the host clock, or runs as fast as it can with `speedup=None` (lockstep).
Messages are stamped with the simulated clock (`Message.time_ns` = the vehicle's `t_ns` when
they arrive), so one clock feeds `time_boot_ms` and the MCAP log times (DESIGN).
"""

from __future__ import annotations

import asyncio
import time
from collections.abc import Callable
from urllib.parse import parse_qs, urlparse

from pymavlink.dialects.v20 import development as mavlink

from groundstation.link.bus import MessageBus
from groundstation.link.messages import Message


def parse_sim_url(url: str) -> dict[str, str]:
    """Options of a `sim://?world=lake&speedup=20&seed=1` URL."""
    parsed = urlparse(url)
    if parsed.scheme != "sim":
        raise ValueError(f"{url}: not a sim:// URL")
    options = {k: v[-1] for k, v in parse_qs(parsed.query).items()}
    known = {"world", "speedup", "seed", "signing", "params"}
    unknown = set(options) - known
    if unknown:
        raise ValueError(f"{url}: unknown option(s) {', '.join(sorted(unknown))} "
                         f"(known: {', '.join(sorted(known))})")
    return options


def make_firmware(url: str):
    """The in-process firmware a sim:// URL describes (imported here only: sim_backend is
    the vehicle, the ground station never depends on it otherwise)."""
    from sim_backend.firmware.runtime import Firmware
    from sim_backend.vehicle import SimVehicle
    from sim_backend.world import get_world

    opts = parse_sim_url(url)
    vehicle = SimVehicle(world=get_world(opts.get("world", "lake")),
                         seed=int(opts.get("seed", "0")))
    return Firmware(vehicle)


class SimLink:
    """A LinkPort to an in-process firmware; `run()` drives both the clock and the bytes."""

    def __init__(self, firmware, speedup: float | None = 1.0, sysid: int = 255,
                 compid: int = 190, clock: Callable[[], float] = time.monotonic) -> None:
        self.firmware = firmware
        self.speedup = speedup
        self.mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.rx = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.rx.robust_parsing = True
        self.bus = MessageBus()
        self.target_system = 1
        self.target_component = 1
        self.clock = clock
        self.sent_bytes = 0
        self.received_bytes = 0
        self._stop = asyncio.Event()

    def send(self, msg) -> None:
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
        wall0, sim0 = self.clock(), fw.vehicle.t_ns
        while not self._stop.is_set():
            if self.speedup is None:
                self.step()
                await asyncio.sleep(0)
                continue
            target = sim0 + int((self.clock() - wall0) * self.speedup * 1e9)
            due = (target - fw.vehicle.t_ns) // 20_000_000
            for _ in range(int(min(due, 25))):
                self.step()
            await asyncio.sleep(0 if due > 0 else 0.02 / self.speedup / 2)

    def stop(self) -> None:
        self._stop.set()
