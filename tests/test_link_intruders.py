"""Strangers at the robot's port (issue 25): a port scan, a silent client, garbage, an HTTP request,
valid frames without the key, a replay of a captured session, a spoofed UDP peer. Each is refused
and counted by reason, and the real operator, coming after them, is then served.

Raw sockets against a keyed TcpServer / UdpEndpoint on 127.0.0.1 (port 0), in process; every wait is
a bounded loop, every socket is closed by its test."""

import os
import socket
import time

import numpy as np
import pytest

from drake_baxter.network.protocol import (
    ArmCommand,
    ArmFeedback,
    CommandMessage,
    FeedbackMessage,
    encode,
)
from drake_baxter.network.session import ClientHandshake, SessionConfig, handshake_size
from drake_baxter.network.transport import (
    TcpClient,
    TcpServer,
    TransportError,
    UdpEndpoint,
)

HOST = "127.0.0.1"
FINGERPRINT = bytes(range(32))
KEY = b"correct horse battery staple 0123456789"
ROBOT = SessionConfig(KEY, FINGERPRINT, "default")
TIMEOUT_S = 0.3  # the servers' handshake timeout here (a silent client is refused after it)


def command(sequence, q=0.1):
    return encode(
        CommandMessage(sequence=sequence, stamp=sequence * 1e-3, session=1, arms={"right": ArmCommand(np.full(7, q))})
    )


def feedback(sequence):
    return encode(
        FeedbackMessage(
            sequence=sequence,
            stamp=sequence * 1e-3,
            session=2,
            arms={"right": ArmFeedback(np.zeros(7), np.zeros(3), 0.1, False)},
        )
    )


def pump(*endpoints, until, timeout_s=5.0):
    """Polls the endpoints until ``until()`` holds (or the time is up); returns what it returned."""
    deadline = time.monotonic() + timeout_s
    while not until() and time.monotonic() < deadline:
        for endpoint in endpoints:
            endpoint.poll(kind="feedback")
        time.sleep(0.002)
    return until()


def serve_operator(server, security=ROBOT):
    """The real operator connects after the strangers, sends 5 commands; returns them as received."""
    operator = TcpClient(*server.address, security=security)
    try:
        assert pump(server, operator, until=lambda: server.connected and operator.connected), operator.last_error
        for n in range(5):
            operator.send(command(n))
        got = []
        assert pump(operator, until=lambda: got.extend(server.poll(kind="command")) or len(got) == 5)
        return [m.sequence for m in got]
    finally:
        operator.close()


@pytest.fixture
def server():
    endpoint = TcpServer(HOST, 0, security=ROBOT, handshake_timeout_s=TIMEOUT_S)
    yield endpoint
    endpoint.close()


def drain(sock, timeout_s=5.0):
    """Everything the server sends until it closes the connection."""
    sock.settimeout(timeout_s)
    chunks = []
    while True:
        try:
            data = sock.recv(4096)
        except ConnectionResetError:
            break
        if not data:
            break
        chunks.append(data)
    return b"".join(chunks)


def test_scan_silence_garbage_http_and_keyless_frames_are_refused_then_the_operator_is_served(server):
    """Each stranger is refused with its reason and noticed once; the operator after them drives the arm."""
    notices = []
    server.on_notice = notices.append
    strangers = []
    try:
        scan = socket.create_connection(server.address)
        scan.close()  # connect, close: a port scan
        silent = socket.create_connection(server.address)  # connects and says nothing
        strangers.append(silent)
        for payload in (
            b"\x00\xffgarbage" * 8,
            b"GET / HTTP/1.1\r\nHost: robot\r\n\r\n",
            command(1) + command(2),
        ):  # valid frames, but no handshake (and no key)
            sock = socket.create_connection(server.address)
            sock.sendall(payload)
            strangers.append(sock)
        assert pump(server, until=lambda: sum(server.stats.refusals.values()) == 5, timeout_s=5.0)
        assert server.stats.refusals == {"scan": 1, "silent": 1, "garbage": 1, "http": 1, "no_handshake": 1}
        assert not server.connected and server.stats.frames_received == 0
        assert b"HTTP/1.0 400" in drain(strangers[2])  # a browser is told what this port is
        assert len(notices) == 5 and any("port scan" in n for n in notices)
        assert serve_operator(server) == list(range(5))
        assert server.stats.connections == 1 and server.stats.disconnections == 0
    finally:
        for sock in strangers:
            sock.close()


def test_the_first_valid_handshake_wins_and_later_connections_are_refused_as_busy(server):
    """A silent client does not hold the operator back; once a session holds, every other peer is busy."""
    silent = socket.create_connection(server.address)
    try:
        # The operator connects while the silent client still waits.
        operator = TcpClient(*server.address, security=ROBOT)
        try:
            assert pump(server, operator, until=lambda: server.connected and operator.connected)
            late = TcpClient(*server.address, security=ROBOT)
            try:
                assert pump(server, late, until=lambda: late.refused is not None)
                assert "serving another operator" in late.refused
                with pytest.raises(TransportError, match="refused this operator"):
                    late.wait_connected(0.1)
            finally:
                late.close()
            assert pump(server, until=lambda: server.stats.refusals["busy"] == 2)  # the silent one and the late one
            assert server.connected and server.stats.connections == 1
        finally:
            operator.close()
    finally:
        silent.close()


def test_a_wrong_key_and_another_scenario_are_refused_by_name_on_both_sides(server):
    """The operator hears why; the robot counts it and still serves the right operator."""
    for security, reason, text in (
        (SessionConfig(b"w" * 40, FINGERPRINT, "default"), "bad_key", "key"),
        (SessionConfig(KEY, bytes(32), "cabinet"), "wrong_scenario", "'cabinet'"),
    ):
        intruder = TcpClient(*server.address, security=security)
        try:
            assert pump(server, intruder, until=lambda peer=intruder: peer.refused is not None)
            assert text in intruder.refused and not intruder.connected
            assert pump(server, until=lambda why=reason: server.stats.refusals[why] == 1)
        finally:
            intruder.close()
    assert serve_operator(server) == list(range(5))


def test_a_replay_of_a_captured_session_is_refused(server):
    """Every byte an operator sent, replayed to the robot in a new connection: refused at the proof."""
    relay = socket.socket()
    relay.bind((HOST, 0))
    relay.listen(1)
    captured = bytearray()
    operator = TcpClient(*relay.getsockname(), security=ROBOT)
    inside = outside = None
    try:
        deadline = time.monotonic() + 5.0
        while inside is None and time.monotonic() < deadline:
            operator.poll()
            relay.settimeout(0.01)
            try:
                inside, _ = relay.accept()
            except TimeoutError:
                pass
        outside = socket.create_connection(server.address)
        inside.setblocking(False)
        outside.setblocking(False)
        sent = 0

        def forward():
            for src, dst, record in ((inside, outside, True), (outside, inside, False)):
                try:
                    data = src.recv(65536)
                except BlockingIOError:
                    continue
                dst.sendall(data)
                if record:
                    captured.extend(data)
            return server.connected and operator.connected

        assert pump(server, operator, until=forward)
        while sent < 5:
            operator.send(command(sent))
            sent += 1
        got = []
        assert pump(
            server, operator, until=lambda: forward() and (got.extend(server.poll(kind="command")) or len(got) == 5)
        )
    finally:
        operator.close()
        for sock in (inside, outside, relay):
            if sock is not None:
                sock.close()
    assert pump(server, until=lambda: not server.connected)
    assert len(captured) > handshake_size(1) + handshake_size(3)
    replay = socket.create_connection(server.address)
    try:
        replay.sendall(bytes(captured))
        assert pump(server, until=lambda: server.stats.refusals["bad_key"] == 1)
        assert b"proof" in drain(replay)
    finally:
        replay.close()
    assert server.stats.frames_received == 5  # the replayed frames never reached a session


def test_over_udp_a_spoofed_peer_replays_and_strangers_are_refused_and_the_operator_keeps_the_arm():
    """Forged datagrams from the operator's own address fail their MAC; replays fail the window;
    another sender is a stranger; the operator's commands keep flowing."""
    robot = UdpEndpoint(HOST, 0, security=ROBOT, handshake_timeout_s=TIMEOUT_S)
    operator = UdpEndpoint(HOST, 0, remote=robot.address, security=ROBOT)
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    # A socket on the operator's own address and port: what IP spoofing gives an attacker.
    spoof = socket.socket(fileno=os.dup(operator.fileno()))
    try:
        stranger.sendto(command(1), robot.address)  # before any session
        assert pump(robot, operator, until=lambda: robot.connected and operator.connected)
        assert robot.peer == operator.address
        operator.send(command(1))
        got = []
        assert pump(robot, until=lambda: got.extend(robot.poll(kind="command")) or len(got) == 1)
        # Spoofed: higher sequences, sent from the operator's address, without the session's key.
        for n in range(100, 110):
            spoof.sendto(command(n, q=0.8), robot.address)
        stranger.sendto(command(200, q=0.8), robot.address)
        # A replay of the operator's handshake as a new one: the robot is busy.
        stranger.sendto(ClientHandshake(ROBOT).hello, robot.address)
        for n in range(2, 6):
            operator.send(command(n))
        assert pump(robot, until=lambda: got.extend(robot.poll(kind="command")) or len(got) == 5)
        assert [m.sequence for m in got] == [1, 2, 3, 4, 5]
        assert all(np.allclose(m.arms["right"].q, 0.1) for m in got)  # the spoofed 0.8 rad never arrived
        assert pump(robot, until=lambda: robot.stats.rejects["bad_mac"] == 10)
        assert robot.stats.refusals == {"no_handshake": 1, "stranger": 1, "busy": 1}
        # Feedback spoofed to the operator from another port is refused there too.
        robot.send(feedback(1))
        stranger.sendto(feedback(50), operator.address)
        fb = []
        assert pump(
            operator,
            until=lambda: (
                fb.extend(operator.poll(kind="feedback")) or (fb and operator.stats.refusals["stranger"] == 1)
            ),
        )
        assert [m.sequence for m in fb] == [1]
    finally:
        for closeable in (spoof, stranger, operator, robot):
            closeable.close()


def test_a_udp_replay_of_sealed_datagrams_is_refused():
    """A sealed datagram delivered twice opens once; the copy is counted as replayed."""
    robot = UdpEndpoint(HOST, 0, security=ROBOT)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind((HOST, 0))
    raw.settimeout(5.0)
    try:
        # An operator by hand, so that its sealed datagrams can be sent again.
        client = ClientHandshake(ROBOT)
        raw.sendto(client.hello, robot.address)
        for expected in (2, 4):
            data = b""
            deadline = time.monotonic() + 5.0
            while not data and time.monotonic() < deadline:
                robot.poll()
                raw.setblocking(False)
                try:
                    data = raw.recv(4096)
                except BlockingIOError:
                    time.sleep(0.002)
            assert data[5] == expected
            reply = client.receive(data)
            if reply:
                raw.sendto(reply, robot.address)
        sealed = [client.sealer.seal(command(n)) for n in range(3)]
        for datagram in (sealed[0], sealed[1], sealed[1], sealed[0], sealed[2]):
            raw.sendto(datagram, robot.address)
        got = []
        assert pump(robot, until=lambda: got.extend(robot.poll(kind="command")) or len(got) == 3)
        assert pump(robot, until=lambda: robot.stats.rejects["replayed"] == 2)
        assert [m.sequence for m in got] == [0, 1, 2]
    finally:
        raw.close()
        robot.close()


def test_listening_beyond_loopback_without_a_key_refuses_to_start():
    """0.0.0.0 without a key is refused by name, over TCP and UDP; with a key it listens."""
    for make in (
        lambda security: TcpServer("0.0.0.0", 0, security=security),
        lambda security: UdpEndpoint("0.0.0.0", 0, security=security),
    ):
        with pytest.raises(TransportError, match="without a key.*--key-file"):
            make(None)
        make(ROBOT).close()


@pytest.mark.parametrize(
    "host, match",
    [
        ("::1", "IPv6"),
        ("[::1]", "IPv6"),
        ("300.1.2.3", "not an IPv4 address"),
        ("no-such-host.invalid", "no IPv4 address"),
    ],
)
def test_bad_hosts_are_named(host, match):
    """IPv6, out-of-range and unknown hosts: one clear error each (not 'Unknown error -2')."""
    with pytest.raises(TransportError, match=match):
        TcpClient(host, 5000)
