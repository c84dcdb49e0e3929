"""What every ground-station transport is: the base classes and the parsed link URL.

A transport opens, delivers bytes to `on_data`, writes without blocking, and calls `on_lost`
when the other side goes away (TCP close, serial unplug). Reopening is the Connection's job:
it calls `open()` again, so a transport holds no reconnect policy of its own.
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable
from dataclasses import dataclass

DataCallback = Callable[[bytes], None]
LostCallback = Callable[[str], None]


class LinkUrlError(ValueError):
    pass


@dataclass(frozen=True)
class LinkUrl:
    kind: str  # udpin, udpout, tcp, tcpin, serial, or a plug-in scheme (sim, replay)
    host: str = ""
    port: int = 0
    path: str = ""
    baud: int = 921600
    raw: str = ""


class Transport:
    def __init__(self, url: LinkUrl, on_data: DataCallback, on_lost: LostCallback) -> None:
        self.url = url
        self.on_data = on_data
        self.on_lost = on_lost
        self.is_open = False

    async def open(self) -> None:
        raise NotImplementedError

    def write(self, data: bytes) -> None:
        raise NotImplementedError

    async def close(self) -> None:
        self.is_open = False

    @property
    def reconnects_by_reopening(self) -> bool:
        """True where a lost link needs open() again (stream links), False for UDP."""
        return True


class TaskTransport(Transport):
    """A link served by one task of this process (sim://, replay:): open() starts `_run`,
    close() cancels it; never lost, so nothing to reopen."""

    def __init__(self, url: LinkUrl, on_data: DataCallback, on_lost: LostCallback) -> None:
        super().__init__(url, on_data, on_lost)
        self._task: asyncio.Task | None = None

    def _start(self) -> None:
        self._task = asyncio.get_running_loop().create_task(self._run())
        self.is_open = True

    async def _run(self) -> None:
        raise NotImplementedError

    async def close(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
        self._task = None
        await super().close()

    @property
    def reconnects_by_reopening(self) -> bool:
        return False
