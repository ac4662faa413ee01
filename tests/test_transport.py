"""Socket endpoints on 127.0.0.1: TCP and UDP, errors naming host:port, a killed peer, backlog, the
session's handshake (tests/test_link_intruders.py has the strangers).

Every socket and process a test opens is closed or killed by it; every wait is a bounded loop."""

import json
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest

from drake_baxter.network.protocol import (
    ArmCommand,
    ArmFeedback,
    CommandMessage,
    FeedbackMessage,
    encode,
)
from drake_baxter.network.session import HELLO, PROOF, SealedReader, ServerHandshake, handshake_size
from drake_baxter.network.transport import TcpClient, TcpServer, TransportError, UdpEndpoint, open_endpoint

HOST = "127.0.0.1"


def command(sequence, side="right", session=1):
    return CommandMessage(
        sequence=sequence,
        stamp=sequence * 1e-3,
        session=session,
        arms={side: ArmCommand(np.full(7, 0.01 * (sequence % 100)))},
    )


def feedback(sequence, side="right"):
    return FeedbackMessage(
        sequence=sequence,
        stamp=sequence * 1e-2,
        session=3,
        arms={side: ArmFeedback(np.zeros(7), [0.0, 0.0, 1.0], 0.05, False)},
    )


def poll_until(endpoint, count, timeout_s=5.0, **filters):
    """Polls until ``count`` messages came (or the time is up); returns them."""
    got, deadline = [], time.monotonic() + timeout_s
    while len(got) < count and time.monotonic() < deadline:
        got.extend(endpoint.poll(**filters))
        time.sleep(0.001)
    return got


def wait_for(predicate, endpoint, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < deadline:
        endpoint.poll()
        time.sleep(0.002)
    return predicate()


def connect_pair(*endpoints, timeout_s=5.0):
    """Polls every endpoint until all hold a session (their handshakes run inside poll)."""
    deadline = time.monotonic() + timeout_s
    while not all(e.connected for e in endpoints) and time.monotonic() < deadline:
        for endpoint in endpoints:
            endpoint.poll()
        time.sleep(0.001)
    assert all(e.connected for e in endpoints), [e.last_error for e in endpoints]


@pytest.fixture
def tcp_pair():
    server = TcpServer(HOST, 0)
    client = TcpClient(*server.address)
    try:
        connect_pair(server, client)
        yield server, client
    finally:
        client.close()
        server.close()


def test_tcp_both_directions_in_order(tcp_pair):
    server, client = tcp_pair
    for n in range(50):
        assert client.send(encode(command(n)))
    for n in range(5):
        assert server.send(encode(feedback(n)))
    assert [m.sequence for m in poll_until(server, 50)] == list(range(50))
    assert [m.sequence for m in poll_until(client, 5)] == list(range(5))
    assert client.stats.frames_sent == 50 and server.stats.frames_received == 50
    assert server.stats.rejected == 0


def test_tcp_newest_wins_and_duplicates_are_counted(tcp_pair):
    server, client = tcp_pair
    for n in (1, 2, 2, 1, 5, 3):
        client.send(encode(command(n)))
    assert [m.sequence for m in poll_until(server, 3)] == [1, 2, 5]
    assert wait_for(lambda: server.stats.rejected == 3, server)
    assert server.stats.rejects == {"duplicate": 1, "out_of_order": 2}


def test_poll_picks_kind_and_side_and_keeps_the_rest(tcp_pair):
    server, client = tcp_pair
    client.send(encode(command(1, "right")))
    client.send(encode(command(1, "left")))
    assert [list(m.arms) for m in poll_until(server, 1, side="left")] == [["left"]]
    assert server.poll(kind="feedback") == []
    assert [list(m.arms) for m in server.poll(kind="command", side="right")] == [["right"]]
    assert server.poll() == []
    with pytest.raises(TransportError, match="kind"):
        server.poll(kind="commands")


def test_port_in_use_names_host_and_port():
    server = TcpServer(HOST, 0)
    try:
        port = server.address[1]
        with pytest.raises(TransportError, match=rf"cannot listen on 127\.0\.0\.1:{port}: address already in use"):
            TcpServer(HOST, port)
    finally:
        server.close()
    udp = UdpEndpoint(HOST, 0)
    try:
        port = udp.address[1]
        with pytest.raises(TransportError, match=rf"cannot bind UDP 127\.0\.0\.1:{port}: address already in use"):
            UdpEndpoint(HOST, port)
    finally:
        udp.close()


def free_port():
    with socket.socket() as probe:
        probe.bind((HOST, 0))
        return probe.getsockname()[1]


def test_connection_refused_is_reported_and_retried():
    port = free_port()
    client = TcpClient(HOST, port, reconnect_interval_s=0.05)
    try:
        assert not client.send(encode(command(1)))  # nobody there: not sent, counted, no exception
        assert client.stats.dropped_no_peer == 1
        with pytest.raises(TransportError, match=rf"connection to 127\.0\.0\.1:{port} refused"):
            client.wait_connected(0.3)
        # The server comes up later: the client gets in on its own.
        server = TcpServer(HOST, port)
        try:
            connect_pair(server, client)
            assert client.connected and client.last_error is None
        finally:
            server.close()
    finally:
        client.close()


def test_bad_addresses_are_clear_errors():
    with pytest.raises(TransportError, match="port"):
        TcpServer(HOST, 70000)
    with pytest.raises(TransportError, match="host"):
        TcpClient("", 5000)
    with pytest.raises(TransportError, match="port"):
        TcpClient(HOST, 0)
    with pytest.raises(TransportError, match="remote"):
        UdpEndpoint(HOST, 0, remote="127.0.0.1:5000")
    with pytest.raises(TransportError, match="transport"):
        open_endpoint("sctp", "server", HOST, 0)


def test_a_second_operator_is_turned_away(tcp_pair):
    server, client = tcp_pair
    intruder = socket.create_connection(server.address, timeout=5.0)
    try:
        assert wait_for(lambda: server.stats.refused_peers == 1, server)
        intruder.settimeout(5.0)
        answer = b"".join(iter(lambda: intruder.recv(4096), b""))  # then closed by the server
        assert answer.startswith(b"DBXH") and b"serving another operator" in answer
        client.send(encode(command(1)))
        assert [m.sequence for m in poll_until(server, 1)] == [1]  # the first operator is still served
    finally:
        intruder.close()


PEER = textwrap.dedent("""
    import os, sys, time
    import numpy as np
    from drake_baxter.network.protocol import ArmCommand, CommandMessage, encode
    from drake_baxter.network.transport import TcpClient, TcpServer
    role, port = sys.argv[1], int(sys.argv[2])
    if role == "client":
        endpoint = TcpClient("127.0.0.1", port)  # its handshake runs in poll, below
    else:
        endpoint = TcpServer("127.0.0.1", port)
    print("ready", flush=True)
    n, session = 0, int.from_bytes(os.urandom(4), "little")  # a new run, a new session
    deadline = time.monotonic() + 30.0  # killed long before; never outlives a stuck test
    while time.monotonic() < deadline:
        endpoint.poll()
        if endpoint.connected:  # from the session's start: its first frame is 0
            endpoint.send(encode(CommandMessage(sequence=n, stamp=n * 1e-3, session=session,
                                                arms={"right": ArmCommand(np.zeros(7))})))
            n += 1
        time.sleep(0.001)
""")


def start_peer(role, port):
    process = subprocess.Popen([sys.executable, "-c", PEER, role, str(port)], stdout=subprocess.PIPE, text=True)
    assert process.stdout.readline().strip() == "ready"
    return process


def stop(process):
    if process.poll() is None:
        process.kill()
    process.wait(timeout=10)
    process.stdout.close()


def test_operator_killed_then_another_one_served():
    server = TcpServer(HOST, 0)
    port = server.address[1]
    first = start_peer("client", port)
    try:
        assert len(poll_until(server, 10)) >= 10  # it sends without stopping: ten or more
        first.kill()  # no goodbye: SIGKILL
        first.wait(timeout=10)
        assert wait_for(lambda: server.stats.disconnections == 1, server)
        assert not server.connected
        second = start_peer("client", port)
        try:
            # Its sequence numbers start from 0 again, under a new session: accepted.
            got = poll_until(server, 10)
            assert server.stats.connections == 2
            assert [m.sequence for m in got[:10]] == list(range(10))
        finally:
            stop(second)
    finally:
        stop(first)
        server.close()


def test_robot_killed_then_client_reconnects():
    port = free_port()
    robot = start_peer("server", port)
    client = TcpClient(HOST, port, reconnect_interval_s=0.05)
    try:
        client.wait_connected(5.0)
        assert len(poll_until(client, 5)) >= 5
        robot.kill()
        robot.wait(timeout=10)
        assert wait_for(lambda: not client.connected, client)
        assert client.stats.disconnections == 1
        assert f"127.0.0.1:{port}" in client.last_error
        assert not client.send(encode(command(1)))  # not connected: refused quietly, counted
        restarted = TcpServer(HOST, port)  # SO_REUSEADDR: the port is free again at once
        try:
            connect_pair(restarted, client)
            assert client.stats.connections == 2
            client.send(encode(command(2)))
            assert [m.sequence for m in poll_until(restarted, 1)] == [2]
        finally:
            restarted.close()
    finally:
        stop(robot)
        client.close()


def test_backlog_drops_oldest_frames_when_the_peer_stops_reading():
    listener = socket.socket()
    listener.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # inherited by the accepted socket
    listener.bind((HOST, 0))
    listener.listen(1)
    client = TcpClient(*listener.getsockname(), max_backlog_bytes=8192, send_buffer_bytes=4096)
    try:
        peer, _ = listener.accept()
        peer.settimeout(5.0)
        # The robot's side of the handshake by hand, so that this peer can then stop reading.
        robot = ServerHandshake(client.security)
        for kind in (HELLO, PROOF):
            client.poll()
            record = b""
            while len(record) < handshake_size(kind):
                client.poll()
                record += peer.recv(handshake_size(kind) - len(record))
            peer.sendall(robot.receive(record))
        client.wait_connected(5.0)
        try:
            n = 0
            while client.stats.dropped_backlog == 0 and n < 100_000:  # bounded; kernel buffers fill first
                client.send(encode(command(n)))
                n += 1
            assert client.stats.dropped_backlog > 0
            assert n < 2000  # the small kernel buffers filled after a few dozen frames
            # Reading again gets whole frames only: the stream is never cut inside a frame.
            reader, got = SealedReader(robot.opener), []
            peer.settimeout(0.2)
            deadline = time.monotonic() + 10.0
            while time.monotonic() < deadline:
                client.poll()
                try:
                    data = peer.recv(65536)
                except TimeoutError:
                    break
                got.extend(reader.feed(data))
            assert got and not reader.rejects
            sequences = [m.sequence for m in got]
            assert sequences == sorted(sequences) and sequences[-1] == n - 1  # the newest made it
        finally:
            peer.close()
    finally:
        client.close()
        listener.close()


def test_poll_never_blocks():
    server = TcpServer(HOST, 0)
    client = TcpClient(HOST, free_port())
    udp = UdpEndpoint(HOST, 0)
    try:
        for endpoint in (server, client, udp):
            start = time.perf_counter()
            for _ in range(100):
                endpoint.poll()
            assert time.perf_counter() - start < 0.5
    finally:
        for endpoint in (server, client, udp):
            endpoint.close()


def test_udp_newest_wins_late_datagrams_dropped_and_only_the_session_peer_heard():
    """Over UDP the robot answers only the operator that completed the handshake; newest wins."""
    robot = UdpEndpoint(HOST, 0)
    operator = UdpEndpoint(HOST, 0, remote=robot.address)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        assert not robot.send(encode(feedback(0)))  # no operator yet: nowhere to send
        assert robot.peer is None and robot.last_received_at is None and operator.peer is None
        assert robot.last_received_stamp is None
        raw.sendto(b"DBXT junk", robot.address)
        raw.sendto(encode(command(1)), robot.address)  # a valid frame, but no handshake
        assert poll_until(robot, 1, timeout_s=0.2) == [] and robot.peer is None  # teaches nothing
        assert robot.stats.refusals["no_handshake"] == 2
        connect_pair(robot, operator)
        assert robot.peer == operator.address and operator.peer == robot.address
        before = time.monotonic()
        for n in (3, 1, 4, 4):
            operator.send(encode(command(n)))
        raw.sendto(encode(command(9)), robot.address)  # a stranger, once the session holds
        operator.send(encode(command(5)))
        assert [m.sequence for m in poll_until(robot, 3)] == [3, 4, 5]
        assert wait_for(lambda: robot.stats.refusals["stranger"] == 1, robot)
        assert robot.stats.rejects == {"out_of_order": 1, "duplicate": 1}
        assert before <= robot.last_received_at <= time.monotonic()
        # The newest accepted frame's stamp (5's): not the out-of-order 1's, nor the stranger's 9's.
        assert robot.last_received_stamp == command(5).stamp
        assert robot.send(encode(feedback(1)))
        assert [m.sequence for m in poll_until(operator, 1)] == [1]
    finally:
        raw.close()
        operator.close()
        robot.close()


def test_latency_tool_measures_both_directions(tmp_path):
    tool = Path(__file__).resolve().parents[1] / "tools" / "measure_link_latency.py"
    out = tmp_path / "latency.json"
    result = subprocess.run(
        [sys.executable, str(tool), "--transport", "udp", "--duration", "0.6", "--json", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert "round trip" in result.stdout
    (report,) = json.loads(out.read_text())
    assert report["rejected_frames"] == 0 and report["commands_sent"] >= 550
    for key in ("command_one_way_ms", "feedback_one_way_ms", "round_trip_ms", "command_to_echo_ms"):
        assert report[key]["n"] > 0 and 0.0 < report[key]["p50"] <= report[key]["p99"] < 100.0, key
    # Waiting for the next 100 Hz robot tick makes a command's latency longer than one round trip.
    assert report["command_to_echo_ms"]["p50"] > report["round_trip_ms"]["p50"]
