"""The session layer (network/session.py) and the key file (network/keys.py): the handshake between
two sides, the MAC of every frame against Python's own hmac, the replay window against a set model,
key files refused as ssh refuses them."""

import hashlib
import hmac
import os
import stat
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from drake_baxter.errors import ConfigurationError
from drake_baxter.network.keys import KEY_FILE_ENV, key_from_arguments, load_key
from drake_baxter.network.protocol import (
    ArmCommand,
    CommandMessage,
    ProtocolError,
    encode,
)
from drake_baxter.network.session import (
    ACCEPT,
    SEAL_BYTES,
    ClientHandshake,
    HandshakeError,
    Opener,
    ReplayWindow,
    SealedReader,
    Sealer,
    ServerHandshake,
    SessionConfig,
    handshake_size,
    record,
)

FINGERPRINT = hashlib.sha256(b"scenario").digest()
KEY = b"k" * 40


def command(sequence, q=0.1):
    return CommandMessage(
        sequence=sequence, stamp=sequence * 1e-3, session=1, arms={"right": ArmCommand(np.full(7, q))}
    )


def shake(client_config, server_config):
    """Runs a whole handshake; returns (client, server) handshakes, done."""
    client, server = ClientHandshake(client_config), ServerHandshake(server_config)
    proof = client.receive(server.receive(client.hello))
    assert client.receive(server.receive(proof)) == b""
    return client, server


def test_a_handshake_with_one_key_gives_both_sides_the_same_direction_keys():
    """Both sides done; what the operator seals the robot opens, and the other way round."""
    config = SessionConfig(KEY, FINGERPRINT, "default")
    client, server = shake(config, config)
    assert client.done and server.done
    assert server.opener.open(client.sealer.seal(encode(command(3)))) == command(3)
    assert client.opener.open(server.sealer.seal(encode(command(4)))) == command(4)
    # Each direction has its own key: a frame sent back to its sender does not open.
    with pytest.raises(ProtocolError, match="bad_mac"):
        client.opener.open(client.sealer.seal(encode(command(5))))


def test_each_session_has_its_own_keys():
    """Two sessions with the same key: a frame of one does not open in the other (fresh nonces)."""
    config = SessionConfig(KEY, FINGERPRINT, "default")
    first, _ = shake(config, config)
    _, second = shake(config, config)
    with pytest.raises(ProtocolError, match="bad_mac"):
        second.opener.open(first.sealer.seal(encode(command(1))))


def test_a_wrong_key_fails_the_robots_proof_at_the_operator_and_the_operators_at_the_robot():
    """The operator refuses a robot that cannot prove the key; the robot an operator that cannot."""
    client = ClientHandshake(SessionConfig(b"a" * 32, FINGERPRINT))
    server = ServerHandshake(SessionConfig(b"b" * 32, FINGERPRINT))
    with pytest.raises(HandshakeError, match="bad_key") as info:
        client.receive(server.receive(client.hello))
    assert info.value.reply.startswith(b"DBXH")  # the REFUSE the operator sends back
    # An operator that skips the check and sends a proof of its own key is refused by the robot.
    liar, server = (
        ClientHandshake(SessionConfig(b"a" * 32, FINGERPRINT)),
        ServerHandshake(SessionConfig(b"b" * 32, FINGERPRINT)),
    )
    challenge = server.receive(liar.hello)
    forged = record(
        3,
        hmac.new(
            b"a" * 32,
            b"operator" + liar.hello[8 + 32 : 8 + 48] + challenge[8 + 32 : 8 + 48] + FINGERPRINT,
            hashlib.sha256,
        ).digest(),
    )
    with pytest.raises(HandshakeError, match="bad_key"):
        server.receive(forged)


def test_another_scenario_is_refused_by_name_on_both_sides():
    """A fingerprint mismatch names both scenarios, whoever notices it."""
    other = hashlib.sha256(b"other").digest()
    client = ClientHandshake(SessionConfig(KEY, other, "cabinet"))
    with pytest.raises(HandshakeError, match="wrong_scenario.*'cabinet'.*'default'"):
        ServerHandshake(SessionConfig(KEY, FINGERPRINT, "default")).receive(client.hello)


def test_a_replayed_session_fails_at_the_proof():
    """A captured HELLO and PROOF replayed to the robot: its new nonce makes the old proof wrong."""
    config = SessionConfig(KEY, FINGERPRINT, "default")
    client, server = ClientHandshake(config), ServerHandshake(config)
    proof = client.receive(server.receive(client.hello))
    replay = ServerHandshake(config)
    replay.receive(client.hello)
    with pytest.raises(HandshakeError, match="bad_key"):
        replay.receive(proof)


def test_records_of_another_version_or_kind_are_refused():
    """A record of link version 1, or of the wrong kind, is refused with its reason."""
    config = SessionConfig(KEY, FINGERPRINT)
    hello = bytearray(ClientHandshake(config).hello)
    hello[4] = 1
    with pytest.raises(HandshakeError, match="bad_version"):
        ServerHandshake(config).receive(bytes(hello))
    with pytest.raises(HandshakeError, match="garbage"):
        ServerHandshake(config).receive(record(ACCEPT, b""))
    assert handshake_size(ACCEPT) == len(record(ACCEPT, b""))


#: Sealers hold the 32-byte direction keys a handshake derives (HMAC pads shorter keys with zeros,
#: so b"" and b"\0" would be one key; the pre-shared key is text, never padded so).
keys = st.binary(min_size=32, max_size=32)
sequences = st.integers(0, 2**64 - 1)
angles = st.lists(st.floats(-6.28, 6.28, allow_nan=False), min_size=7, max_size=7)


@settings(max_examples=400, deadline=None)
@given(key=keys, sequence=sequences, q=angles)
def test_the_tag_is_hmac_sha256_of_counter_and_frame_and_the_frame_opens(key, sequence, q):
    """The seal is frame | counter | HMAC-SHA256(key, counter | frame)[:16], and it opens to the message."""
    message = CommandMessage(sequence=sequence, stamp=0.0, arms={"left": ArmCommand(q)})
    frame = encode(message)
    sealer = Sealer(key)
    sealed = sealer.seal(frame)
    counter = struct.pack("<Q", 1)
    assert sealed == frame + counter + hmac.new(key, counter + frame, hashlib.sha256).digest()[:16]
    assert Opener(key).open(sealed) == message


@settings(max_examples=600, deadline=None)
@given(key=keys, other=keys, data=st.data())
def test_any_flipped_bit_or_another_key_is_refused(key, other, data):
    """Flipping any bit of a sealed frame, or opening it with another key, never yields a message."""
    sealed = bytearray(Sealer(key).seal(encode(command(7))))
    bit = data.draw(st.integers(0, 8 * len(sealed) - 1))
    sealed[bit // 8] ^= 1 << (bit % 8)
    with pytest.raises(ProtocolError, match="bad_mac"):
        Opener(key).open(bytes(sealed))
    sealed[bit // 8] ^= 1 << (bit % 8)
    if other != key:
        with pytest.raises(ProtocolError, match="bad_mac"):
            Opener(other).open(bytes(sealed))


@settings(max_examples=300, deadline=None)
@given(order=st.lists(st.integers(0, 30), min_size=1, max_size=60))
def test_replayed_and_reordered_frames_follow_the_window(order):
    """Sent frames delivered in any order with repeats: each opens at most once, and only within the window."""
    sealer = Sealer(KEY)
    sealed = [sealer.seal(encode(command(n))) for n in range(31)]
    opener, opened, newest = Opener(KEY, window=8), set(), 0
    for index in order:
        counter = index + 1
        expected = counter not in opened and counter > newest - 8
        try:
            opener.open(sealed[index])
        except ProtocolError as error:
            assert not expected and error.reason == "replayed"
        else:
            assert expected
            opened.add(counter)
            newest = max(newest, counter)


@settings(max_examples=300, deadline=None)
@given(counters=st.lists(st.integers(0, 200), max_size=100), size=st.integers(1, 64))
def test_the_replay_window_against_a_set_model(counters, size):
    """ReplayWindow accepts a counter iff it is positive, unseen and newer than newest - size."""
    window, seen, newest = ReplayWindow(size), set(), 0
    for counter in counters:
        expected = counter > 0 and counter not in seen and counter > newest - size
        assert window.accept(counter) == expected
        if expected:
            seen.add(counter)
            newest = max(newest, counter)


@settings(max_examples=10_000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.binary(max_size=400), cut=st.integers(0, 400))
def test_fuzz_sealed_reader_never_yields_a_message_from_bytes_without_the_key(data, cut):
    """10^4 random byte streams, in two chunks: a SealedReader yields nothing and never raises."""
    reader = SealedReader(Opener(KEY))
    assert reader.feed(data[:cut]) + reader.feed(data[cut:]) == []
    assert reader.buffered <= 400


def test_sealed_reader_reassembles_split_frames_and_skips_a_forged_one():
    """Sealed frames fed byte by byte come out whole; a forged tag is skipped and counted."""
    sealer = Sealer(KEY)
    forged = bytearray(sealer.seal(encode(command(2))))
    forged[-1] ^= 1
    stream = sealer.seal(encode(command(1))) + bytes(forged) + sealer.seal(encode(command(3)))
    reader = SealedReader(Opener(KEY))
    got = [m for byte in stream for m in reader.feed(bytes([byte]))]
    assert [m.sequence for m in got] == [1, 3] and reader.rejects == {"bad_mac": 1}
    assert len(stream) == 3 * (len(encode(command(1))) + SEAL_BYTES)
    reader.feed(b"\0" * 40)
    assert reader.broken is not None and reader.feed(stream) == []


def write_key(path, text="0123456789abcdef" * 4, mode=0o600):
    path.write_text(text + "\n")
    os.chmod(path, mode)
    return path


def test_a_key_file_readable_by_others_is_refused_as_ssh_does(tmp_path):
    """A key file with group or other permissions is refused, naming the mode and the fix."""
    path = write_key(tmp_path / "key", mode=0o644)
    with pytest.raises(ConfigurationError, match=r"permissions 0644 are too open.*chmod 600"):
        load_key(path)
    os.chmod(path, 0o600)
    assert load_key(path) == b"0123456789abcdef" * 4


@pytest.mark.parametrize("text, match", [("short", "at least 32"), ("é" * 40, "ASCII"), ("a" * 40 + "\nb", "one line")])
def test_bad_key_contents_are_refused(tmp_path, text, match):
    """Too short, non-ASCII or several lines: refused by name."""
    with pytest.raises(ConfigurationError, match=match):
        load_key(write_key(tmp_path / "key", text))


def test_a_fifo_a_folder_and_a_missing_file_are_refused_without_hanging(tmp_path):
    """Only a regular file is a key file; a FIFO is refused at once, not read."""
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo, 0o600)
    for path, match in (
        (fifo, "not a regular file"),
        (tmp_path, "not a regular file"),
        (tmp_path / "no", "no such file"),
    ):
        with pytest.raises(ConfigurationError, match=match):
            load_key(path)
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)


def test_the_environment_names_the_file_and_the_flag_wins(tmp_path):
    """--key-file first, then $DRAKE_BAXTER_KEY_FILE, then no key."""
    a, b = write_key(tmp_path / "a", "a" * 32), write_key(tmp_path / "b", "b" * 32)
    assert key_from_arguments(None, {KEY_FILE_ENV: str(b)}) == b"b" * 32
    assert key_from_arguments(str(a), {KEY_FILE_ENV: str(b)}) == b"a" * 32
    assert key_from_arguments(None, {}) == b""
    with pytest.raises(ConfigurationError, match=r"\$DRAKE_BAXTER_KEY_FILE"):
        key_from_arguments(None, {KEY_FILE_ENV: str(tmp_path / "missing")})
