"""The wire protocol: round trips, every malformed-frame family, the stream reader, the sequence
filter, and a hypothesis fuzz of decode and FrameReader (over 10^4 examples in all)."""

import math
import random
import struct
import zlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drake_baxter.errors import DrakeBaxterError
from drake_baxter.network.protocol import (
    COMMAND,
    FEEDBACK,
    HEADER,
    MAGIC,
    MAX_PAYLOAD_BYTES,
    MAX_V1_FRAME_BYTES,
    REASONS,
    VERSION,
    ArmCommand,
    ArmFeedback,
    CommandMessage,
    FeedbackMessage,
    FrameReader,
    ProtocolError,
    SequenceFilter,
    decode,
    encode,
    frame_length,
)

Q = np.array([0.1, -0.2, 0.3, 1.2, -0.5, 0.6, -3.0])


def command(sequence=1, stamp=0.01, session=7, sides=("right",), gripper=None):
    return CommandMessage(
        sequence=sequence,
        stamp=stamp,
        session=session,
        arms={side: ArmCommand(Q + i, gripper) for i, side in enumerate(sides)},
    )


def feedback(sequence=1, stamp=0.01, session=7, sides=("right",)):
    return FeedbackMessage(
        sequence=sequence,
        stamp=stamp,
        session=session,
        arms={side: ArmFeedback(Q - i, [0.5, -1.5, 2.0], -0.004 + i, i == 0) for i, side in enumerate(sides)},
    )


def raw_frame(
    kind=COMMAND,
    flags=0x1,
    values=None,
    *,
    sequence=1,
    stamp=0.0,
    session=0,
    version=VERSION,
    magic=MAGIC,
    length=None,
    crc=None,
):
    """A frame built field by field, with a correct CRC unless one is given: lets a test break one
    field at a time."""
    if values is None:
        values = [0.0] * (8 if kind == COMMAND else 12)
    payload = struct.pack(f"<{len(values)}d", *values)
    header = HEADER.pack(
        magic, version, kind, flags, len(payload) if length is None else length, session, sequence, stamp
    )
    body = header + payload
    return body + struct.pack("<I", zlib.crc32(body) if crc is None else crc)


def reason_of(frame):
    with pytest.raises(ProtocolError) as info:
        decode(frame)
    assert info.value.reason in REASONS
    assert isinstance(info.value, DrakeBaxterError)
    return info.value.reason


# -- round trips ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "message",
    [
        command(),
        command(sides=("left",), gripper=1.0),
        command(sides=("right", "left"), gripper=0.25),
        feedback(),
        feedback(sides=("left",)),
        feedback(sides=("right", "left")),
        command(sequence=2**64 - 1, stamp=1e9, session=2**32 - 1),
    ],
    ids=lambda m: f"{type(m).__name__}-{'-'.join(m.arms)}",
)
def test_round_trip_is_exact(message):
    frame = encode(message)
    assert len(frame) == frame_length(frame[: HEADER.size]) <= MAX_V1_FRAME_BYTES
    back = decode(frame)
    assert back == message
    assert type(back) is type(message)
    assert encode(back) == frame


def test_layout_is_little_endian_and_documented():
    frame = encode(command(sequence=0x0102030405060708, stamp=0.5, session=0xAABBCCDD, gripper=1.0))
    assert frame[:4] == b"DBXT" and frame[4] == 1 and frame[5] == COMMAND
    assert frame[6:8] == bytes([0x05, 0x00])  # right arm + right gripper
    assert frame[8:12] == (64).to_bytes(4, "little")
    assert frame[12:16] == (0xAABBCCDD).to_bytes(4, "little")
    assert frame[16:24] == bytes([8, 7, 6, 5, 4, 3, 2, 1])
    assert struct.unpack("<d", frame[24:32]) == (0.5,)
    assert struct.unpack("<7d", frame[32:88]) == tuple(Q)
    assert len(frame) == 32 + 64 + 4
    assert struct.unpack("<I", frame[-4:]) == (zlib.crc32(frame[:-4]),)
    assert len(encode(feedback(sides=("right", "left")))) == MAX_V1_FRAME_BYTES == 228


def test_wire_order_is_right_then_left_whatever_the_dict_order():
    message = CommandMessage(sequence=1, stamp=0.0, arms={"left": ArmCommand(Q), "right": ArmCommand(-Q)})
    assert list(message.arms) == ["right", "left"]
    payload = encode(message)[32:-4]
    assert struct.unpack("<7d", payload[:56]) == tuple(-Q)


def test_gripper_absent_is_not_zero():
    assert decode(encode(command(gripper=None))).arms["right"].gripper is None
    assert decode(encode(command(gripper=0.0))).arms["right"].gripper == 0.0


def test_contact_and_feedback_fields():
    back = decode(encode(feedback(sides=("right", "left"))))
    assert back.arms["right"].contact is True and back.arms["left"].contact is False
    assert back.arms["right"].distance == -0.004
    np.testing.assert_array_equal(back.arms["left"].force_W, [0.5, -1.5, 2.0])


# -- encode refuses what the wire cannot carry -----------------------------------------------


@pytest.mark.parametrize(
    "make, reason",
    [
        (lambda: ArmCommand(Q.tolist()[:6]), "wrong_length"),
        (lambda: ArmCommand(np.r_[Q[:6], np.nan]), "non_finite"),
        (lambda: ArmCommand(np.r_[Q[:6], np.inf]), "non_finite"),
        (lambda: ArmCommand(np.r_[Q[:6], 7.0]), "out_of_range"),
        (lambda: ArmCommand(Q, 1.5), "out_of_range"),
        (lambda: ArmCommand(Q, math.nan), "non_finite"),
        (lambda: ArmFeedback(Q, [0, 0, np.nan], 0.1, 0), "non_finite"),
        (lambda: ArmFeedback(Q, [0, 0, 0], math.inf, 0), "non_finite"),
        (lambda: ArmFeedback(Q, [0, 0, 0], 0.1, 0.5), "out_of_range"),
        (lambda: CommandMessage(sequence=-1, stamp=0.0, arms={"right": ArmCommand(Q)}), "out_of_range"),
        (lambda: CommandMessage(sequence=2**64, stamp=0.0, arms={"right": ArmCommand(Q)}), "out_of_range"),
        (lambda: CommandMessage(sequence=1, stamp=-1.0, arms={"right": ArmCommand(Q)}), "out_of_range"),
        (lambda: CommandMessage(sequence=1, stamp=math.nan, arms={"right": ArmCommand(Q)}), "non_finite"),
        (lambda: CommandMessage(sequence=1, stamp=0.0, arms={}), "bad_flags"),
        (lambda: CommandMessage(sequence=1, stamp=0.0, arms={"middle": ArmCommand(Q)}), "bad_flags"),
        (lambda: CommandMessage(sequence=1, stamp=0.0, arms={"right": ArmFeedback(Q, [0, 0, 0], 0, 0)}), "bad_type"),
        (lambda: encode("not a message"), "bad_type"),
    ],
)
def test_invalid_messages_are_refused_with_a_reason(make, reason):
    with pytest.raises(ProtocolError) as info:
        make()
    assert info.value.reason == reason


# -- every malformed-frame family ------------------------------------------------------------


def test_truncated_frames():
    frame = encode(command())
    for cut in range(len(frame)):
        assert reason_of(frame[:cut]) == "truncated", cut


def test_bytes_past_the_crc_are_a_wrong_length():
    assert reason_of(encode(command()) + b"\0") == "wrong_length"


def test_declared_length_disagreeing_with_the_flags():
    frame = raw_frame(COMMAND, 0x1, [0.0] * 8, length=72)  # one float too many declared
    assert reason_of(frame) == "wrong_length"
    assert reason_of(raw_frame(COMMAND, 0x3, [0.0] * 8)) == "wrong_length"  # two arms, one entry
    assert reason_of(raw_frame(FEEDBACK, 0x1, [0.0] * 8)) == "wrong_length"


def test_absurd_lengths():
    for length in (MAX_PAYLOAD_BYTES + 1, 2**31, 2**32 - 1):
        assert reason_of(raw_frame(length=length)) == "absurd_length"


def test_wrong_version_magic_type_flags():
    assert reason_of(raw_frame(version=0)) == "bad_version"
    assert reason_of(raw_frame(version=2)) == "bad_version"
    assert reason_of(raw_frame(magic=b"DBXU")) == "bad_magic"
    assert reason_of(raw_frame(kind=0)) == "bad_type"
    # 3 to 6: the console's views, head pan, IR range, safety state (test_link_console.py)
    assert reason_of(raw_frame(kind=7)) == "bad_type"
    assert reason_of(raw_frame(flags=0x0, values=[])) == "bad_flags"  # no arm
    assert reason_of(raw_frame(flags=0x11)) == "bad_flags"  # unknown bit
    assert reason_of(raw_frame(flags=0x9)) == "bad_flags"  # left gripper, right arm
    assert reason_of(raw_frame(FEEDBACK, flags=0x5)) == "bad_flags"  # gripper on feedback


def test_crc_mismatch_on_any_flipped_bit():
    frame = bytearray(encode(feedback(sides=("right", "left"))))
    for index in range(len(frame)):
        for bit in (0, 7):
            broken = bytearray(frame)
            broken[index] ^= 1 << bit
            with pytest.raises(ProtocolError):
                decode(bytes(broken))
    # A flip in the payload or the CRC itself can only be caught by the CRC.
    broken = bytearray(frame)
    broken[40] ^= 1
    assert reason_of(bytes(broken)) == "bad_crc"
    assert reason_of(raw_frame(crc=0)) == "bad_crc"


@pytest.mark.parametrize("index", [0, 6, 7])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_values_with_a_valid_crc(index, bad):
    values = [0.0] * 8
    values[index] = bad
    assert reason_of(raw_frame(COMMAND, 0x5, values)) == "non_finite"
    values = [0.0] * 12
    values[min(index + 4, 11)] = bad
    assert reason_of(raw_frame(FEEDBACK, 0x1, values)) == "non_finite"
    assert reason_of(raw_frame(stamp=bad)) == "non_finite"


def test_out_of_range_values_with_a_valid_crc():
    assert reason_of(raw_frame(values=[7.0] + [0.0] * 7)) == "out_of_range"  # joint past a turn
    assert reason_of(raw_frame(flags=0x5, values=[0.0] * 7 + [1.01])) == "out_of_range"  # gripper
    assert reason_of(raw_frame(flags=0x1, values=[0.0] * 7 + [1.0])) == "out_of_range"  # gripper w/o flag
    assert reason_of(raw_frame(FEEDBACK, values=[0.0] * 11 + [0.5])) == "out_of_range"  # contact
    assert reason_of(raw_frame(stamp=-0.001)) == "out_of_range"


# -- the sequence filter ---------------------------------------------------------------------


def test_newest_wins_and_duplicates_and_older_frames_are_counted():
    seq = SequenceFilter()
    assert seq.check(command(sequence=5)) is None
    assert seq.check(command(sequence=5)) == "duplicate"
    assert seq.check(command(sequence=4)) == "out_of_order"
    assert seq.check(command(sequence=9)) is None
    assert seq.check(command(sequence=6)) == "out_of_order"
    # Streams are independent: another arm, another type, both arms together.
    assert seq.check(command(sequence=1, sides=("left",))) is None
    assert seq.check(feedback(sequence=1)) is None
    assert seq.check(command(sequence=1, sides=("right", "left"))) is None
    assert seq.rejects == {"duplicate": 1, "out_of_order": 2}
    assert seq.newest(command()) == (7, 9)


def test_a_new_session_restarts_the_count_and_the_old_one_is_stale():
    seq = SequenceFilter()
    assert seq.check(command(sequence=100, session=1)) is None
    assert seq.check(command(sequence=0, session=2)) is None  # the sender restarted
    assert seq.check(command(sequence=101, session=1)) == "stale_session"
    assert seq.check(command(sequence=1, session=2)) is None
    assert seq.rejects == {"stale_session": 1}


# -- the stream reader -----------------------------------------------------------------------


def test_reader_reassembles_byte_by_byte():
    messages = [command(sequence=n) for n in range(3)] + [feedback(sequence=3, sides=("right", "left"))]
    stream = b"".join(encode(m) for m in messages)
    reader, out = FrameReader(), []
    for byte in stream:
        out.extend(reader.feed(bytes([byte])))
        assert reader.buffered <= MAX_V1_FRAME_BYTES
    assert out == messages
    assert not reader.rejects and reader.garbage_bytes == 0


def test_reader_resynchronises_after_garbage_and_counts_by_reason():
    good = [command(sequence=n) for n in range(4)]
    nan_frame = raw_frame(values=[math.nan] + [0.0] * 7)
    stream = (
        b"\xff" * 10
        + encode(good[0])
        + b"DBXT"
        + b"\0" * 40
        + encode(good[1])
        + raw_frame(version=9)
        + encode(good[2])
        + raw_frame(length=2**31)
        + nan_frame
        + encode(good[3])[:-1]
        + b"x"
        + encode(good[3])
        + b"DB"
    )
    reader = FrameReader()
    assert reader.feed(stream) == good
    assert reader.rejects["bad_magic"] >= 1
    for reason in ("bad_version", "absurd_length", "non_finite", "bad_crc"):
        assert reader.rejects[reason] >= 1, reason
    assert reader.buffered == 2  # a possible magic kept for the next read
    assert reader.reset() == 2 and reader.rejects["truncated"] == 1


def test_reader_never_waits_on_a_garbage_length():
    # A header with an absurd length must not make the reader hold back the good frame after it.
    reader = FrameReader()
    assert reader.feed(raw_frame(length=MAX_PAYLOAD_BYTES + 10)[:32] + encode(command())) == [command()]


def test_a_plausible_fake_header_cannot_hold_a_real_frame_back():
    fake = HEADER.pack(MAGIC, 1, FEEDBACK, 0x3, 192, 0, 0, 0.0)  # claims 228 bytes
    reader = FrameReader()
    assert reader.feed(fake + encode(command())) == [command()]
    assert reader.rejects == {"truncated": 1} and reader.buffered == 0


# -- fuzzing -------------------------------------------------------------------------------


def fuzz(examples):
    return settings(
        max_examples=examples, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large]
    )


# 700 + 5300 + 3000 + 1500 = 10500 examples in all.
finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
angles = st.lists(st.floats(-6.28, 6.28, allow_nan=False), min_size=7, max_size=7)
sides = st.sampled_from([("right",), ("left",), ("right", "left")])


@st.composite
def messages(draw):
    chosen = draw(sides)
    header = dict(
        sequence=draw(st.integers(0, 2**64 - 1)),
        stamp=draw(st.floats(0, 1e12)),
        session=draw(st.integers(0, 2**32 - 1)),
    )
    if draw(st.booleans()):
        return CommandMessage(
            **header, arms={side: ArmCommand(draw(angles), draw(st.none() | st.floats(0, 1))) for side in chosen}
        )
    return FeedbackMessage(
        **header,
        arms={
            side: ArmFeedback(
                draw(angles), draw(st.lists(finite, min_size=3, max_size=3)), draw(finite), draw(st.booleans())
            )
            for side in chosen
        },
    )


def seeded_message(seed):
    """A valid message drawn from ``seed``: far cheaper for hypothesis to generate than
    ``messages()``, for the tests where the frames' content is not what is being explored."""
    rng = random.Random(seed)
    chosen = [("right",), ("left",), ("right", "left")][seed % 3]
    header = dict(sequence=rng.getrandbits(64), stamp=rng.uniform(0, 1e4), session=rng.getrandbits(32))

    def q():
        return [rng.uniform(-3, 3) for _ in range(7)]

    if seed & 4:
        return CommandMessage(
            **header, arms={side: ArmCommand(q(), rng.random() if seed & 8 else None) for side in chosen}
        )
    return FeedbackMessage(
        **header,
        arms={
            side: ArmFeedback(q(), [rng.gauss(0, 1) for _ in range(3)], rng.gauss(0, 1), bool(seed & 8))
            for side in chosen
        },
    )


cheap_messages = st.builds(seeded_message, st.integers(0, 2**32 - 1))


@fuzz(700)
@given(messages())
def test_fuzz_round_trip(message):
    assert decode(encode(message)) == message


@fuzz(5300)
@given(st.binary(max_size=300) | st.builds(lambda tail: MAGIC + tail, st.binary(max_size=300)))
def test_fuzz_decode_arbitrary_bytes(data):
    try:
        message = decode(data)
    except ProtocolError as error:
        assert error.reason in REASONS
    else:
        assert encode(message) == data  # anything accepted is exactly a valid frame


@fuzz(3000)
@given(st.integers(0, 2**32 - 1), st.binary(min_size=3, max_size=12))
def test_fuzz_decode_mutated_frames(seed, edits):
    # Each 3 bytes of ``edits`` is one edit of a valid frame: (position, value, flip/insert/delete).
    # Bytes rather than tuples keep hypothesis's own cost per example low.
    frame = bytearray(encode(seeded_message(seed)))
    for position, value, op in zip(edits[0::3], edits[1::3], edits[2::3]):
        position %= len(frame) + 1
        if op % 3 == 0 and position < len(frame):
            frame[position] ^= value or 1
        elif op % 3 == 1:
            frame.insert(position, value)
        elif position < len(frame):
            del frame[position]
    try:
        back = decode(bytes(frame))
    except ProtocolError as error:
        assert error.reason in REASONS
    else:
        assert encode(back) == bytes(frame)


# Garbage pieces that look like frame starts: the magic alone, with version 1, and whole plausible
# headers (command, right arm, 64-byte payload; feedback, both arms) that make the reader wait for a
# frame that is not there.
_FAKE_FEEDBACK = HEADER.pack(MAGIC, 1, FEEDBACK, 3, 192, 0, 0, 0.0)
FAKE_STARTS = [
    MAGIC,
    MAGIC + b"\x01",
    HEADER.pack(MAGIC, 1, COMMAND, 1, 64, 0, 0, 0.0),
    _FAKE_FEEDBACK[:20],
    _FAKE_FEEDBACK,
]
garbage_bytes = st.lists(st.binary(max_size=24) | st.sampled_from(FAKE_STARTS), max_size=8).map(b"".join)


@fuzz(1500)
@given(st.lists(st.integers(0, 2**32 - 1), max_size=5), garbage_bytes, st.binary(max_size=12))
def test_fuzz_reader_recovers_every_frame_from_garbage_in_any_chunking(seeds, garbage, layout):
    # Garbage (which may itself hold the magic or fake headers) cut into the gaps before, between and
    # after valid frames, the stream read in chunks of sizes taken from ``layout``: the reader must
    # return exactly the valid frames, in order.
    expected = [seeded_message(seed) for seed in seeds]
    cuts = sorted(min(b, len(garbage)) for b in (list(layout) + [0] * len(expected))[: len(expected)])
    cuts.append(len(garbage))
    gaps = [garbage[a:b] for a, b in zip([0] + cuts[:-1], cuts)]
    stream = b"".join(gap + encode(message) for gap, message in zip(gaps, expected)) + gaps[len(expected)]
    chunk_sizes = [1 + b for b in layout] or [len(stream) or 1]
    reader, out, offset, turn = FrameReader(), [], 0, 0
    while offset < len(stream):
        size = chunk_sizes[turn % len(chunk_sizes)]
        out.extend(reader.feed(stream[offset : offset + size]))
        offset, turn = offset + size, turn + 1
        assert reader.buffered <= MAX_V1_FRAME_BYTES
    # A valid frame hidden in the garbage would rightly come out too; random bytes cannot forge
    # one (CRC32), so the output is exactly the frames sent.
    assert out == expected
