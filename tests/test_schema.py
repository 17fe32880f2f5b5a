"""The signal schema: exact round trips, and every malformed payload refused for its reason."""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from gss import schema
from gss.schema import (
    COMMAND,
    HEADER,
    MAGIC,
    MESSAGES,
    SCHEMA_VERSION,
    SENSORS,
    Field,
    MessageSpec,
    SchemaError,
    decode,
    encode,
    spec_for_key,
)

EXPECTED_SIZES = {
    "robot/sensors": [("joint_pos", 12), ("gyro", 3), ("accel", 3), ("ft_left", 6),
                      ("ft_right", 6)],
    "robot/command": [("joint_pos", 12), ("joint_vel", 12), ("stance", 1)],
    "platform/state": [("pose", 6), ("vel", 6), ("acc", 6), ("impact", 1), ("push", 3)],
    "robot/truth": [("base_pos", 3), ("base_quat", 4), ("base_lin_vel", 3), ("base_ang_vel", 3),
                    ("joint_pos", 12), ("joint_vel", 12), ("com", 3), ("com_vel", 3),
                    ("zmp", 3), ("flip", 2), ("failed", 1), ("failure_code", 1)],
    "gss/stabilizer": [("active", 35), ("level", 35), ("ddtheta", 12), ("q", 35),
                       ("theta_d", 12), ("stance", 1), ("x", 113)],
    "sim/status": [("late_commands", 1), ("ticks", 1), ("rejected", 1), ("lost_peer", 1),
                   ("longest_late", 1)],
    "robot/late": [("command_tick", 1), ("streak", 1)],
}  # fmt: skip


def _payload(spec: MessageSpec, *, magic=MAGIC, version=SCHEMA_VERSION, type_id=None,
             reserved=0, tick=7, sim_time=0.035, data=None) -> bytes:  # fmt: skip
    """A payload built by hand, independent of ``encode``, to forge malformed ones."""
    data = np.arange(spec.size, dtype="<f8") if data is None else np.asarray(data, "<f8")
    type_id = spec.type_id if type_id is None else type_id
    return HEADER.pack(magic, version, type_id, reserved, tick, sim_time) + data.tobytes()


def test_table_matches_the_brief():
    assert {k: [(f.name, f.size) for f in s.fields] for k, s in MESSAGES.items()} == EXPECTED_SIZES
    assert all(s.key == k for k, s in MESSAGES.items())
    assert len({s.type_id for s in MESSAGES.values()}) == len(MESSAGES)
    assert COMMAND.finite_required and not SENSORS.finite_required


@pytest.mark.parametrize("bad", [-1.0, 4.0, 1.5, 1e300])
def test_a_command_whose_stance_is_no_stance_code_is_rejected(bad):
    data = np.zeros(COMMAND.size)
    data[COMMAND.slices["stance"]] = bad
    with pytest.raises(SchemaError) as err:
        decode(_payload(COMMAND, data=data), COMMAND)
    assert err.value.reason == "bad_values" and "stance" in str(err.value)
    data[COMMAND.slices["stance"]] = 3.0
    assert decode(_payload(COMMAND, data=data), COMMAND)["stance"][0] == 3.0


def test_names_slices_and_columns():
    names = SENSORS.names()
    assert len(names) == SENSORS.size == 30
    assert names[:2] == ["joint_pos.L_hip_yaw", "joint_pos.L_hip_roll"]
    assert names[11] == "joint_pos.R_ankle_roll"
    assert names[12:15] == ["gyro.x", "gyro.y", "gyro.z"]
    assert names[18:24] == ["ft_left.fx", "ft_left.fy", "ft_left.fz", "ft_left.tx", "ft_left.ty",
                            "ft_left.tz"]  # fmt: skip
    assert SENSORS.slices["gyro"] == slice(12, 15)
    assert SENSORS.columns()[12] == "robot/sensors/gyro.x"
    assert schema.STATUS.names() == [
        "late_commands",
        "ticks",
        "rejected",
        "lost_peer",
        "longest_late",
    ]
    assert schema.TRUTH.names()[3:7] == [f"base_quat.{c}" for c in "xyzw"]
    assert schema.PLATFORM.names()[3:6] == ["pose.roll", "pose.pitch", "pose.yaw"]
    assert schema.STABILIZER.names()[0] == "active.joint_L_hip_yaw"
    assert schema.STABILIZER.names()[69] == "level.zmp_y"
    assert schema.STABILIZER.names()[-113].startswith("x.")
    for spec in MESSAGES.values():
        assert len(set(spec.names())) == spec.size
        assert spec.payload_size == HEADER.size + 8 * spec.size


@pytest.mark.parametrize("key", sorted(MESSAGES))
def test_round_trip_bit_exact(key):
    spec = MESSAGES[key]
    rng = np.random.default_rng(zlib.crc32(key.encode()))
    # Awkward but finite values: subnormals, signed zero, extremes; each must survive exactly.
    data = rng.normal(size=spec.size) * 10.0 ** rng.integers(-300, 300, size=spec.size)
    data[0] = -0.0
    data[-1] = 5e-324
    for f in spec.coded:  # integer codes must be codes (a valid one; invalid ones are rejected)
        data[spec.slices[f.name]] = f.codes - 1
    tick, sim_time = 2**64 - 1, 1234.565
    payload = encode(spec, tick, sim_time, data)
    assert len(payload) == spec.payload_size
    msg = decode(payload, spec)
    assert msg.spec is spec and msg.tick == tick and msg.sim_time == sim_time
    assert msg.data.tobytes() == data.astype("<f8").tobytes()
    assert not msg.data.flags.writeable
    for name, s in spec.slices.items():
        assert msg[name].tobytes() == data[s].tobytes()
    # the dict form gives the same bytes
    assert encode(spec, tick, sim_time, msg.as_dict()) == payload
    assert decode(payload).spec is spec  # no expectation: the type id alone decides


def test_a_block_carries_consecutive_ticks_and_splits_into_their_rows():
    """platform/state: 1..rows ticks in one payload; rows_of gives each tick's message (tick,
    time as every node stamps it, the row's values). Other messages carry one tick."""
    block = schema.PLATFORM
    assert block.rows == 64
    assert all(s.rows == 1 for s in MESSAGES.values() if s is not block)
    data = np.arange(5 * block.size, dtype=float).reshape(5, block.size)
    payload = encode(block, 40, 40 * 0.005, data)
    assert len(payload) == HEADER.size + 8 * data.size
    rows = schema.rows_of(decode(payload, block), 0.005)
    assert [r.tick for r in rows] == [40, 41, 42, 43, 44]
    assert [r.sim_time for r in rows] == [k * 0.005 for k in range(40, 45)]
    assert all(r.spec is block for r in rows)
    assert np.array_equal(rows[3]["pose"], data[3, :6]) and not rows[3].data.flags.writeable
    msg = decode(encode(block, 7, 0.035, data[0]), block)
    assert schema.rows_of(msg, 0.005) == [msg]  # one tick: the message itself
    for bad in (payload[:-8], payload[: HEADER.size], payload + payload[HEADER.size :] * 13):
        with pytest.raises(SchemaError) as err:  # part of a row, no row, 70 rows
            decode(bad, block)
        assert err.value.reason == "bad_length"
    nan = data.copy()
    nan[4, 2] = np.nan  # a non-finite value in any row rejects the block
    with pytest.raises(SchemaError) as err:
        decode(HEADER.pack(MAGIC, SCHEMA_VERSION, block.type_id, 0, 1, 0.005) + nan.tobytes())
    assert err.value.reason == "non_finite" and "'pose'" in str(err.value)
    with pytest.raises(SchemaError) as err:  # the block's last tick past uint64
        decode(
            HEADER.pack(MAGIC, SCHEMA_VERSION, block.type_id, 0, 2**64 - 2, 0.0) + data.tobytes()
        )
    assert err.value.reason == "bad_header"
    with pytest.raises(SchemaError) as err:
        encode(block, 0, 0.0, np.zeros((65, block.size)))
    assert err.value.reason == "bad_values"


def test_sensors_may_carry_nan_commands_may_not():
    data = SENSORS.zeros()
    data[SENSORS.slices["gyro"]] = [np.nan, np.inf, -np.inf]
    msg = decode(encode(SENSORS, 1, 0.005, data), SENSORS)
    assert np.isnan(msg["gyro"][0]) and np.isinf(msg["gyro"][1:]).all()
    bad = COMMAND.zeros()
    bad[COMMAND.slices["joint_vel"]][3] = np.nan
    with pytest.raises(SchemaError) as err:
        encode(COMMAND, 1, 0.005, bad)
    assert err.value.reason == "non_finite" and "joint_vel" in str(err.value)


def _forged_cases():
    nan_cmd = np.zeros(COMMAND.size)
    nan_cmd[0] = np.nan
    inf_cmd = np.zeros(COMMAND.size)
    inf_cmd[-1] = -np.inf
    good = _payload(SENSORS)
    return [
        ("empty", b"", None, "too_short"),
        ("short header", good[: HEADER.size - 1], None, "too_short"),
        ("bad magic", _payload(SENSORS, magic=b"XX"), None, "bad_magic"),
        ("pickle", b"\x80\x04\x95" + bytes(40), None, "bad_magic"),
        ("old version", _payload(SENSORS, version=SCHEMA_VERSION - 1), None, "bad_version"),
        ("new version", _payload(SENSORS, version=SCHEMA_VERSION + 1), None, "bad_version"),
        ("unknown type", _payload(SENSORS, type_id=999), None, "unknown_type"),
        ("type 0", _payload(SENSORS, type_id=0), None, "unknown_type"),
        ("header only", good[: HEADER.size], None, "bad_length"),
        ("truncated", good[:-8], None, "bad_length"),
        ("odd length", good[:-3], None, "bad_length"),
        ("too long", good + bytes(8), None, "bad_length"),
        ("wrong type for key", _payload(COMMAND), SENSORS, "wrong_type"),
        ("wrong type by key", _payload(COMMAND), "robot/sensors", "wrong_type"),
        ("key not in schema", _payload(COMMAND), "not/a/topic", "wrong_type"),
        ("nan sim_time", _payload(SENSORS, sim_time=float("nan")), None, "bad_header"),
        ("inf sim_time", _payload(SENSORS, sim_time=float("inf")), None, "bad_header"),
        ("negative sim_time", _payload(SENSORS, sim_time=-0.005), None, "bad_header"),
        ("reserved set", _payload(SENSORS, reserved=1), None, "bad_header"),
        ("nan command", _payload(COMMAND, data=nan_cmd), COMMAND, "non_finite"),
        ("inf command", _payload(COMMAND, data=inf_cmd), None, "non_finite"),
    ]


@pytest.mark.parametrize(
    ("payload", "expected", "reason"),
    [c[1:] for c in _forged_cases()],
    ids=[c[0] for c in _forged_cases()],
)
def test_malformed_payloads_rejected_with_reason(payload, expected, reason):
    with pytest.raises(SchemaError) as err:
        decode(payload, expected)
    assert err.value.reason == reason
    assert str(err.value).startswith(reason + ": ") and err.value.detail
    assert isinstance(err.value, ValueError)


def test_sub_keys_resolve_to_their_spec():
    assert spec_for_key("sim/status/plant") is schema.STATUS
    assert spec_for_key("sim/status") is schema.STATUS
    assert spec_for_key("robot/sensorsX") is None
    assert spec_for_key("nothing") is None
    payload = encode(schema.STATUS, 3, 0.0, [0.0, 3.0, 0.0, 0.0, 0.0])
    assert decode(payload, "sim/status/plant")["ticks"][0] == 3.0


def test_encode_refuses_bad_values():
    good = {f.name: np.zeros(f.size) for f in COMMAND.fields}
    cases = [
        (np.zeros(COMMAND.size - 1), "bad_values"),
        (np.zeros((2, COMMAND.size)), "bad_values"),
        ({"joint_pos": np.zeros(12)}, "bad_values"),
        ({**good, "extra": [1.0]}, "bad_values"),
        ({**good, "joint_vel": np.zeros(11)}, "bad_values"),
    ]
    for values, reason in cases:
        with pytest.raises(SchemaError) as err:
            encode(COMMAND, 0, 0.0, values)
        assert err.value.reason == reason
    for tick, sim_time in [(-1, 0.0), (2**64, 0.0), (0, float("nan")), (0, -1.0)]:
        with pytest.raises(SchemaError) as err:
            encode(COMMAND, tick, sim_time, good)
        assert err.value.reason == "bad_header"


def test_header_layout_is_fixed():
    """Other languages (the serial link, a C++ node) rely on this exact layout."""
    payload = encode(schema.STATUS, 0x0102030405060708, 0.5, [1.0, 2.0, 3.0, 0.0, 0.0])
    assert HEADER.size == 24
    assert payload[:8] == MAGIC + struct.pack("<HHH", SCHEMA_VERSION, schema.STATUS.type_id, 0)
    assert payload[8:16] == struct.pack("<Q", 0x0102030405060708)
    assert payload[16:24] == struct.pack("<d", 0.5)
    assert payload[24:] == np.array([1.0, 2.0, 3.0, 0.0, 0.0], "<f8").tobytes()


def test_spec_definitions_are_validated():
    with pytest.raises(ValueError):
        Field("bad name", 1)
    with pytest.raises(ValueError):
        Field("x", 0)
    with pytest.raises(ValueError):
        Field("x", 2, ("a",))
    with pytest.raises(ValueError):
        MessageSpec(99, "robot/*", (Field("x", 1),), True)
    with pytest.raises(ValueError):
        MessageSpec(99, "a/b", (Field("x", 1), Field("x", 2)), True)
    with pytest.raises(ValueError):
        MessageSpec(99, "a/b", (Field("x", 1),), True, rows=0)
    with pytest.raises(ValueError):  # codes are checked per message, not per row
        schema._index((MessageSpec(99, "a/b", (Field("x", 1, codes=2),), True, rows=2),))
