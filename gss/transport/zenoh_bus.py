"""Zenoh transport between OS processes (eclipse-zenoh 1.x Python API).

Choices measured with zenoh 1.10.2 (docs/design.md#transport): peer mode with no router; listen on
loopback only unless told otherwise (Zenoh's defaults listen on every interface); multicast
scouting off (no surprise peers from the LAN); gossip on, because with it off peers that only
know a hub exchange nothing; publishers BLOCK under congestion (DROP loses lock-step messages
silently); a short lease so a frozen peer's liveliness token expires in about ``lease_s``.

A Python-callback subscriber keeps a non-daemon thread that the interpreter joins *before*
``atexit`` handlers run, so a forgotten session would hang the exit. Every open bus is therefore
closed from a ``threading`` exit hook (which runs before that join) as well as from ``__exit__``.
"""

from __future__ import annotations

import atexit
import json
import logging
import socket
import threading
import weakref
from collections.abc import Callable, Mapping

import zenoh

from gss.transport.bus import (
    ALIVE_PREFIX,
    Bus,
    Handle,
    LivelinessCallback,
    PayloadCallback,
    check_key,
    check_node_name,
)

log = logging.getLogger(__name__)

LOOPBACK = "127.0.0.1"
DEFAULT_LISTEN = (f"tcp/{LOOPBACK}:0",)
"""Loopback, port chosen by the OS: other peers learn it through gossip."""


def loopback_endpoint(port: int) -> str:
    """``tcp/127.0.0.1:<port>``."""
    return f"tcp/{LOOPBACK}:{int(port)}"


def free_ports(n: int = 1, host: str = LOOPBACK) -> list[int]:
    """``n`` distinct TCP ports free on ``host`` right now (bound together, then released)."""
    socks = []
    try:
        for _ in range(n):
            s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            s.bind((host, 0))
            socks.append(s)
        return [s.getsockname()[1] for s in socks]
    finally:
        for s in socks:
            s.close()


def _check_endpoints(endpoints: list[str] | tuple[str, ...]) -> list[str]:
    out = []
    for ep in endpoints:
        proto, sep, addr = str(ep).partition("/")
        if not sep or not proto or not addr:
            raise ValueError(f"endpoint {ep!r} is not of the form proto/address, e.g. tcp/h:p")
        out.append(str(ep))
    return out


def build_config(
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    lease_s: float = 1.0,
    *,
    gossip: bool = True,
    multicast: bool = False,
) -> dict[str, str]:
    """The Zenoh settings as ``{config path: JSON5 value}``, for ``Config.insert_json5``.

    Pure, so that tests can check the exact settings without opening a session.
    """
    if not lease_s > 0:
        raise ValueError("lease_s must be > 0")
    listen_eps = _check_endpoints(list(DEFAULT_LISTEN) if listen is None else listen)
    connect_eps = _check_endpoints(connect or [])
    return {
        "mode": json.dumps("peer"),
        "listen/endpoints": json.dumps(listen_eps),
        "connect/endpoints": json.dumps(connect_eps),
        "scouting/multicast/enabled": json.dumps(multicast),
        "scouting/gossip/enabled": json.dumps(gossip),
        "transport/link/tx/lease": json.dumps(max(1, round(lease_s * 1000))),
        "transport/link/tx/keep_alive": json.dumps(4),
    }


def make_config(settings: Mapping[str, str]) -> zenoh.Config:
    """A ``zenoh.Config`` with ``settings`` (from ``build_config``) inserted."""
    conf = zenoh.Config()
    for path, value in settings.items():
        conf.insert_json5(path, value)
    return conf


_CONGESTION = {"block": zenoh.CongestionControl.BLOCK, "drop": zenoh.CongestionControl.DROP}

_open_buses: weakref.WeakSet[ZenohBus] = weakref.WeakSet()
_exit_hook_lock = threading.Lock()
_exit_hook_installed = False


def _close_all() -> None:
    for bus in list(_open_buses):
        bus.close()


def _install_exit_hook() -> None:
    global _exit_hook_installed
    with _exit_hook_lock:
        if _exit_hook_installed:
            return
        _exit_hook_installed = True
    register = getattr(threading, "_register_atexit", None)  # runs before threads are joined
    if register is not None:
        try:
            register(_close_all)
        except RuntimeError:  # already shutting down
            pass
    atexit.register(_close_all)


class _ZHandle:
    """Wraps a Zenoh subscriber or token; safe to undeclare twice or after the session closed.

    The bus holds every declared entity until it is undeclared or the bus closes: Zenoh
    undeclares a liveliness token as soon as the Python object is garbage-collected, so a
    caller that drops the handle must not silently become "dead".
    """

    def __init__(self, bus: ZenohBus, obj: object) -> None:
        self._bus = bus
        self._obj: object | None = obj
        bus._entities.add(self)

    def undeclare(self) -> None:
        obj, self._obj = self._obj, None
        self._bus._entities.discard(self)
        if obj is not None and not self._bus.closed:
            obj.undeclare()  # type: ignore[attr-defined]


class ZenohBus(Bus):
    """A Zenoh peer session behind the ``Bus`` interface.

    ``congestion`` is ``"block"`` (lock-step: never lose a message) or ``"drop"`` (free-running
    streams where the newest sample matters). ``express`` sends each message at once instead of
    batching it, which suits small lock-step messages.
    """

    def __init__(
        self,
        listen: list[str] | None = None,
        connect: list[str] | None = None,
        lease_s: float = 1.0,
        *,
        congestion: str = "block",
        express: bool = True,
        gossip: bool = True,
        extra_config: Mapping[str, str] | None = None,
    ) -> None:
        if congestion not in _CONGESTION:
            raise ValueError(f"congestion must be one of {sorted(_CONGESTION)}")
        settings = build_config(listen, connect, lease_s, gossip=gossip)
        settings.update(extra_config or {})
        self.settings = settings
        self._congestion = _CONGESTION[congestion]
        self._express = express
        self._lock = threading.Lock()
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._entities: set[_ZHandle] = set()
        self._closed = False
        _install_exit_hook()
        self._session = zenoh.open(make_config(settings))
        _open_buses.add(self)

    @property
    def closed(self) -> bool:
        return self._closed

    @property
    def session(self) -> zenoh.Session:
        """The underlying session, for what the interface does not cover."""
        return self._session

    def _check_open(self) -> None:
        if self._closed:
            raise RuntimeError("bus is closed")

    def publish(self, key: str, payload: bytes) -> None:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self._declare_publisher(key)
        pub.put(payload)

    def _declare_publisher(self, key: str) -> zenoh.Publisher:
        check_key(key, wildcards=False)
        with self._lock:
            self._check_open()
            pub = self._publishers.get(key)
            if pub is None:
                pub = self._session.declare_publisher(
                    key, congestion_control=self._congestion, express=self._express
                )
                self._publishers[key] = pub
            return pub

    def subscribe(self, key: str, callback: PayloadCallback) -> Handle:
        check_key(key, wildcards=True)
        self._check_open()

        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            _guarded(callback, str(sample.key_expr), sample.payload.to_bytes())

        return _ZHandle(self, self._session.declare_subscriber(key, on_sample))

    def declare_liveliness(self, node_name: str) -> Handle:
        self._check_open()
        key = f"{ALIVE_PREFIX}/{check_node_name(node_name)}"
        return _ZHandle(self, self._session.liveliness().declare_token(key))

    def watch_liveliness(self, callback: LivelinessCallback) -> Handle:
        self._check_open()
        start = len(ALIVE_PREFIX) + 1

        def on_sample(sample: zenoh.Sample) -> None:
            name = str(sample.key_expr)[start:]
            _guarded(callback, name, sample.kind == zenoh.SampleKind.PUT)

        sub = self._session.liveliness().declare_subscriber(
            f"{ALIVE_PREFIX}/*", on_sample, history=True
        )
        return _ZHandle(self, sub)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
        _open_buses.discard(self)
        self._session.close()
        self._publishers.clear()
        self._entities.clear()


def _guarded(callback: Callable[..., None], *args: object) -> None:
    """Run a user callback on Zenoh's thread; an exception is logged, never kills the thread."""
    try:
        callback(*args)
    except Exception:
        log.exception("callback %r raised on %s", callback, args[0])
