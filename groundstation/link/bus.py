"""The message bus: the one place decoded messages flow out of a link, to every subscriber.

Subscribers are plain callables run in order on the link's task; one that raises is reported
and does not stop the others. Protocol clients wait for replies through `wait_for`, an
asyncio future resolved by a predicate, instead of polling by message name.
"""

from __future__ import annotations

import asyncio
import logging
from collections.abc import Callable, Iterable

from groundstation.link.messages import Message

log = logging.getLogger(__name__)
Subscriber = Callable[[Message], None]


class MessageBus:
    def __init__(self) -> None:
        self._all: list[Subscriber] = []
        self._by_name: dict[str, list[Subscriber]] = {}

    def subscribe(self, callback: Subscriber, names: Iterable[str] | None = None
                  ) -> Callable[[], None]:
        """Call `callback` for every message (or those named); returns the unsubscribe."""
        if names is None:
            self._all.append(callback)
            return lambda: self._all.remove(callback) if callback in self._all else None
        keys = list(names)
        for name in keys:
            self._by_name.setdefault(name, []).append(callback)

        def unsubscribe() -> None:
            for name in keys:
                subs = self._by_name.get(name, [])
                if callback in subs:
                    subs.remove(callback)

        return unsubscribe

    def publish(self, msg: Message) -> None:
        for callback in (*self._all, *self._by_name.get(msg.name, ())):
            try:
                callback(msg)
            except Exception:  # noqa: BLE001 - one bad subscriber must not starve the rest
                log.exception("subscriber failed on %s", msg.name)

    def queue(self, names: Iterable[str], maxsize: int = 0
              ) -> tuple[asyncio.Queue[Message], Callable[[], None]]:
        """An asyncio queue fed with the named messages, and its unsubscribe."""
        q: asyncio.Queue[Message] = asyncio.Queue(maxsize)

        def put(msg: Message) -> None:
            if maxsize and q.full():
                q.get_nowait()  # keep the newest
            q.put_nowait(msg)

        return q, self.subscribe(put, names)

    async def wait_for(self, names: Iterable[str], predicate: Callable[[Message], bool],
                       timeout: float) -> Message | None:
        """The first named message for which predicate holds, or None after timeout."""
        loop = asyncio.get_running_loop()
        fut: asyncio.Future[Message] = loop.create_future()

        def check(msg: Message) -> None:
            if not fut.done() and predicate(msg):
                fut.set_result(msg)

        unsubscribe = self.subscribe(check, names)
        try:
            return await asyncio.wait_for(fut, timeout)
        except TimeoutError:
            return None
        finally:
            unsubscribe()
