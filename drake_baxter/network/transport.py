"""Non-blocking socket endpoints for the wire protocol: TCP (the thesis's choice) and UDP.

Every endpoint has ``send(frame) -> bool`` and ``poll(kind=None, side=None) -> list[message]``, and
neither ever blocks: they are called from Drake event handlers at the link's rates.

Nothing moves before a session (:mod:`drake_baxter.network.session`): the operator's side says
HELLO with its link version and scenario fingerprint, both sides prove they hold the pre-shared
key, and every frame after is sealed with a MAC of that session. One authenticated peer per
session, over TCP and UDP alike:

- :class:`TcpServer` listens; each connection is a candidate until its handshake completes (within
  ``handshake_timeout_s``); the first to complete it is the operator, and every other connection is
  refused. A port scan (connect, close), a silent client, garbage, an HTTP request, frames without
  a handshake, another scenario or a wrong key: each is refused, counted in ``stats.refusals`` by
  reason, announced once per reason (``notices``, ``on_notice``), and the server goes on waiting.
  When the operator goes away it accepts the next one.
- :class:`TcpClient` connects in the background, does the handshake, and reconnects every
  ``reconnect_interval_s`` after a lost connection (``last_error`` says which, naming host:port); a
  robot that *refuses* it (``refused``) is not tried again.
- :class:`UdpEndpoint` sends one frame per datagram; newest wins, late datagrams are dropped. A
  server answers the one peer that completed the handshake; a datagram from anyone else is refused.

A listening endpoint without a key refuses to bind beyond loopback. Received frames are opened
(MAC, replay window), decoded strictly and go through a
:class:`~drake_baxter.network.protocol.SequenceFilter`; everything refused is counted by reason in
``stats.rejects`` and never returned. ``poll`` can pick out one kind and arm, keeping the others
for a later call, so several links can share one connection (the thesis's single socket).

Sending over TCP queues whole sealed frames; if the peer stops reading and more than
``max_backlog_bytes`` wait, the oldest frames not yet started are dropped (``stats.dropped_backlog``):
a stale command is worth less than a fresh one. The kernel's own send buffer comes first (megabytes
on loopback); ``send_buffer_bytes`` shrinks it so that the dropping happens early.
"""

from __future__ import annotations

import abc
import collections
import errno
import ipaddress
import os
import select
import socket
import time
from dataclasses import dataclass, field

from drake_baxter.errors import DrakeBaxterError
from drake_baxter.network.protocol import (
    MAGIC,
    MAX_FRAME_BYTES,
    MAX_LINK_FRAME_BYTES,
    CameraView,
    CommandMessage,
    FeedbackMessage,
    HeadCommand,
    ProtocolError,
    RangeMessage,
    SafetyMessage,
    SequenceFilter,
)
from drake_baxter.network.session import (
    HANDSHAKE_MAGIC,
    HELLO,
    REFUSE,
    SEAL_BYTES,
    ClientHandshake,
    HandshakeError,
    SealedReader,
    ServerHandshake,
    SessionConfig,
    handshake_size,
    refusal,
)
from drake_baxter.validation import choice, positive_finite, whole_number

__all__ = [
    "HANDSHAKE_TIMEOUT_S",
    "REFUSALS",
    "Endpoint",
    "LinkStats",
    "TcpClient",
    "TcpServer",
    "TransportError",
    "UdpEndpoint",
    "check_exposure",
    "is_loopback",
    "open_endpoint",
    "resolve_ipv4",
    "wait_for_sessions",
]

# One poll reads at most this much, so a flooding peer cannot hold an event handler [bytes].
_MAX_READ_PER_POLL = 1 << 20
_RECV_CHUNK = 65536
# Messages received but not yet taken by a matching poll (bounded: nobody may be asking for them).
_MAX_PENDING = 1024
_KINDS = {
    "command": CommandMessage,
    "feedback": FeedbackMessage,
    "camera": CameraView,
    "head": HeadCommand,
    "range": RangeMessage,
    "safety": SafetyMessage,
}
#: A candidate must complete its handshake within this [s] (a silent client is refused after it).
HANDSHAKE_TIMEOUT_S = 2.0
#: Connections (TCP) or senders (UDP) in a handshake at once; more are refused as ``busy``.
_MAX_CANDIDATES = 8
# Over UDP, the operator repeats its last handshake record this often until answered [s].
_UDP_RETRY_S = 0.02
_HTTP_STARTS = (b"GET ", b"POST", b"HEAD", b"PUT ", b"DELE", b"OPTI", b"PATC", b"CONN", b"TRAC", b"PRI ", b"HTTP")
_HTTP_ANSWER = (
    b"HTTP/1.0 400 Bad Request\r\nContent-Type: text/plain\r\nConnection: close\r\n\r\n"
    b"This port is a drake-baxter robot link (docs/protocol.md), not a web server.\r\n"
)

#: Why a peer was refused before or instead of a session (the keys of ``stats.refusals``).
REFUSALS = (
    "scan",  # connected and closed without a byte (a port scan)
    "closed",  # closed in the middle of its handshake
    "silent",  # sent nothing, or not a whole handshake, within handshake_timeout_s
    "http",  # an HTTP request
    "no_handshake",  # protocol frames without a handshake first (an old or a foreign client)
    "garbage",  # bytes that are no handshake record
    "bad_version",  # another link version
    "wrong_scenario",  # another scenario (fingerprint)
    "bad_key",  # a proof that does not match the key
    "refused",  # the peer refused us (its reason in ``refused``)
    "busy",  # a session already holds the endpoint, or too many handshakes at once
    "stranger",  # (UDP) a datagram from someone who is not this session's peer
)


class TransportError(DrakeBaxterError, OSError):
    """A socket could not be opened or connected; the message names host:port and the cause."""


@dataclass
class LinkStats:
    """Counters of one endpoint [-]; ``rejects`` by reason (protocol.REASONS), ``refusals`` by
    reason (REFUSALS)."""

    frames_sent: int = 0
    frames_received: int = 0
    dropped_no_peer: int = 0
    dropped_backlog: int = 0
    connections: int = 0
    disconnections: int = 0
    refused_peers: int = 0
    garbage_bytes: int = 0
    dropped_unclaimed: int = 0
    rejects: collections.Counter = field(default_factory=collections.Counter)
    refusals: collections.Counter = field(default_factory=collections.Counter)

    @property
    def rejected(self) -> int:
        """Frames refused for any reason [-]."""
        return sum(self.rejects.values())


def resolve_ipv4(host, name: str) -> str:
    """The IPv4 address of ``host`` (a dotted quad or a host name); TransportError naming ``name``
    for an IPv6 address, an out-of-range one or a name that does not resolve."""
    if not isinstance(host, str) or not host:
        raise TransportError(f"{name} host must be a non-empty string, got {host!r}")
    try:
        ip = ipaddress.ip_address(host.strip("[]"))
    except ValueError:
        ip = None
    if ip is not None:
        if ip.version == 6:
            raise TransportError(f"{name} host {host}: IPv6 is not supported (the link is IPv4): use e.g. 127.0.0.1")
        return str(ip)
    if all(part.isdigit() for part in host.split(".")):
        raise TransportError(f"{name} host {host}: not an IPv4 address (four numbers 0 to 255, e.g. 127.0.0.1)")
    try:
        infos = socket.getaddrinfo(host, None, socket.AF_INET, socket.SOCK_STREAM)
    except socket.gaierror as error:
        raise TransportError(f"{name} host {host!r}: no IPv4 address for that name ({error.strerror})") from None
    return infos[0][4][0]


def is_loopback(host: str) -> bool:
    """Whether the IPv4 address ``host`` is a loopback address (127.0.0.0/8)."""
    return ipaddress.ip_address(host).is_loopback


def _address(host, port, name: str) -> tuple[str, int]:
    host = resolve_ipv4(host, name)
    try:
        port = whole_number(port, f"{name} port", minimum=0, maximum=65535)
    except DrakeBaxterError as error:
        raise TransportError(str(error)) from None
    return host, port


def check_exposure(host: str, port: int, security: SessionConfig, what: str = "listen on") -> None:
    """TransportError if ``host`` (IPv4) is beyond loopback and ``security`` holds no key."""
    if not security.keyed and not is_loopback(host):
        raise TransportError(
            f"refusing to {what} {host}:{port} without a key: anyone who can reach that address could drive "
            "the robot; give both programs --key-file PATH (or $DRAKE_BAXTER_KEY_FILE), see docs/protocol.md"
        )


def _describe(error: OSError) -> str:
    return os.strerror(error.errno) if error.errno else str(error)


def _peer_text(peer) -> str:
    return f"{peer[0]}:{peer[1]}"


def _first_bytes_reason(data: bytes) -> str | None:
    """The refusal reason the first bytes of a candidate already show, or None if they may be a HELLO."""
    head = bytes(data[:4])
    if any(start[: len(head)] == head for start in (HANDSHAKE_MAGIC,)):
        return None
    if len(head) < 4 and any(start.startswith(head) for start in (*_HTTP_STARTS, MAGIC)):
        return None  # too short to tell yet
    if head in _HTTP_STARTS:
        return "http"
    if head == MAGIC:
        return "no_handshake"
    return "garbage"


class Endpoint(abc.ABC):
    """What every endpoint shares: the session, the sequence filter, the pending messages, stats."""

    def __init__(self, security: SessionConfig | None, handshake_timeout_s: float):
        self.stats = LinkStats()
        self.security = SessionConfig() if security is None else security
        if not isinstance(self.security, SessionConfig):
            raise TransportError(f"security must be a SessionConfig, got {security!r}")
        self._handshake_timeout = positive_finite(handshake_timeout_s, "handshake_timeout_s", error=TransportError)
        self._filter = SequenceFilter()
        self._pending: collections.deque = collections.deque(maxlen=_MAX_PENDING)
        self.last_error: str | None = None
        #: Why the peer refused us (a client: another scenario, another key, busy), else None.
        self.refused: str | None = None
        #: One line per refusal reason, the first time it happens (the rest are only counted).
        self.notices: list[str] = []
        #: Called with each new notice (e.g. print), if set.
        self.on_notice = None
        #: Monotonic wall time [s] the newest valid frame was accepted, None before the first: over
        #: UDP, with no connection to lose, silence is how a peer's going shows.
        self.last_received_at: float | None = None
        #: The newest valid frame's stamp: the peer's own clock [s], None before the first.
        self.last_received_stamp: float | None = None

    @abc.abstractmethod
    def _pump(self) -> None:
        """Reads what the socket holds into ``self._accept``, and flushes queued output."""

    @abc.abstractmethod
    def send(self, frame: bytes) -> bool:
        """Sends one frame (sealed for the session) without blocking; False if it could not go
        (counted in ``stats``)."""

    @property
    def send_backlog_bytes(self) -> int:
        """Sealed bytes queued here, not yet taken by the kernel (TCP; UDP queues nothing): a
        sender of views waits for 0, so views never queue ahead of commands or feedback."""
        return 0

    @abc.abstractmethod
    def fileno(self) -> int:
        """The socket to wait on with select() (a tool may sleep until data arrives); -1 if none."""

    @abc.abstractmethod
    def close(self) -> None:
        """Closes the socket(s); the endpoint sends and receives nothing after."""

    @property
    @abc.abstractmethod
    def connected(self) -> bool:
        """Whether a session with an authenticated peer holds now."""

    def _refuse(self, peer, reason: str, detail: str) -> None:
        """Counts a refused peer; the first refusal of each reason becomes a notice."""
        first = reason not in self.stats.refusals
        self.stats.refusals[reason] += 1
        self.stats.refused_peers += 1
        if first:
            notice = (
                f"refused {_peer_text(peer) if peer else 'a peer'} ({reason}): {detail} "
                f"(further '{reason}' refusals are counted, not printed)"
            )
            self.notices.append(notice)
            if self.on_notice is not None:
                self.on_notice(notice)

    def _accept(self, message) -> None:
        reason = self._filter.check(message)
        if reason is None:
            self.stats.frames_received += 1
            self.last_received_at = time.monotonic()
            self.last_received_stamp = message.stamp
            if len(self._pending) == self._pending.maxlen:
                self.stats.dropped_unclaimed += 1  # nobody polls for that kind or arm
            self._pending.append(message)
        else:
            self.stats.rejects[reason] += 1

    def poll(self, kind: str | None = None, side: str | None = None) -> list:
        """New valid messages, oldest first, without blocking; with ``kind`` ("command" or
        "feedback") and/or ``side``, only those (carrying that arm), the rest kept for later."""
        if kind is not None:
            choice(kind, tuple(_KINDS), "kind", error=TransportError)
        self._pump()
        if kind is None and side is None:
            taken = list(self._pending)
            self._pending.clear()
            return taken
        taken, kept = [], collections.deque(maxlen=_MAX_PENDING)
        for message in self._pending:
            if (kind is None or isinstance(message, _KINDS[kind])) and (side is None or side in message.arms):
                taken.append(message)
            else:
                kept.append(message)
        self._pending = kept
        return taken

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _send_record(sock: socket.socket, data: bytes) -> None:
    """Sends a small handshake record whole (the socket's buffer is empty then: it never waits long)."""
    try:
        sock.settimeout(0.5)
        sock.sendall(data)
    except OSError:
        pass
    finally:
        try:
            sock.setblocking(False)
        except OSError:
            pass


class _TcpStream:
    """One authenticated TCP socket: sealed frames in (a SealedReader), a queue of sealed frames out."""

    def __init__(
        self,
        sock: socket.socket,
        handshake,
        max_backlog_bytes: int,
        send_buffer_bytes: int | None,
        leftover: bytes = b"",
    ):
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # 100-byte frames at 1 kHz: no Nagle
        if send_buffer_bytes is not None:
            # A small kernel buffer keeps stale frames in our queue, where newest-wins can drop them.
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, send_buffer_bytes)
        self.sock = sock
        self.sealer = handshake.sealer
        self.reader = SealedReader(handshake.opener)
        self._leftover = leftover
        self._out: collections.deque = collections.deque()
        self._out_bytes = 0
        self._head_sent = 0
        self._max_backlog = max_backlog_bytes
        # What of the reader's counts the endpoint's stats already hold.
        self.reported_rejects: collections.Counter = collections.Counter()

    def queue(self, frame: bytes, stats: LinkStats) -> None:
        sealed = self.sealer.seal(frame)
        self._out.append(sealed)
        self._out_bytes += len(sealed)
        # Drop the oldest frames not yet started (never a half-sent one: that would break framing).
        while self._out_bytes > self._max_backlog and len(self._out) > 1:
            index = 1 if self._head_sent else 0
            dropped = self._out[index]
            del self._out[index]
            self._out_bytes -= len(dropped)
            stats.dropped_backlog += 1

    @property
    def backlog_bytes(self) -> int:
        return self._out_bytes - self._head_sent

    def flush(self, stats: LinkStats) -> None:
        """Writes what the socket takes now; raises OSError if the connection is broken."""
        while self._out:
            head = self._out[0]
            try:
                sent = self.sock.send(memoryview(head)[self._head_sent :])
            except (BlockingIOError, InterruptedError):
                return
            self._head_sent += sent
            if self._head_sent < len(head):
                return
            self._out.popleft()
            self._out_bytes -= len(head)
            self._head_sent = 0
            stats.frames_sent += 1

    def read(self) -> tuple[list, bool]:
        """(messages completed by what arrived, whether the peer closed the connection)."""
        messages, total = [], 0
        if self._leftover:
            messages.extend(self.reader.feed(self._leftover))
            self._leftover = b""
        while total < _MAX_READ_PER_POLL:
            try:
                data = self.sock.recv(_RECV_CHUNK)
            except (BlockingIOError, InterruptedError):
                break
            if not data:
                return messages, True
            total += len(data)
            messages.extend(self.reader.feed(data))
        return messages, False

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass


class _TcpEndpoint(Endpoint):
    def __init__(self, max_backlog_bytes: int, send_buffer_bytes: int | None, security, handshake_timeout_s):
        super().__init__(security, handshake_timeout_s)
        self._max_backlog = whole_number(
            max_backlog_bytes, "max_backlog_bytes", minimum=MAX_FRAME_BYTES + SEAL_BYTES, error=TransportError
        )
        self._send_buffer = (
            None
            if send_buffer_bytes is None
            else whole_number(send_buffer_bytes, "send_buffer_bytes", minimum=1, error=TransportError)
        )
        self._stream: _TcpStream | None = None

    @property
    def connected(self) -> bool:
        """Whether an authenticated peer is connected now."""
        return self._stream is not None

    @property
    def send_backlog_bytes(self) -> int:
        return 0 if self._stream is None else self._stream.backlog_bytes

    def send(self, frame: bytes) -> bool:
        """Queues ``frame`` (sealed) for the peer and writes what the socket takes; False (counted) if
        there is no peer."""
        if self._stream is None:
            self._pump()
        if self._stream is None:
            self.stats.dropped_no_peer += 1
            return False
        self._stream.queue(bytes(frame), self.stats)
        try:
            self._stream.flush(self.stats)
        except OSError as error:
            self._lost(f"connection to {self.peer_description} lost: {_describe(error)}")
            return False
        return True

    def _service_stream(self) -> None:
        stream = self._stream
        try:
            stream.flush(self.stats)
            messages, closed = stream.read()
        except OSError as error:
            self._lost(f"connection to {self.peer_description} lost: {_describe(error)}")
            return
        for message in messages:
            self._accept(message)
        self._sync_reader_counts(stream)
        if stream.reader.broken is not None:
            self._lost(f"{self.peer_description} broke the session's framing: {stream.reader.broken}")
        elif closed:
            self._lost(f"{self.peer_description} closed the connection")

    def _sync_reader_counts(self, stream: _TcpStream) -> None:
        # Each connection has its own reader; the stats add every connection's counts up.
        reader = stream.reader
        self.stats.rejects.update(reader.rejects - stream.reported_rejects)
        stream.reported_rejects = reader.rejects.copy()

    def _lost(self, message: str) -> None:
        stream, self._stream = self._stream, None
        if stream.reader.buffered:
            stream.reader.rejects["truncated"] += 1  # a half-received frame is gone with its connection
        self._sync_reader_counts(stream)
        stream.close()
        self.stats.disconnections += 1
        self.last_error = message
        self._on_lost()

    def _on_lost(self) -> None:
        pass

    @property
    @abc.abstractmethod
    def peer_description(self) -> str:
        """Who the peer is, for messages."""


class _Candidate:
    """A TCP connection in its handshake (server side)."""

    def __init__(self, sock: socket.socket, peer, security: SessionConfig, deadline: float):
        sock.setblocking(False)
        self.sock, self.peer, self.deadline = sock, peer[:2], deadline
        self.handshake = ServerHandshake(security)
        self.buffer = bytearray()
        self.received = 0


class TcpServer(_TcpEndpoint):
    """Listens on host:port (port 0: any free port, see ``address``) and serves one authenticated
    peer at a time; ``security`` (a SessionConfig) holds the key and the scenario fingerprint."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        security: SessionConfig | None = None,
        handshake_timeout_s: float = HANDSHAKE_TIMEOUT_S,
        max_backlog_bytes: int = 65536,
        send_buffer_bytes: int | None = None,
    ):
        super().__init__(max_backlog_bytes, send_buffer_bytes, security, handshake_timeout_s)
        host, port = _address(host, port, "listen")
        check_exposure(host, port, self.security, "listen on")
        listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        # Restarting a robot-side program must not wait out TIME_WAIT; a live listener still conflicts.
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            listener.bind((host, port))
            listener.listen(16)
        except OSError as error:
            listener.close()
            if error.errno == errno.EADDRINUSE:
                raise TransportError(
                    f"cannot listen on {host}:{port}: address already in use "
                    "(another program, or another link, holds that port)"
                ) from None
            raise TransportError(f"cannot listen on {host}:{port}: {_describe(error)}") from None
        listener.setblocking(False)
        self._listener = listener
        self._candidates: list[_Candidate] = []
        self._peer: tuple[str, int] | None = None

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) actually listened on."""
        return self._listener.getsockname()[:2]

    @property
    def peer_description(self) -> str:
        return "operator" if self._peer is None else _peer_text(self._peer)

    def fileno(self) -> int:
        return self._stream.sock.fileno() if self._stream is not None else self._listener.fileno()

    def _pump(self) -> None:
        if self._listener is None:
            return
        while True:
            try:
                sock, peer = self._listener.accept()
            except (BlockingIOError, InterruptedError):
                break
            except OSError as error:  # e.g. ECONNABORTED: the peer gave up before we accepted
                self.last_error = f"accept on {self.address[0]}:{self.address[1]}: {_describe(error)}"
                break
            if self._stream is not None or len(self._candidates) >= _MAX_CANDIDATES:
                # One operator per robot: another is turned away, with the reason.
                _send_record(
                    sock,
                    refusal(
                        "this robot is serving another operator"
                        if self._stream is not None
                        else "too many connections in their handshake"
                    ),
                )
                sock.close()
                self._refuse(
                    peer,
                    "busy",
                    "a session already holds this robot" if self._stream is not None else "too many handshakes at once",
                )
                continue
            self._candidates.append(_Candidate(sock, peer, self.security, time.monotonic() + self._handshake_timeout))
        for candidate in list(self._candidates):
            self._advance(candidate)
            if self._stream is not None:
                break
        if self._stream is not None:
            self._service_stream()

    def _drop(self, candidate: _Candidate, reason: str, detail: str, reply: bytes | None = None) -> None:
        self._candidates.remove(candidate)
        if reply:
            _send_record(candidate.sock, reply)
        try:
            candidate.sock.close()
        except OSError:
            pass
        self._refuse(candidate.peer, reason, detail)

    def _advance(self, candidate: _Candidate) -> None:
        """Reads what a candidate sent and takes its handshake a step on; refuses it if it must."""
        closed = False
        try:
            while len(candidate.buffer) < 512:
                data = candidate.sock.recv(512)
                if not data:
                    closed = True
                    break
                candidate.buffer += data
                candidate.received += len(data)
        except (BlockingIOError, InterruptedError):
            pass
        except OSError as error:
            self._drop(candidate, "closed", f"connection failed in its handshake: {_describe(error)}")
            return
        if candidate.received and candidate.handshake.expected == HELLO:  # tell a stranger early
            reason = _first_bytes_reason(candidate.buffer)
            if reason == "http":
                self._drop(candidate, "http", "an HTTP request (this port is a robot link)", _HTTP_ANSWER)
                return
            if reason == "no_handshake":
                self._drop(
                    candidate,
                    "no_handshake",
                    "protocol frames without a handshake (an older operator, or a foreign client)",
                    refusal("handshake first: this robot speaks link version 2"),
                )
                return
            if reason == "garbage":
                self._drop(candidate, "garbage", f"sent {bytes(candidate.buffer[:8])!r}..., not a handshake")
                return
        while True:
            need = handshake_size(candidate.handshake.expected)
            if len(candidate.buffer) >= 8 and candidate.buffer[5] == REFUSE:
                need = handshake_size(REFUSE)  # the operator refuses us, in place of its PROOF
            if len(candidate.buffer) < need:
                break
            data = bytes(candidate.buffer[:need])
            del candidate.buffer[:need]
            try:
                reply = candidate.handshake.receive(data)
            except HandshakeError as error:
                self._drop(candidate, error.reason, str(error).split(": ", 1)[-1], getattr(error, "reply", None))
                return
            _send_record(candidate.sock, reply)
            if candidate.handshake.done:
                self._establish(candidate)
                return
        if closed:
            if candidate.received:
                self._drop(candidate, "closed", f"closed after {candidate.received} bytes of its handshake")
            else:
                self._drop(candidate, "scan", "connected and closed without a word (a port scan?)")
        elif time.monotonic() > candidate.deadline:
            self._drop(
                candidate,
                "silent",
                f"no handshake within {self._handshake_timeout:g} s ({candidate.received} bytes)",
                refusal("handshake timed out"),
            )

    def _establish(self, candidate: _Candidate) -> None:
        self._candidates.remove(candidate)
        self._stream = _TcpStream(
            candidate.sock, candidate.handshake, self._max_backlog, self._send_buffer, bytes(candidate.buffer)
        )
        self._peer = candidate.peer
        self.stats.connections += 1
        for other in list(self._candidates):
            self._drop(
                other,
                "busy",
                "another operator completed its handshake first",
                refusal("this robot is serving another operator"),
            )

    def close(self) -> None:
        for candidate in self._candidates:
            candidate.sock.close()
        self._candidates = []
        if self._stream is not None:
            self._stream.close()
            self._stream = None
        if self._listener is not None:
            self._listener.close()
            self._listener = None


class TcpClient(_TcpEndpoint):
    """Connects to host:port without blocking, does the handshake, and reconnects after a lost
    connection; a refusal by the robot (``refused``) ends its attempts."""

    def __init__(
        self,
        host: str,
        port: int,
        *,
        security: SessionConfig | None = None,
        handshake_timeout_s: float = HANDSHAKE_TIMEOUT_S,
        reconnect_interval_s: float = 0.2,
        max_backlog_bytes: int = 65536,
        send_buffer_bytes: int | None = None,
    ):
        super().__init__(max_backlog_bytes, send_buffer_bytes, security, handshake_timeout_s)
        self._host, self._port = _address(host, port, "connect")
        if self._port == 0:
            raise TransportError("connect port must be in [1, 65535], got 0")
        self._interval = positive_finite(reconnect_interval_s, "reconnect_interval_s", error=TransportError)
        self._connecting: socket.socket | None = None
        self._shaking: tuple[socket.socket, ClientHandshake, bytearray, float] | None = None
        self._next_attempt = 0.0
        self._pump()

    @property
    def peer_description(self) -> str:
        return f"{self._host}:{self._port}"

    def fileno(self) -> int:
        if self._stream is not None:
            return self._stream.sock.fileno()
        if self._shaking is not None:
            return self._shaking[0].fileno()
        return self._connecting.fileno() if self._connecting is not None else -1

    def _start_connect(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.setblocking(False)
        code = sock.connect_ex((self._host, self._port))
        if code in (0, errno.EINPROGRESS, errno.EALREADY, errno.EWOULDBLOCK):
            self._connecting = sock
            self._finish_connect()
        else:
            sock.close()
            self._refused(code)

    def _refused(self, code: int) -> None:
        cause = "refused (nothing listening?)" if code == errno.ECONNREFUSED else os.strerror(code)
        self.last_error = f"connection to {self._host}:{self._port} {cause}; retrying every {self._interval:g} s"
        self._next_attempt = time.monotonic() + self._interval

    def _finish_connect(self) -> None:
        sock = self._connecting
        _, writable, _ = select.select([], [sock], [], 0.0)
        if not writable:
            return
        code = sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR)
        self._connecting = None
        if code:
            sock.close()
            self._refused(code)
            return
        handshake = ClientHandshake(self.security)
        _send_record(sock, handshake.hello)
        self._shaking = (sock, handshake, bytearray(), time.monotonic() + self._handshake_timeout)

    def _shake(self) -> None:
        sock, handshake, buffer, deadline = self._shaking
        closed = False
        try:
            while True:
                data = sock.recv(512)
                if not data:
                    closed = True
                    break
                buffer += data
        except (BlockingIOError, InterruptedError):
            pass
        except OSError as error:
            closed = True
            self.last_error = f"connection to {self.peer_description} lost in the handshake: {_describe(error)}"
        while not handshake.done:
            # A REFUSE record may come where any record is expected: read up to the larger size.
            need = handshake_size(handshake.expected)
            if len(buffer) >= 8 and buffer[5] == REFUSE:
                need = handshake_size(REFUSE)
            if len(buffer) < need:
                break
            data = bytes(buffer[:need])
            del buffer[:need]
            try:
                reply = handshake.receive(data)
            except HandshakeError as error:
                if getattr(error, "reply", None):
                    _send_record(sock, error.reply)
                sock.close()
                self._shaking = None
                text = str(error).split(": ", 1)[-1]
                self.refused = (
                    f"the robot at {self.peer_description} refused this operator: {text}"
                    if error.reason == "refused"
                    else f"refused the robot at {self.peer_description}: {text}"
                )
                self.last_error = self.refused
                self._next_attempt = float("inf")
                return
            if reply:
                _send_record(sock, reply)
        if handshake.done:
            self._shaking = None
            self._stream = _TcpStream(sock, handshake, self._max_backlog, self._send_buffer, bytes(buffer))
            self.stats.connections += 1
            self.last_error = None
        elif closed or time.monotonic() > deadline:
            sock.close()
            self._shaking = None
            self.last_error = (
                f"{self.peer_description} closed the connection in the handshake"
                if closed
                else f"{self.peer_description} did not answer the handshake within {self._handshake_timeout:g} s"
            )
            self._next_attempt = time.monotonic() + self._interval

    def _pump(self) -> None:
        if self._stream is None:
            if self._shaking is not None:
                self._shake()
            elif self._connecting is not None:
                self._finish_connect()
                if self._shaking is not None:
                    self._shake()
            elif time.monotonic() >= self._next_attempt:
                self._start_connect()
                if self._shaking is not None:
                    self._shake()
        if self._stream is not None:
            self._service_stream()

    def _on_lost(self) -> None:
        self._next_attempt = time.monotonic()  # try again at once; a refusal then waits the interval

    def wait_connected(self, timeout_s: float) -> None:
        """Blocks up to ``timeout_s`` for a session (for start-up, not for event handlers);
        TransportError naming host:port and the last cause (or the robot's refusal) if none came."""
        deadline = time.monotonic() + positive_finite(timeout_s, "timeout_s", error=TransportError)
        while self._stream is None:
            self._pump()
            if self._stream is not None:
                return
            if self.refused is not None:
                raise TransportError(self.refused)
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                raise TransportError(
                    self.last_error or f"no connection to {self._host}:{self._port} within {timeout_s:g} s"
                )
            time.sleep(min(0.005, remaining))

    def close(self) -> None:
        if self._stream is not None:
            self._stream.close()
            self._stream = None
        if self._connecting is not None:
            self._connecting.close()
            self._connecting = None
        if self._shaking is not None:
            self._shaking[0].close()
            self._shaking = None
        self._next_attempt = float("inf")  # closed for good


class UdpEndpoint(Endpoint):
    """Binds host:port and sends each frame, sealed, as one datagram to its session's peer.

    With ``remote`` (host, port) it is the operator's side: it repeats its handshake to ``remote``
    from the first poll until the robot accepts it (``connected``), and takes datagrams from
    ``remote`` only. With ``remote=None`` it is the robot's: the first sender to complete a handshake
    is its peer for good; every other sender is refused (``stranger``, ``busy``)."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        remote: tuple[str, int] | None = None,
        security: SessionConfig | None = None,
        handshake_timeout_s: float = HANDSHAKE_TIMEOUT_S,
    ):
        super().__init__(security, handshake_timeout_s)
        host, port = _address(host, port, "bind")
        if remote is not None and (not isinstance(remote, (tuple, list)) or len(remote) != 2):
            raise TransportError(f"remote must be (host, port), got {remote!r}")
        self._remote = None if remote is None else _address(remote[0], remote[1], "remote")
        self._server = remote is None
        if self._server:
            check_exposure(host, port, self.security, "listen (UDP) on")
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            sock.bind((host, port))
        except OSError as error:
            sock.close()
            if error.errno == errno.EADDRINUSE:
                raise TransportError(f"cannot bind UDP {host}:{port}: address already in use") from None
            raise TransportError(f"cannot bind UDP {host}:{port}: {_describe(error)}") from None
        sock.setblocking(False)
        self._sock = sock
        self._peer: tuple[str, int] | None = None  # the session's peer
        self._sealer = self._opener = None
        # Server: sender -> [ServerHandshake, last record received, reply to it, deadline].
        self._candidates: dict[tuple, list] = {}
        self._accept_record: bytes | None = None  # the ACCEPT, resent if the operator repeats its PROOF
        # Client: the handshake, the record to repeat until answered, when it was last sent.
        self._client = ClientHandshake(self.security) if not self._server else None
        self._client_record = self._client.hello if self._client is not None else None
        self._client_sent_at = -float("inf")

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) actually bound."""
        return self._sock.getsockname()[:2]

    @property
    def peer(self) -> tuple[str, int] | None:
        """(host, port) of the session's authenticated peer; None before the handshake."""
        return self._peer

    @property
    def connected(self) -> bool:
        return self._peer is not None

    def fileno(self) -> int:
        return self._sock.fileno() if self._sock is not None else -1

    def _sendto(self, data: bytes, to) -> bool:
        try:
            self._sock.sendto(data, to)
        except (BlockingIOError, InterruptedError):
            self.stats.dropped_backlog += 1
            return False
        except OSError as error:  # e.g. ECONNREFUSED reported from an earlier datagram's ICMP
            self.last_error = f"UDP send to {to[0]}:{to[1]}: {_describe(error)}"
            self.stats.dropped_no_peer += 1
            return False
        return True

    def send(self, frame: bytes) -> bool:
        """Sends ``frame`` sealed as one datagram; False (counted) with no session or a full buffer."""
        if self._sock is None:
            return False
        if self._peer is None:
            self._pump()
        if self._peer is None:
            self.stats.dropped_no_peer += 1
            return False
        if not self._sendto(self._sealer.seal(bytes(frame)), self._peer):
            return False
        self.stats.frames_sent += 1
        return True

    def _pump(self) -> None:
        if self._sock is None:
            return
        if self._client is not None and self._peer is None and self.refused is None:
            now = time.monotonic()
            if now - self._client_sent_at >= _UDP_RETRY_S:
                self._sendto(self._client_record, self._remote)
                self._client_sent_at = now
        total = 0
        while total < _MAX_READ_PER_POLL:
            try:
                # One byte more than the largest frame, so an oversized datagram shows as too long.
                datagram, sender = self._sock.recvfrom(MAX_LINK_FRAME_BYTES + SEAL_BYTES + 1)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as error:  # an ICMP error from an earlier send: reported once, read on next poll
                self.last_error = f"UDP receive on {self.address[0]}:{self.address[1]}: {_describe(error)}"
                break
            total += len(datagram) + 1
            sender = sender[:2]
            if self._peer is not None and sender == self._peer and not datagram.startswith(HANDSHAKE_MAGIC):
                try:
                    message = self._opener.open(datagram)
                except ProtocolError as error:
                    self.stats.rejects[error.reason] += 1
                    continue
                self._accept(message)
            elif self._server:
                self._server_datagram(datagram, sender)
            else:
                self._client_datagram(datagram, sender)
        if self._server:
            now = time.monotonic()
            for sender, entry in list(self._candidates.items()):
                if now > entry[3]:
                    del self._candidates[sender]
                    self._refuse(sender, "silent", f"no whole handshake within {self._handshake_timeout:g} s")

    def _server_datagram(self, datagram: bytes, sender) -> None:
        if not datagram.startswith(HANDSHAKE_MAGIC):
            if self._peer is not None:
                # A frame from anyone but the peer, e.g. spoofed from another port.
                self._refuse(sender, "stranger", "a datagram from an address that is not this session's operator")
            else:
                reason = _first_bytes_reason(datagram) or "garbage"
                self._refuse(sender, reason, "a datagram before any handshake")
            return
        if self._peer is not None:
            if sender == self._peer and self._accept_record is not None:
                self._sendto(self._accept_record, sender)  # our ACCEPT was lost: the operator repeats itself
                return
            self._refuse(sender, "busy", "a session already holds this robot")
            self._sendto(refusal("this robot is serving another operator"), sender)
            return
        entry = self._candidates.get(sender)
        if entry is None:
            if len(self._candidates) >= _MAX_CANDIDATES:
                self._refuse(sender, "busy", "too many handshakes at once")
                return
            entry = [ServerHandshake(self.security), None, None, time.monotonic() + self._handshake_timeout]
            self._candidates[sender] = entry
        handshake, last, reply, _ = entry
        if datagram == last:
            self._sendto(reply, sender)  # our answer was lost
            return
        try:
            reply = handshake.receive(datagram)
        except HandshakeError as error:
            del self._candidates[sender]
            if getattr(error, "reply", None):
                self._sendto(error.reply, sender)
            self._refuse(sender, error.reason, str(error).split(": ", 1)[-1])
            return
        entry[1], entry[2] = datagram, reply
        self._sendto(reply, sender)
        if handshake.done:
            self._peer, self._sealer, self._opener = sender, handshake.sealer, handshake.opener
            self._accept_record = reply
            self.stats.connections += 1
            for other in self._candidates:
                if other != sender:
                    self._refuse(other, "busy", "another operator completed its handshake first")
            self._candidates.clear()

    def _client_datagram(self, datagram: bytes, sender) -> None:
        if sender != self._remote:
            self._refuse(
                sender, "stranger", f"a datagram from an address that is not the robot at {_peer_text(self._remote)}"
            )
            return
        if not datagram.startswith(HANDSHAKE_MAGIC) or self._peer is not None or self.refused is not None:
            return  # a frame before our session (a robot of an earlier run), or a repeated ACCEPT
        try:
            reply = self._client.receive(datagram)
        except HandshakeError as error:
            if error.reason == "garbage":
                return  # e.g. a second CHALLENGE to a repeated HELLO: the first one counts
            if getattr(error, "reply", None):
                self._sendto(error.reply, sender)
            text = str(error).split(": ", 1)[-1]
            self.refused = (
                f"the robot at {_peer_text(self._remote)} refused this operator: {text}"
                if error.reason == "refused"
                else f"refused the robot at {_peer_text(self._remote)}: {text}"
            )
            self.last_error = self.refused
            return
        if self._client.done:
            self._peer, self._sealer, self._opener = self._remote, self._client.sealer, self._client.opener
            self.stats.connections += 1
        else:
            self._client_record, self._client_sent_at = reply, time.monotonic()
            self._sendto(reply, sender)

    def wait_connected(self, timeout_s: float) -> None:
        """(operator side) Blocks up to ``timeout_s`` for the robot to accept the handshake;
        TransportError with the robot's refusal, or saying none answered."""
        deadline = time.monotonic() + positive_finite(timeout_s, "timeout_s", error=TransportError)
        while self._peer is None:
            self._pump()
            if self.refused is not None:
                raise TransportError(self.refused)
            if self._peer is not None:
                return
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                cause = f": {self.last_error}" if self.last_error else ""
                raise TransportError(
                    f"no answer from a robot at {_peer_text(self._remote)} over UDP within {timeout_s:g} s{cause}"
                )
            time.sleep(min(0.002, remaining))

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def wait_for_sessions(*endpoints: Endpoint, timeout_s: float = 5.0) -> None:
    """Polls every endpoint until all hold a session (both ends of a link run in one thread: a test,
    a tool); TransportError with each one's last error if the time runs out. Messages that arrive
    meanwhile stay pending."""
    deadline = time.monotonic() + positive_finite(timeout_s, "timeout_s", error=TransportError)
    while not all(endpoint.connected for endpoint in endpoints):
        for endpoint in endpoints:
            endpoint._pump()
            if endpoint.refused is not None:
                raise TransportError(endpoint.refused)
        if time.monotonic() > deadline:
            raise TransportError(
                "no session within {:g} s: {}".format(
                    timeout_s, "; ".join(str(endpoint.last_error) for endpoint in endpoints)
                )
            )
        time.sleep(0.001)


def open_endpoint(transport: str, role: str, host: str, port: int, **options) -> Endpoint:
    """An endpoint by name: ``transport`` "tcp" or "udp", ``role`` "server" (robot side, listens or
    binds host:port) or "client" (operator side, connects or sends to host:port)."""
    choice(transport, ("tcp", "udp"), "transport", error=TransportError)
    choice(role, ("server", "client"), "role", error=TransportError)
    if transport == "tcp":
        return TcpServer(host, port, **options) if role == "server" else TcpClient(host, port, **options)
    if role == "server":
        return UdpEndpoint(host, port, **options)
    return UdpEndpoint(
        options.pop("bind_host", "127.0.0.1"), options.pop("bind_port", 0), remote=(host, port), **options
    )
