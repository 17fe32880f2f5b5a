"""The synchronous in-process bus and the schema-checking subscriber."""

from __future__ import annotations

import logging

import numpy as np
import pytest

from gss import schema
from gss.schema import COMMAND, SENSORS, encode
from gss.transport import Bus, InProcessBus, TypedSubscriber
from gss.transport.inprocess import key_matches


def test_is_a_bus_and_context_manager():
    with InProcessBus() as bus:
        assert isinstance(bus, Bus)
    with pytest.raises(RuntimeError):
        bus.publish("a/b", b"x")
    bus.close()  # idempotent


@pytest.mark.parametrize(
    ("pattern", "key", "match"),
    [
        ("a/b", "a/b", True),
        ("a/b", "a/c", False),
        ("a/*", "a/b", True),
        ("a/*", "a/b/c", False),
        ("a/**", "a", True),
        ("a/**", "a/b/c", True),
        ("**", "x/y", True),
        ("*/status/**", "sim/status/plant", True),
        ("a/**/c", "a/c", True),
        ("a/**/c", "a/x/y/c", True),
        ("a/**/c", "a/x/y", False),
    ],
)
def test_key_matching(pattern, key, match):
    assert key_matches(pattern, key) is match


def test_publish_order_is_deterministic_and_breadth_first():
    bus = InProcessBus()
    log: list[tuple[str, str, bytes]] = []

    def first(key, payload):
        log.append(("first", key, payload))
        if payload == b"1":  # a publish inside a callback waits behind the current delivery
            bus.publish("t/reply", b"r1")

    bus.subscribe("t/data", first)
    bus.subscribe("t/**", lambda k, p: log.append(("all", k, p)))
    bus.publish("t/data", b"1")
    bus.publish("t/data", b"2")
    assert log == [
        ("first", "t/data", b"1"),
        ("all", "t/data", b"1"),
        ("all", "t/reply", b"r1"),
        ("first", "t/data", b"2"),
        ("all", "t/data", b"2"),
    ]


def test_undeclare_and_invalid_keys():
    bus = InProcessBus()
    got = []
    h = bus.subscribe("a/b", lambda k, p: got.append(p))
    bus.publish("a/b", b"1")
    h.undeclare()
    h.undeclare()
    bus.publish("a/b", b"2")
    assert got == [b"1"]
    for bad in ("a/*", "", "a//b", "a/$*"):
        with pytest.raises(ValueError):
            bus.publish(bad, b"x")


def test_lock_step_loop_does_not_recurse():
    """A ping-pong answered inside callbacks runs 5000 rounds without deepening the stack."""
    bus = InProcessBus()
    count = 0

    def plant(key, payload):
        nonlocal count
        count += 1
        if count < 5000:
            bus.publish("ping", payload)

    bus.subscribe("ping", lambda k, p: bus.publish("pong", p))
    bus.subscribe("pong", plant)
    bus.publish("ping", b"x")
    assert count == 5000


def test_callback_error_propagates_and_clears_pending():
    bus = InProcessBus()
    seen = []

    def boom(key, payload):
        bus.publish("later", b"x")
        raise RuntimeError("boom")

    bus.subscribe("now", boom)
    bus.subscribe("later", lambda k, p: seen.append(p))
    with pytest.raises(RuntimeError):
        bus.publish("now", b"1")
    bus.publish("later", b"2")
    assert seen == [b"2"]


def test_queue_subscriber():
    bus = InProcessBus()
    q = bus.queue_subscriber("robot/*")
    assert q.get(timeout=5.0) is None  # nothing can arrive without threads: no waiting
    bus.publish("robot/sensors", b"a")
    bus.publish("robot/command", b"b")
    assert q.qsize() == 2
    assert q.get() == b"a" and q.last_key == "robot/sensors"
    assert q.get(0) == b"b" and q.last_key == "robot/command"
    assert q.get(0) is None
    q.close()
    bus.publish("robot/sensors", b"c")
    assert q.get(0) is None


def test_liveliness_joins_and_leaves():
    bus = InProcessBus()
    events = []
    plant = bus.declare_liveliness("plant")
    bus.watch_liveliness(lambda name, alive: events.append((name, alive)))
    assert events == [("plant", True)]  # nodes already alive are reported first
    stab = bus.declare_liveliness("stabilizer")
    plant.undeclare()
    plant.undeclare()
    assert events == [("plant", True), ("stabilizer", True), ("plant", False)]
    assert bus.alive_nodes() == ["stabilizer"]
    stab.undeclare()
    assert events[-1] == ("stabilizer", False)
    with pytest.raises(ValueError):
        bus.declare_liveliness("a/b")


def _bad_payloads():
    good = encode(SENSORS, 1, 0.005, SENSORS.zeros())
    other_version = good[:2] + (schema.SCHEMA_VERSION + 1).to_bytes(2, "little") + good[4:]
    return {
        "too_short": b"xx",
        "bad_magic": b"\x80\x04" + good[2:],
        "bad_version": other_version,
        "bad_length": good[:-8],
        "wrong_type": encode(COMMAND, 1, 0.005, COMMAND.zeros()),
    }


def test_typed_subscriber_counts_rejects_and_goes_on(caplog):
    bus = InProcessBus()
    got = []
    sub = TypedSubscriber(bus, SENSORS, got.append, log_interval_s=3600.0)
    data = np.arange(SENSORS.size, dtype=float)
    bad = _bad_payloads()
    with caplog.at_level(logging.ERROR, logger="gss.transport.bus"):
        for tick in range(3):
            bus.publish_msg(SENSORS, tick, tick * 0.005, data)
            for payload in bad.values():
                bus.publish(SENSORS.key, payload)
        bus.publish(SENSORS.key, b"xx")
    assert [m.tick for m in got] == [0, 1, 2]
    assert got[2]["joint_pos"].tolist() == list(range(12))
    assert sub.received == 3 and sub.rejected == 3 * len(bad) + 1
    assert sub.rejected_by_reason == {r: 3 for r in bad} | {"too_short": 4}
    assert sub.latest is got[-1]
    # rate-limited: one line per reason in the interval, each naming its reason
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == len(bad)
    for reason in bad:
        assert sum(f": {reason}: " in line for line in lines) == 1


def test_typed_subscriber_log_reports_suppressed(caplog, monkeypatch):
    clock = [100.0]
    monkeypatch.setattr("gss.transport.bus.time.monotonic", lambda: clock[0])
    bus = InProcessBus()
    sub = TypedSubscriber(bus, "robot/sensors", log_interval_s=5.0)
    with caplog.at_level(logging.ERROR, logger="gss.transport.bus"):
        for _ in range(4):
            bus.publish(SENSORS.key, b"")
        clock[0] += 6.0
        bus.publish(SENSORS.key, b"")
    lines = [r.getMessage() for r in caplog.records]
    assert sub.rejected == 5 and len(lines) == 2
    assert "too_short" in lines[0] and "3 more of this reason suppressed" in lines[1]


def test_typed_subscriber_pull_mode_and_wildcards():
    bus = InProcessBus()
    sub = TypedSubscriber(bus, "**")
    bus.publish_msg(SENSORS, 4, 0.02, SENSORS.zeros())
    bus.publish_msg(schema.STATUS, 4, 0.02, [0, 4, 0, 0, 0], key="sim/status/plant")
    bus.publish(COMMAND.key, encode(SENSORS, 5, 0.025, SENSORS.zeros()))  # wrong key for type
    bus.publish("unknown/topic", encode(SENSORS, 5, 0.025, SENSORS.zeros()))
    first, second = sub.get(1.0), sub.get(1.0)
    assert first.spec is SENSORS and first.tick == 4
    assert second.spec is schema.STATUS and second["ticks"][0] == 4
    assert sub.get(1.0) is None
    assert sub.rejected_by_reason == {"wrong_type": 2}
    sub.close()
    bus.publish_msg(SENSORS, 6, 0.03, SENSORS.zeros())
    assert sub.get(0) is None and sub.received == 2
    with pytest.raises(RuntimeError):
        TypedSubscriber(bus, SENSORS, lambda m: None).get(0)


def test_non_finite_command_is_never_published():
    bus = InProcessBus()
    got = []
    bus.subscribe(COMMAND.key, lambda k, p: got.append(p))
    bad = COMMAND.zeros()
    bad[0] = np.nan
    with pytest.raises(schema.SchemaError):
        bus.publish_msg(COMMAND, 0, 0.0, bad)
    assert got == []


def test_a_well_formed_message_outside_the_tick_window_is_rejected_and_counted():
    bus = InProcessBus()
    got = []
    sub = TypedSubscriber(bus, SENSORS.key, got.append, window=lambda: (5, 7))
    for tick in (4, 5, 7, 8, 10**12):
        bus.publish_msg(SENSORS, tick, tick * 0.005, SENSORS.zeros())
    assert [m.tick for m in got] == [5, 7]
    assert sub.rejected == 3 and sub.rejected_by_reason == {"tick_out_of_window": 3}


def test_the_nodes_tick_window_is_tight_in_lock_step_and_ends_with_the_episode():
    from gss.nodes import LOCKSTEP_AHEAD, TICK_BEHIND, Node
    from gss.run_config import RunConfig

    lockstep = Node(InProcessBus(), RunConfig())
    assert lockstep.tick_window(0) == (0, LOCKSTEP_AHEAD)
    assert lockstep.tick_window(1000) == (1000 - TICK_BEHIND, 1000 + LOCKSTEP_AHEAD)
    realtime = Node(InProcessBus(), RunConfig().with_values(run__mode="realtime"))
    assert realtime.tick_window(10) == (0, 2001)  # 10 s: ticks 0..2000 plus the last reply
