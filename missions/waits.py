"""Waiting on the message bus: predicates on the VehicleState resolved as messages arrive
(with a vehicle-clock deadline), and telemetry streams as async iterators. Both fail with
LinkLost when the vehicle owning them says the link is gone."""

from __future__ import annotations

import asyncio
import math
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from groundstation.link.bus import MessageBus
from groundstation.link.messages import Message
from groundstation.vehicle_state import VehicleState
from missions.errors import LinkLost, Timeout

STREAM_QUEUE = 256  # messages an unread telemetry iterator keeps (the newest)


class Waiters:
    """Futures resolved from the bus: a predicate on the state, a vehicle-clock deadline, or
    the link's loss. One subscriber for all of them, run after the state has handled the
    message."""

    def __init__(self, clock: Callable[[], float], state: VehicleState) -> None:
        self.clock = clock  # the vehicle clock, seconds
        self.state = state
        self.items: list[Wait] = []
        self.streams: weakref.WeakSet[Stream] = weakref.WeakSet()

    def add(self, predicate: Callable[[VehicleState], Any], timeout_s: float | None,
            what: str, on: frozenset[str] | None = None) -> asyncio.Future:
        fut = asyncio.get_running_loop().create_future()
        deadline = math.inf if timeout_s is None else self.clock() + timeout_s
        self.items.append(Wait(fut, predicate, deadline, timeout_s or 0.0, what, on))
        return fut

    def discard(self, fut: asyncio.Future) -> None:
        self.items = [w for w in self.items if w.future is not fut]

    def check(self, now_s: float, name: str) -> None:
        state = self.state
        for w in list(self.items):
            if w.future.done():
                continue
            if w.on is not None and name not in w.on:
                if now_s > w.deadline:
                    w.future.set_exception(self._timeout(w))
                continue
            try:
                value = w.predicate(state)
            except Exception as exc:  # noqa: BLE001 - the script's bug, raised in its wait
                w.future.set_exception(exc)
                continue
            if value:
                w.future.set_result(value)
            elif now_s > w.deadline:
                w.future.set_exception(self._timeout(w))

    @staticmethod
    def _timeout(w: Wait) -> Timeout:
        return Timeout(f"{w.what or 'condition'}: not reached within {w.timeout_s:g} s "
                       "(vehicle clock)")

    def fail_all(self, exc_factory: Callable[[], Exception]) -> None:
        for w in self.items:
            if not w.future.done():
                w.future.set_exception(exc_factory())
        for stream in list(self.streams):
            stream.fail(exc_factory())


@dataclass(frozen=True)
class Wait:
    future: asyncio.Future
    predicate: Callable[[VehicleState], Any]
    deadline: float
    timeout_s: float
    what: str
    on: frozenset[str] | None = None  # evaluate only after these messages (None: after any)


class Stream:
    """An async iterator over messages from the bus, mapped to records (None = skip); it
    unsubscribes when closed, left (`async with`) or garbage collected, and raises LinkLost
    as the waits do. An unread stream keeps only the newest STREAM_QUEUE entries."""

    def __init__(self, bus: MessageBus, waiters: Waiters, names: list[str] | None,
                 convert: Callable[[Message], Any | None], first: Any = None,
                 gone: str | None = None) -> None:
        self._waiters = waiters
        self._convert = convert
        self._queue: asyncio.Queue[tuple[str, Any]] = asyncio.Queue(STREAM_QUEUE)
        if first is not None:
            self._queue.put_nowait(("record", first))
        ref = weakref.ref(self)  # the bus must not keep an abandoned stream alive

        def put(msg: Message) -> None:
            stream = ref()
            if stream is not None:
                stream._put(("message", msg))

        self._unsubscribe: Callable[[], None] | None = bus.subscribe(put, names)
        waiters.streams.add(self)
        if gone:  # the link is already gone: the first read raises
            self.fail(LinkLost(gone))

    def _put(self, entry: tuple[str, Any]) -> None:
        if self._queue.full():
            self._queue.get_nowait()
        self._queue.put_nowait(entry)

    def fail(self, exc: BaseException) -> None:
        self._put(("error", exc))

    def __aiter__(self) -> Stream:
        return self

    async def __anext__(self) -> Any:
        while True:
            if self._unsubscribe is None and self._queue.empty():
                raise StopAsyncIteration
            kind, value = await self._queue.get()
            if kind == "error":
                self.close()
                raise value
            record = value if kind == "record" else self._convert(value)
            if record is not None:
                return record

    def close(self) -> None:
        if self._unsubscribe is not None:
            self._unsubscribe()
            self._unsubscribe = None
            self._waiters.streams.discard(self)

    async def aclose(self) -> None:
        self.close()

    async def __aenter__(self) -> Stream:
        return self

    async def __aexit__(self, *exc: object) -> None:
        self.close()

    def __del__(self) -> None:
        if getattr(self, "_unsubscribe", None) is not None:
            self._unsubscribe()
