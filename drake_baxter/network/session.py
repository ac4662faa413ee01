"""The link's session layer: a handshake before anything moves, then every frame sealed with a MAC.

Handshake (``docs/protocol.md``, "Session"), operator (client) and robot (server), each message one
fixed-size record starting with :data:`HANDSHAKE_MAGIC`::

    operator -> robot  HELLO     version, scenario fingerprint and name, nonce_o (16 random bytes)
    robot -> operator  CHALLENGE version, fingerprint and name, nonce_r, proof_r = HMAC(K, "robot" | t)
    operator -> robot  PROOF     proof_o = HMAC(K, "operator" | t)
    robot -> operator  ACCEPT    HMAC(k, "accept")
    either             REFUSE    a one-line reason (wrong version, other scenario, failed proof, busy)

with ``t = nonce_o | nonce_r | fingerprint`` and K the pre-shared key (b"" without one). Both proofs
are HMAC-SHA256; the session key ``k = HMAC(K, "session" | t)`` is fresh for every session (both
nonces are), and each direction has its own key derived from it. A frame then travels sealed::

    frame (protocol.py, CRC and all) | counter (uint64, per direction, from 1) | tag (16 bytes)
    tag = HMAC-SHA256(k_direction, counter | frame)[:16]

The receiver checks the tag first (:func:`hmac.compare_digest`), then the counter against a
:class:`ReplayWindow`, and only then decodes. A frame of another session, a replayed, reordered
beyond the window, spoofed or altered one is refused (``bad_mac`` or ``replayed``) and counted.

Everything here is bytes in, bytes out: the sockets are :mod:`drake_baxter.network.transport`'s.
"""

from __future__ import annotations

import collections
import hashlib
import hmac
import os
import struct
from dataclasses import dataclass

from drake_baxter.network.protocol import HEADER, ProtocolError, decode, frame_length

__all__ = [
    "ACCEPT",
    "CHALLENGE",
    "HANDSHAKE_MAGIC",
    "HELLO",
    "LINK_VERSION",
    "PROOF",
    "REFUSE",
    "SEAL_BYTES",
    "ClientHandshake",
    "HandshakeError",
    "Opener",
    "ReplayWindow",
    "SealedReader",
    "Sealer",
    "ServerHandshake",
    "SessionConfig",
    "handshake_size",
    "parse_record",
    "record",
    "refusal",
]

HANDSHAKE_MAGIC = b"DBXH"
#: The link's version: the handshake, the seal and the frames of protocol.py (whose own header
#: version stays 1). A peer with another one is refused by name.
LINK_VERSION = 2
HELLO, CHALLENGE, PROOF, ACCEPT, REFUSE = 1, 2, 3, 4, 5
_KIND_NAMES = {HELLO: "HELLO", CHALLENGE: "CHALLENGE", PROOF: "PROOF", ACCEPT: "ACCEPT", REFUSE: "REFUSE"}
_HEAD = struct.Struct("<4sBBH")  # magic, version, kind, reserved (0)
_NONCE, _DIGEST, _NAME, _TEXT = 16, 32, 64, 256
_BODY = {
    HELLO: _DIGEST + _NONCE + _NAME,
    CHALLENGE: _DIGEST + _NONCE + _DIGEST + _NAME,
    PROOF: _DIGEST,
    ACCEPT: _DIGEST,
    REFUSE: _TEXT,
}
_COUNTER = struct.Struct("<Q")
_TAG = 16
#: Bytes a seal adds to each frame: the counter and the tag.
SEAL_BYTES = _COUNTER.size + _TAG


class HandshakeError(ProtocolError):
    """A handshake that failed; ``reason`` names why (``bad_version``, ``wrong_scenario``,
    ``bad_key``, ``refused``, ``garbage``)."""


@dataclass(frozen=True)
class SessionConfig:
    """What a side brings to a session: the pre-shared ``key`` (b"": none, loopback only), the
    scenario ``fingerprint`` (32 bytes; both sides must hold the same) and the scenario's ``name``
    (for the message when they differ)."""

    key: bytes = b""
    fingerprint: bytes = bytes(_DIGEST)
    name: str = ""

    def __post_init__(self):
        if not isinstance(self.key, bytes):
            raise TypeError(f"key must be bytes, got {type(self.key).__name__}")
        if not isinstance(self.fingerprint, bytes) or len(self.fingerprint) != _DIGEST:
            raise ValueError(f"fingerprint must be {_DIGEST} bytes")

    @property
    def keyed(self) -> bool:
        return bool(self.key)


def handshake_size(kind: int) -> int:
    """Bytes of a whole handshake record of ``kind``."""
    return _HEAD.size + _BODY[kind]


def record(kind: int, body: bytes) -> bytes:
    """A handshake record of ``kind`` with ``body`` (padded with zeros to its fixed size)."""
    size = _BODY[kind]
    if len(body) > size:
        raise ValueError(f"{_KIND_NAMES[kind]} body of {len(body)} bytes exceeds {size}")
    return _HEAD.pack(HANDSHAKE_MAGIC, LINK_VERSION, kind, 0) + body.ljust(size, b"\0")


def parse_record(data: bytes, expected: int) -> bytes:
    """The body of the whole handshake record ``data``, which must be of kind ``expected`` (or a
    REFUSE, raised as HandshakeError ``refused`` with the peer's text); HandshakeError otherwise."""
    if len(data) < _HEAD.size:
        raise HandshakeError("garbage", f"{len(data)} bytes is no handshake record")
    magic, version, kind, reserved = _HEAD.unpack_from(data)
    if magic != HANDSHAKE_MAGIC:
        raise HandshakeError("garbage", f"expected a {_KIND_NAMES[expected]} record, got {bytes(data[:8])!r}")
    if version != LINK_VERSION:
        raise HandshakeError("bad_version", f"the peer speaks link version {version}, this build {LINK_VERSION}")
    if kind not in (expected, REFUSE) or reserved != 0 or len(data) != handshake_size(kind):
        raise HandshakeError(
            "garbage", f"expected a {_KIND_NAMES[expected]} record, got kind {kind}, {len(data)} bytes"
        )
    body = bytes(data[_HEAD.size :])
    if kind == REFUSE:
        raise HandshakeError("refused", body.rstrip(b"\0").decode("utf-8", "replace"))
    return body


def refusal(text: str) -> bytes:
    """A REFUSE record carrying ``text`` (cut to fit)."""
    return record(REFUSE, text.encode("utf-8")[:_TEXT])


def _name_field(name: str) -> bytes:
    return name.encode("utf-8")[:_NAME]


def _name_of(field: bytes) -> str:
    return field.rstrip(b"\0").decode("utf-8", "replace")


def _mac(key: bytes, *parts: bytes) -> bytes:
    return hmac.new(key, b"".join(parts), hashlib.sha256).digest()


def _transcript(nonce_o: bytes, nonce_r: bytes, fingerprint: bytes) -> bytes:
    return nonce_o + nonce_r + fingerprint


def _direction_keys(key: bytes, transcript: bytes) -> tuple[bytes, bytes, bytes]:
    """(session key, operator->robot key, robot->operator key)."""
    session = _mac(key, b"drake-baxter session", transcript)
    return session, _mac(session, b"operator->robot"), _mac(session, b"robot->operator")


def _scenario_mismatch(mine: SessionConfig, their_fingerprint: bytes, their_name: str, me: str, them: str) -> str:
    return (
        f"the {them} runs scenario {their_name!r} (fingerprint {their_fingerprint.hex()[:12]}), the {me} "
        f"{mine.name!r} ({mine.fingerprint.hex()[:12]}): give both sides the same scenario"
    )


class _Handshake:
    """What both sides' handshakes share: the session's config, its transcript once begun, and after the
    last record ``done`` with the ``sealer`` / ``opener``; ``receive`` turns a failure into the REFUSE
    to send (HandshakeError.reply; None when the peer refused first)."""

    def __init__(self, config: SessionConfig):
        self._config = config
        self._transcript: bytes | None = None
        self.done = False
        self.sealer: Sealer | None = None
        self.opener: Opener | None = None

    def receive(self, data: bytes) -> bytes:
        try:
            return self._receive(data)
        except HandshakeError as error:
            error.reply = refusal(str(error).split(": ", 1)[-1]) if error.reason != "refused" else None
            raise

    def _receive(self, data: bytes) -> bytes:
        raise NotImplementedError


class ServerHandshake(_Handshake):
    """The robot's side of one handshake: ``receive(record)`` for each whole record the operator sent
    (HELLO, then PROOF) returns the record to answer with; HandshakeError when it fails (the REFUSE
    to send is its ``reply``); after PROOF, ``done`` and the session's ``sealer`` / ``opener``."""

    @property
    def expected(self) -> int:
        return HELLO if self._transcript is None else PROOF

    def _receive(self, data: bytes) -> bytes:
        config = self._config
        if self._transcript is None:
            body = parse_record(data, HELLO)
            fingerprint, nonce_o, name = body[:_DIGEST], body[_DIGEST : _DIGEST + _NONCE], _name_of(body[-_NAME:])
            if fingerprint != config.fingerprint:
                raise HandshakeError(
                    "wrong_scenario", _scenario_mismatch(config, fingerprint, name, "robot", "operator")
                )
            nonce_r = os.urandom(_NONCE)
            self._transcript = _transcript(nonce_o, nonce_r, fingerprint)
            proof = _mac(config.key, b"robot", self._transcript)
            return record(CHALLENGE, config.fingerprint + nonce_r + proof + _name_field(config.name))
        try:
            body = parse_record(data, PROOF)
        except HandshakeError as error:
            if error.reason != "refused":
                raise
            # Version and scenario passed our own checks: an operator refuses a CHALLENGE only for its proof.
            raise HandshakeError(
                "bad_key", f"the operator refused this robot's proof of the key ({str(error).split(': ', 1)[-1]})"
            ) from None
        if not hmac.compare_digest(body, _mac(config.key, b"operator", self._transcript)):
            raise HandshakeError(
                "bad_key", "the operator's proof does not match this robot's key (both sides need the same --key-file)"
            )
        session, outgoing, incoming = _direction_keys(config.key, self._transcript)
        self.sealer, self.opener, self.done = Sealer(incoming), Opener(outgoing), True
        return record(ACCEPT, _mac(session, b"accept"))


class ClientHandshake(_Handshake):
    """The operator's side: ``hello`` to send first; ``receive(record)`` for the CHALLENGE returns
    the PROOF to send, for the ACCEPT returns b"" and sets ``done`` with ``sealer`` / ``opener``;
    HandshakeError when the robot refuses or fails its proof (``reply``: the REFUSE to send, or None)."""

    def __init__(self, config: SessionConfig):
        super().__init__(config)
        self._nonce = os.urandom(_NONCE)
        self.hello = record(HELLO, config.fingerprint + self._nonce + _name_field(config.name))
        self.proof: bytes | None = None

    @property
    def expected(self) -> int:
        return CHALLENGE if self._transcript is None else ACCEPT

    def _receive(self, data: bytes) -> bytes:
        config = self._config
        if self._transcript is None:
            body = parse_record(data, CHALLENGE)
            fingerprint, nonce_r = body[:_DIGEST], body[_DIGEST : _DIGEST + _NONCE]
            proof, name = body[_DIGEST + _NONCE : 2 * _DIGEST + _NONCE], _name_of(body[-_NAME:])
            if fingerprint != config.fingerprint:
                raise HandshakeError(
                    "wrong_scenario", _scenario_mismatch(config, fingerprint, name, "operator", "robot")
                )
            transcript = _transcript(self._nonce, nonce_r, fingerprint)
            if not hmac.compare_digest(proof, _mac(config.key, b"robot", transcript)):
                raise HandshakeError(
                    "bad_key",
                    "the robot's proof does not match this operator's key (both sides need the same --key-file)",
                )
            self._transcript = transcript
            self.proof = record(PROOF, _mac(config.key, b"operator", transcript))
            return self.proof
        body = parse_record(data, ACCEPT)
        session, outgoing, incoming = _direction_keys(config.key, self._transcript)
        if not hmac.compare_digest(body, _mac(session, b"accept")):
            raise HandshakeError("bad_key", "the robot's ACCEPT does not match this session")
        self.sealer, self.opener, self.done = Sealer(outgoing), Opener(incoming), True
        return b""


class ReplayWindow:
    """Counters accepted once each: newer than the newest, or within ``size`` behind it and not seen
    (UDP may reorder a little; TCP never does). Counter 0 is never valid."""

    def __init__(self, size: int = 64):
        self._size = size
        self._newest = 0
        self._seen = 0  # bit i: newest - i accepted

    def accept(self, counter: int) -> bool:
        if counter <= 0:
            return False
        if counter > self._newest:
            shift = counter - self._newest
            self._seen = ((self._seen << shift) | 1) & ((1 << self._size) - 1) if shift < self._size else 1
            self._newest = counter
            return True
        back = self._newest - counter
        if back >= self._size or self._seen >> back & 1:
            return False
        self._seen |= 1 << back
        return True


class Sealer:
    """Seals outgoing frames of one direction of one session: counter and tag appended."""

    def __init__(self, key: bytes):
        self._key = key
        self.counter = 0

    def seal(self, frame: bytes) -> bytes:
        self.counter += 1
        counter = _COUNTER.pack(self.counter)
        return frame + counter + hmac.new(self._key, counter + frame, hashlib.sha256).digest()[:_TAG]


class Opener:
    """Opens sealed frames of one direction of one session: ``open(sealed)`` returns the decoded
    message, or raises ProtocolError ``bad_mac`` (not of this session, altered, spoofed),
    ``replayed`` (a counter seen before, or too old) or a decoder reason."""

    def __init__(self, key: bytes, window: int = 64):
        self._key = key
        self._window = ReplayWindow(window)

    def open(self, sealed: bytes):
        if len(sealed) <= SEAL_BYTES:
            raise ProtocolError("truncated", f"{len(sealed)} bytes cannot hold a sealed frame")
        frame, counter, tag = sealed[:-SEAL_BYTES], sealed[-SEAL_BYTES:-_TAG], sealed[-_TAG:]
        if not hmac.compare_digest(hmac.new(self._key, counter + frame, hashlib.sha256).digest()[:_TAG], tag):
            raise ProtocolError("bad_mac", "the frame's tag does not match this session's key")
        if not self._window.accept(_COUNTER.unpack(counter)[0]):
            raise ProtocolError("replayed", f"counter {_COUNTER.unpack(counter)[0]} was seen before or is too old")
        return decode(frame)


class SealedReader:
    """Cuts sealed frames out of an authenticated TCP byte stream and opens them.

    ``feed(data)`` returns the valid messages completed by ``data``; refused frames are counted in
    ``rejects`` by reason and skipped whole. A header that cannot be a frame's breaks the stream (an
    authenticated peer never sends one, and a forged length could not be resynchronised on safely):
    ``broken`` then says why and nothing more is read."""

    def __init__(self, opener: Opener):
        self._opener = opener
        self._buffer = bytearray()
        self.rejects: collections.Counter = collections.Counter()
        self.broken: str | None = None

    @property
    def buffered(self) -> int:
        return len(self._buffer)

    def feed(self, data: bytes) -> list:
        if self.broken is not None:
            return []
        buffer = self._buffer
        buffer += data
        messages = []
        while len(buffer) >= HEADER.size:
            try:
                total = frame_length(bytes(buffer[: HEADER.size])) + SEAL_BYTES
            except ProtocolError as error:
                self.rejects[error.reason] += 1
                self.broken = f"{error.reason} in the session's byte stream ({error})"
                buffer.clear()
                return messages
            if len(buffer) < total:
                break
            sealed = bytes(buffer[:total])
            del buffer[:total]
            try:
                messages.append(self._opener.open(sealed))
            except ProtocolError as error:
                self.rejects[error.reason] += 1
        return messages
