"""Synchronous in-process bus: the same nodes and bytes as over Zenoh, in one thread.

For batch episodes (training data, verification) that must be fast and deterministic. Delivery
is breadth-first through one FIFO: a publish from outside any callback delivers everything it
causes before it returns; a publish from inside a callback is queued behind the current
delivery. So the order depends only on the order of calls, never on timing, and a lock-step loop
that answers inside callbacks does not grow the call stack tick after tick.
"""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Callable

from gss.transport.bus import (
    Bus,
    LivelinessCallback,
    PayloadCallback,
    check_key,
    check_node_name,
)


def key_matches(pattern: str, key: str) -> bool:
    """Zenoh-style matching of a concrete key: ``*`` is one chunk, ``**`` any number (even 0)."""
    return _match(pattern.split("/"), key.split("/"))


def _match(pat: list[str], key: list[str]) -> bool:
    if not pat:
        return not key
    head = pat[0]
    if head == "**":
        return any(_match(pat[1:], key[i:]) for i in range(len(key) + 1))
    if not key:
        return False
    return (head == "*" or head == key[0]) and _match(pat[1:], key[1:])


class _Handle:
    def __init__(self, undeclare: Callable[[], None]) -> None:
        self._undeclare: Callable[[], None] | None = undeclare

    def undeclare(self) -> None:
        if self._undeclare is not None:
            fn, self._undeclare = self._undeclare, None
            fn()


class InProcessBus(Bus):
    """A bus inside one process; callbacks run in the publisher's thread, in FIFO order.

    A callback that raises stops the delivery: the exception reaches the outermost publish and
    the messages still pending are dropped (a batch episode should fail loudly, not limp on).
    """

    threaded = False

    def __init__(self) -> None:
        self._subs: list[tuple[str, PayloadCallback]] = []
        self._match_cache: dict[str, list[PayloadCallback]] = {}
        self._pending: deque[tuple[Callable[..., None], tuple[object, ...]]] = deque()
        self._dispatching = False
        self._alive: Counter[str] = Counter()
        self._watchers: list[LivelinessCallback] = []
        self._closed = False

    # -- delivery ---------------------------------------------------------------------------
    def _post(self, fn: Callable[..., None], *args: object) -> None:
        self._pending.append((fn, args))
        if self._dispatching:
            return
        self._dispatching = True
        try:
            while self._pending:
                f, a = self._pending.popleft()
                f(*a)
        except BaseException:
            self._pending.clear()
            raise
        finally:
            self._dispatching = False

    def _deliver(self, key: str, payload: bytes) -> None:
        callbacks = self._match_cache.get(key)
        if callbacks is None:
            callbacks = [cb for pat, cb in self._subs if key_matches(pat, key)]
            self._match_cache[key] = callbacks
        for cb in callbacks:
            cb(key, payload)

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("bus is closed")

    # -- Bus --------------------------------------------------------------------------------
    def publish(self, key: str, payload: bytes) -> None:
        self._check_open()
        check_key(key, wildcards=False)
        self._post(self._deliver, key, bytes(payload))

    def subscribe(self, key: str, callback: PayloadCallback) -> _Handle:
        self._check_open()
        check_key(key, wildcards=True)
        entry = (key, callback)
        self._subs.append(entry)
        self._match_cache.clear()

        def undeclare() -> None:
            if entry in self._subs:
                self._subs.remove(entry)
                self._match_cache.clear()

        return _Handle(undeclare)

    def declare_liveliness(self, node_name: str) -> _Handle:
        self._check_open()
        name = check_node_name(node_name)
        self._alive[name] += 1
        if self._alive[name] == 1:
            self._post(self._notify, name, True)

        def undeclare() -> None:
            if self._closed:
                return
            self._alive[name] -= 1
            if self._alive[name] == 0:
                del self._alive[name]
                self._post(self._notify, name, False)

        return _Handle(undeclare)

    def _notify(self, name: str, alive: bool) -> None:
        for cb in list(self._watchers):
            cb(name, alive)

    def watch_liveliness(self, callback: LivelinessCallback) -> _Handle:
        self._check_open()
        self._watchers.append(callback)
        for name in sorted(self._alive):
            self._post(callback, name, True)

        def undeclare() -> None:
            if callback in self._watchers:
                self._watchers.remove(callback)

        return _Handle(undeclare)

    def alive_nodes(self) -> list[str]:
        """Names with a live token, sorted."""
        return sorted(self._alive)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._subs.clear()
        self._match_cache.clear()
        self._watchers.clear()
        self._pending.clear()
        self._alive.clear()


__all__ = ["InProcessBus", "key_matches"]
