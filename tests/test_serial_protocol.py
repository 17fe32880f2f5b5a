"""The serial protocol in memory: byte layout, conversions, the stream parser under fuzzing.

Fuzzing uses numpy generators with fixed seeds (no hypothesis), so every failure reproduces.
"""

from __future__ import annotations

import struct
import zlib

import numpy as np
import pytest

from robot_io import serial_protocol as sp
from robot_io.serial_protocol import (
    HEADER_SIZE,
    SYNC,
    Frame,
    MsgType,
    SeqTracker,
    StreamParser,
    encode_frame,
    pack,
    unpack,
)

RNG_SEEDS = (0, 1, 2, 3)


def _cmd(seq: int, rng: np.random.Generator | None = None) -> bytes:
    rng = rng or np.random.default_rng(seq)
    payload = pack(MsgType.JOINT_CMD, pos=rng.uniform(-1, 1, 12), vel=rng.uniform(-1, 1, 12))
    return encode_frame(MsgType.JOINT_CMD, seq, payload)


def _errors(counters: dict[str, int]) -> dict[str, int]:
    return {k: v for k, v in counters.items() if k != "frames" and v}


# ----------------------------------------------------------------------------- layout


def test_frame_layout_is_the_documented_one():
    payload = pack(MsgType.JOINT_CMD, pos=np.arange(12), vel=-np.arange(12))
    frame = encode_frame(MsgType.JOINT_CMD, 0x1234, payload)
    assert frame[:2] == b"\xa5\x5a"
    assert struct.unpack_from("<HBH", frame, 2) == (96, 0x03, 0x1234)
    assert frame[HEADER_SIZE:-4] == payload
    assert struct.unpack("<I", frame[-4:])[0] == zlib.crc32(frame[2:-4])
    # float32 little-endian: positions then velocities
    assert np.array_equal(np.frombuffer(payload[:48], "<f4"), np.arange(12))
    assert np.array_equal(np.frombuffer(payload[48:], "<f4"), -np.arange(12))
    sizes = {t: sp.frame_size(t) for t in (MsgType.JOINT_CMD, MsgType.TELEMETRY)}
    assert sizes == {MsgType.JOINT_CMD: 107, MsgType.TELEMETRY: 143}


@pytest.mark.parametrize("mtype", list(MsgType))
def test_every_type_round_trips(mtype):
    payload = np.random.default_rng(int(mtype)).bytes(sp.PAYLOAD_SIZES[mtype])
    frame = encode_frame(mtype, 65535, payload)
    (out,) = StreamParser().feed(frame)
    assert out == Frame(int(mtype), 65535, payload)
    assert out.fields().dtype == sp.PAYLOADS[mtype]


def test_pack_and_encode_reject_what_does_not_fit():
    with pytest.raises(sp.ProtocolError, match="no field"):
        pack(MsgType.JOINT_CMD, posture=np.zeros(12))
    with pytest.raises(ValueError):
        pack(MsgType.JOINT_CMD, pos=np.zeros(11))
    with pytest.raises(sp.ProtocolError):
        encode_frame(MsgType.JOINT_CMD, 0, b"\x00" * 95)
    with pytest.raises(sp.ProtocolError):
        unpack(MsgType.TELEMETRY, b"\x00" * 10)


def test_encoder_counts_are_exact_and_floats_round_to_float32():
    lsb = 2.4544e-6
    rng = np.random.default_rng(0)
    enc = np.round(rng.uniform(-2.5, 2.5, 1000) / lsb) * lsb  # what the plant's encoder gives
    assert np.array_equal(sp.encoder_angles(sp.encoder_counts(enc, lsb), lsb), enc)
    bad = sp.encoder_angles(sp.encoder_counts(np.array([np.nan, 1e9, 0.0]), lsb), lsb)
    assert np.isnan(bad[:2]).all() and bad[2] == 0.0
    gyro = rng.normal(0, 1, 3)
    rec = unpack(MsgType.TELEMETRY, pack(MsgType.TELEMETRY, gyro=gyro))
    assert np.array_equal(rec["gyro"].astype(np.float64), gyro.astype(np.float32))


def test_rng_state_travels_exactly():
    gen = np.random.default_rng(42)
    gen.normal(size=7)
    rec = unpack(MsgType.RESET, pack(MsgType.RESET, **sp.rng_fields(gen)))
    copy = sp.rng_from_fields(rec)
    assert np.array_equal(copy.normal(size=50), gen.normal(size=50))
    other = np.random.Generator(np.random.MT19937(3))  # not PCG64: still seeded from the caller
    a = sp.rng_from_fields(unpack(MsgType.RESET, pack(MsgType.RESET, **sp.rng_fields(other))))
    other2 = np.random.Generator(np.random.MT19937(3))
    b = sp.rng_from_fields(unpack(MsgType.RESET, pack(MsgType.RESET, **sp.rng_fields(other2))))
    assert np.array_equal(a.normal(size=5), b.normal(size=5))


def test_stance_mask():
    assert sp.stance_mask(None) == 0 and sp.stance_from_mask(0) is None
    assert sp.stance_from_mask(sp.stance_mask(("R", "L"))) == ("L", "R")
    assert sp.stance_from_mask(sp.stance_mask(("R",))) == ("R",)
    with pytest.raises(ValueError):
        sp.stance_mask(("X",))


# ----------------------------------------------------------------------------- parser


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_any_chunking_gives_the_same_frames(seed):
    rng = np.random.default_rng(seed)
    frames = [_cmd(s, rng) for s in range(50)]
    stream = b"".join(frames)
    parser = StreamParser()
    out = []
    pos = 0
    while pos < len(stream):
        n = int(rng.integers(1, 40))
        out += parser.feed(stream[pos : pos + n])
        pos += n
    assert [o.seq for o in out] == list(range(50))
    assert [encode_frame(MsgType(o.type), o.seq, o.payload) for o in out] == frames
    assert _errors(parser.counters) == {} and parser.pending == 0


def test_each_error_kind_is_counted_and_dropped():
    good = _cmd(1)
    cases = {
        "bad_crc": good[:-1] + bytes([good[-1] ^ 0xFF]),
        "unknown_type": good[:4] + b"\x77" + good[5:],
        "bad_length": good[:2] + struct.pack("<H", 95) + good[4:],
    }
    flipped = bytearray(good)
    flipped[HEADER_SIZE + 10] ^= 0x04  # one bit in the payload
    cases["bad_crc_flip"] = bytes(flipped)
    for kind, bad in cases.items():
        parser = StreamParser()
        out = parser.feed(bad + good)
        assert [o.seq for o in out] == [1], kind
        key = kind.removesuffix("_flip")
        assert parser.counters[key] == 1, (kind, parser.counters)
    parser = StreamParser()
    assert [o.seq for o in parser.feed(good[:60] + _cmd(2))] == [2]
    assert parser.counters["truncated"] == 1
    parser = StreamParser()
    junk = bytes(range(256)) * 4  # contains 0xA5 0x5A nowhere... and every byte value
    assert parser.feed(junk) == [] and parser.counters["junk_bytes"] == len(junk)


def test_sync_split_across_chunks_and_a_false_sync_do_not_lose_frames():
    good = _cmd(3)
    parser = StreamParser()
    assert parser.feed(b"\x00\xa5") == []
    assert [o.seq for o in parser.feed(b"\x5a" + good[2:])] == [3]
    # A plausible false header in noise claims a long frame; the real one behind it still comes.
    false = SYNC + struct.pack("<HBH", 132, int(MsgType.TELEMETRY), 9)
    parser = StreamParser()
    assert [o.seq for o in parser.feed(false + b"\x01" * 5 + good)] == [3]
    assert parser.counters["truncated"] == 1
    parser.feed(good[:20])
    parser.flush()
    assert parser.counters["truncated"] == 2 and parser.pending == 0


def _corrupt(rng: np.random.Generator, frame: bytes) -> tuple[str, bytes]:
    """One corrupted variant of a valid frame (never CRC-valid)."""
    kind = ("noise", "truncate", "flip", "crc", "length", "type")[int(rng.integers(6))]
    b = bytearray(frame)
    if kind == "noise":
        return kind, rng.bytes(int(rng.integers(1, 300)))
    if kind == "truncate":
        return kind, bytes(b[: int(rng.integers(1, len(b)))])
    if kind == "flip":
        for i in rng.choice(len(b) * 8, size=int(rng.integers(1, 9)), replace=False):
            b[i // 8] ^= 1 << (i % 8)
        if b == bytearray(frame):
            b[-1] ^= 1
        return kind, bytes(b)
    if kind == "crc":
        b[-1 - int(rng.integers(4))] ^= int(rng.integers(1, 256))
        return kind, bytes(b)
    if kind == "length":
        struct.pack_into("<H", b, 2, (len(frame) - sp.OVERHEAD + int(rng.integers(1, 50))) % 65536)
        return kind, bytes(b)
    known = set(sp.PAYLOAD_SIZES)
    b[4] = int(rng.choice([t for t in range(256) if t not in known]))
    return kind, bytes(b)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_fuzzed_stream_delivers_only_genuine_frames(seed):
    rng = np.random.default_rng(seed)
    stream, originals, kinds = bytearray(), [], []
    for seq in range(600):
        frame = _cmd(seq, rng)
        originals.append(frame)
        if rng.random() < 0.5:
            kinds.append("intact")
            stream += frame
        else:
            kind, bad = _corrupt(rng, frame)
            kinds.append(kind)
            stream += bad
    parser = StreamParser()
    out, pos = [], 0
    while pos < len(stream):
        n = int(rng.integers(1, 400))
        out += parser.feed(bytes(stream[pos : pos + n]))
        pos += n
    parser.flush()
    # Nothing corrupted gets through: every delivered frame is a genuine one, in order.
    for o in out:
        assert encode_frame(MsgType(o.type), o.seq, o.payload) == originals[o.seq]
    seqs = [o.seq for o in out]
    assert seqs == sorted(set(seqs))
    # Intact frames are all delivered, except one right behind a frame truncated by exactly the
    # bytes it starts with (A5...): that truncated frame is then rebuilt whole, and delivered.
    lost = [i for i, k in enumerate(kinds) if k == "intact" and i not in set(seqs)]
    for i in lost:
        assert kinds[i - 1] == "truncate" and i - 1 in seqs
    assert len(lost) <= 2
    c = parser.counters
    assert c["frames"] == len(out)
    assert c["bad_crc"] > 0 and c["truncated"] > 0 and c["junk_bytes"] > 0
    assert c["bad_length"] > 0 and c["unknown_type"] > 0
    assert {"noise", "truncate", "flip", "crc", "length", "type"} <= set(kinds)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_pure_noise_never_yields_a_frame(seed):
    rng = np.random.default_rng(100 + seed)
    noise = rng.bytes(200_000)
    parser = StreamParser()
    assert parser.feed(noise) == []
    # Noise rich in sync bytes and plausible headers, too.
    sync_rich = bytearray(rng.bytes(50_000))
    for pos in rng.integers(0, len(sync_rich) - 8, 3000):
        sync_rich[pos : pos + 5] = SYNC + struct.pack("<HB", 96, int(MsgType.JOINT_CMD))
    assert parser.feed(bytes(sync_rich)) == []
    assert parser.counters["frames"] == 0


# ----------------------------------------------------------------------------- sequence


def test_sequence_tracker_drops_repeats_and_stale_and_counts_gaps():
    c = sp.new_counters()
    t = SeqTracker(c)
    accepted = [s for s in (10, 11, 11, 9, 12, 15, 14, 16) if t.accept(s)]
    assert accepted == [10, 11, 12, 15, 16]
    assert (c["duplicate_seq"], c["out_of_order"], c["seq_gap"]) == (1, 2, 2)
    t.restart(65534)
    assert [s for s in (65535, 0, 1, 65535, 0) if t.accept(s)] == [65535, 0, 1]
    assert c["out_of_order"] == 4 and c["duplicate_seq"] == 1
    t.restart(5)
    assert t.accept(6)  # a new session restarts the count


def test_fuzzed_sequences_only_move_forward():
    rng = np.random.default_rng(7)
    c = sp.new_counters()
    t = SeqTracker(c)
    last = None
    for _ in range(5000):
        seq = (
            int(rng.integers(0, 65536))
            if rng.random() < 0.1
            else (last or 0) + int(rng.integers(-3, 4))
        )
        seq %= 65536
        if t.accept(seq):
            assert last is None or 0 < (seq - last) % 65536 < 32768
            last = seq
    assert c["duplicate_seq"] > 0 and c["out_of_order"] > 0 and c["seq_gap"] > 0
