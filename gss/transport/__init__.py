"""Message transports behind one interface: in-process (batch) and Zenoh (processes).

``ZenohBus`` is imported lazily so that batch runs on the in-process bus do not load zenoh.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from gss.transport.bus import ALIVE_PREFIX, Bus, QueueSubscriber, TypedSubscriber
from gss.transport.inprocess import InProcessBus

if TYPE_CHECKING:
    from gss.transport.zenoh_bus import ZenohBus

__all__ = [
    "ALIVE_PREFIX",
    "Bus",
    "InProcessBus",
    "QueueSubscriber",
    "TypedSubscriber",
    "ZenohBus",
]


def __getattr__(name: str) -> Any:
    if name == "ZenohBus":
        from gss.transport.zenoh_bus import ZenohBus

        return ZenohBus
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
