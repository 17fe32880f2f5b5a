"""The transport interface every node talks to, and the schema-checking subscriber.

Nodes only see ``Bus``; whether messages travel over Zenoh between processes or synchronously
inside one process is the launcher's choice. Payloads are the schema's bytes; ``TypedSubscriber``
turns them into ``Message`` objects and absorbs malformed ones (counted and logged) so that one
bad sender never stops a run.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from abc import ABC, abstractmethod
from collections import Counter
from collections.abc import Callable, Mapping
from typing import Protocol

import numpy as np

from gss.schema import Message, MessageSpec, SchemaError, check_tick, decode, encode, spec_for_key

log = logging.getLogger(__name__)

ALIVE_PREFIX = "gss/alive"
"""Liveliness tokens live at ``gss/alive/<node>``."""

PayloadCallback = Callable[[str, bytes], None]
"""Called with (concrete key, payload) for each sample."""

LivelinessCallback = Callable[[str, bool], None]
"""Called with (node name, alive) on joins and leaves."""


class Handle(Protocol):
    """Something declared on a bus that can be withdrawn."""

    def undeclare(self) -> None: ...


def check_node_name(name: str) -> str:
    """A node name is one key chunk, so ``gss/alive/<name>`` is a concrete key."""
    if not name or any(ch in name for ch in "/*$?#"):
        raise ValueError(f"invalid node name {name!r}")
    return name


def check_key(key: str, *, wildcards: bool) -> str:
    """Reject empty chunks, and wildcards where a concrete key is needed (publishing)."""
    chunks = key.split("/")
    if not key or any(not c for c in chunks):
        raise ValueError(f"invalid key expression {key!r}")
    for c in chunks:
        if c in ("*", "**"):
            if not wildcards:
                raise ValueError(f"key {key!r} must be concrete to publish on it")
        elif any(ch in c for ch in "*$?#"):
            raise ValueError(f"unsupported key chunk {c!r} in {key!r}")
    return key


class QueueSubscriber:
    """Pull-style subscription: samples queue up until ``get`` takes them.

    The transport thread only enqueues, so a slow consumer never stalls the session (Zenoh
    delivers a subscriber's samples in order on a shared thread: head-of-line blocking).
    """

    def __init__(self, blocking: bool = True) -> None:
        self._q: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()
        self._blocking = blocking
        self._handle: Handle | None = None
        self.last_key: str | None = None

    def _push(self, key: str, payload: bytes) -> None:
        self._q.put((key, payload))

    def get(self, timeout: float | None = None) -> bytes | None:
        """The next payload, or None after ``timeout`` seconds (None waits forever).

        On a bus without threads nothing can arrive while waiting, so it never blocks there.
        """
        try:
            if self._blocking:
                key, payload = self._q.get(timeout=timeout)
            else:
                key, payload = self._q.get_nowait()
        except queue.Empty:
            return None
        self.last_key = key
        return payload

    def qsize(self) -> int:
        return self._q.qsize()

    def undeclare(self) -> None:
        if self._handle is not None:
            self._handle.undeclare()
            self._handle = None

    close = undeclare


class Bus(ABC):
    """Publish/subscribe of schema payloads plus node liveliness; a context manager."""

    #: Whether a blocking wait can see new samples (False for the synchronous in-process bus).
    threaded: bool = True

    @abstractmethod
    def publish(self, key: str, payload: bytes) -> None:
        """Send ``payload`` on the concrete key ``key``."""

    @abstractmethod
    def subscribe(self, key: str, callback: PayloadCallback) -> Handle:
        """Call ``callback(key, payload)`` for every sample matching the key expression."""

    @abstractmethod
    def declare_liveliness(self, node_name: str) -> Handle:
        """Announce that ``node_name`` is alive until the handle is undeclared or the bus closes."""

    @abstractmethod
    def watch_liveliness(self, callback: LivelinessCallback) -> Handle:
        """Report nodes already alive, then every join and leave, as ``callback(name, alive)``."""

    @abstractmethod
    def close(self) -> None:
        """Release everything; idempotent."""

    def queue_subscriber(self, key: str) -> QueueSubscriber:
        """A pull-style subscription on ``key``: ``get(timeout) -> bytes | None``."""
        sub = QueueSubscriber(blocking=self.threaded)
        sub._handle = self.subscribe(key, sub._push)
        return sub

    def publish_msg(
        self,
        spec: MessageSpec,
        tick: int,
        sim_time: float,
        values: np.ndarray | Mapping[str, object],
        key: str | None = None,
    ) -> None:
        """Encode and publish on ``key`` (default: the spec's key; sub-keys are allowed)."""
        self.publish(key or spec.key, encode(spec, tick, sim_time, values))

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class TypedSubscriber:
    """Decode samples with the schema; count and log rejects instead of raising.

    With ``callback`` each valid ``Message`` is handed over as it arrives; without, messages
    queue up for ``get(timeout)``. ``latest`` is always the last valid message (for free-running
    nodes that want the newest command). A payload is checked against the type its key carries,
    so a wildcard subscription still catches a message sent on the wrong key; with ``window``
    (a callable giving the acceptable tick range now) a tick outside it is a reject too.
    """

    def __init__(
        self,
        bus: Bus,
        key: str | MessageSpec,
        callback: Callable[[Message], None] | None = None,
        *,
        log_interval_s: float = 5.0,
        name: str | None = None,
        window: Callable[[], tuple[int, int]] | None = None,
    ) -> None:
        self.key = key.key if isinstance(key, MessageSpec) else key
        self.name = name or self.key
        self.received = 0
        self.rejected = 0
        self.rejected_by_reason: Counter[str] = Counter()
        self.latest: Message | None = None
        self._callback = callback
        self._window = window
        self._blocking = bus.threaded
        self._queue: queue.SimpleQueue[Message] | None = None if callback else queue.SimpleQueue()
        self._log_interval = log_interval_s
        self._last_log: dict[str, float] = {}
        self._suppressed: Counter[str] = Counter()
        self._lock = threading.Lock()
        self._handle = bus.subscribe(self.key, self._on_sample)

    def _on_sample(self, key: str, payload: bytes) -> None:
        try:
            msg = decode(payload, spec_for_key(key) or key)
            if self._window is not None:
                check_tick(msg, self._window())
        except SchemaError as err:
            self._reject(key, err)
            return
        with self._lock:
            self.received += 1
            self.latest = msg
        if self._callback is not None:
            self._callback(msg)
        else:
            assert self._queue is not None
            self._queue.put(msg)

    def _reject(self, key: str, err: SchemaError) -> None:
        now = time.monotonic()
        with self._lock:
            self.rejected += 1
            self.rejected_by_reason[err.reason] += 1
            last = self._last_log.get(err.reason)
            if last is not None and now - last < self._log_interval:
                self._suppressed[err.reason] += 1
                return
            self._last_log[err.reason] = now
            suppressed = self._suppressed.pop(err.reason, 0)
        more = f" ({suppressed} more of this reason suppressed)" if suppressed else ""
        log.error("%s: rejected payload on %s: %s%s", self.name, key, err, more)

    def get(self, timeout: float | None = None) -> Message | None:
        """The next valid message in pull mode, or None after ``timeout``."""
        if self._queue is None:
            raise RuntimeError("TypedSubscriber with a callback has no queue")
        try:
            if self._blocking:
                return self._queue.get(timeout=timeout)
            return self._queue.get_nowait()
        except queue.Empty:
            return None

    def undeclare(self) -> None:
        self._handle.undeclare()

    close = undeclare
