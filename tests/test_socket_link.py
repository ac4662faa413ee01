"""SocketLink over loopback: same ports as RateMismatchDelay, values arrive, age grows when the sender
stops, garbage and bad values are refused and counted, injected faults are reproducible."""

import math
import socket
import struct
import time
import zlib

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_baxter.errors import ConfigurationError
from drake_baxter.network.protocol import HEADER, MAGIC, ArmCommand, CommandMessage, encode
from drake_baxter.network.session import ACCEPT, CHALLENGE, ClientHandshake, handshake_size
from drake_baxter.network.transport import TcpClient, TcpServer, UdpEndpoint, wait_for_sessions
from drake_baxter.systems.rate_mismatch_delay import RateMismatchDelay, packet_uniforms
from drake_baxter.systems.socket_link import SocketLink, link_size

Q = np.array([0.1, -0.4, 0.2, 1.1, -0.3, 0.9, 0.05])
FEEDBACK = np.concatenate([Q, [0.2, -0.1, 0.7], [0.012], [1.0]])


def read(link, context, port):
    return link.GetOutputPort(port).Eval(link.GetMyContextFromRoot(context))


def diagram_with(link, value=None):
    """A diagram holding ``link``, its input fed a constant ``value`` if given."""
    builder = DiagramBuilder()
    builder.AddSystem(link)
    if value is not None:
        source = builder.AddSystem(ConstantVectorSource(np.asarray(value, dtype=float)))
        builder.Connect(source.get_output_port(), link.get_input_port())
    simulator = Simulator(builder.Build())
    simulator.Initialize()
    return simulator


@pytest.fixture
def tcp():
    server = TcpServer("127.0.0.1", 0)
    client = TcpClient(*server.address)
    try:
        wait_for_sessions(server, client)
        yield server, client
    finally:
        client.close()
        server.close()


def test_ports_are_those_of_rate_mismatch_delay():
    simulated = RateMismatchDelay(7, sender_rate_hz=100, receiver_rate_hz=100)
    with UdpEndpoint() as endpoint:
        real = SocketLink("command", "right", receiver=endpoint, receiver_rate_hz=100)
        for ports in ("input", "output"):
            get = (lambda s, i: s.get_input_port(i)) if ports == "input" else (lambda s, i: s.get_output_port(i))
            count = (lambda s: s.num_input_ports()) if ports == "input" else (lambda s: s.num_output_ports())
            assert count(real) == count(simulated)
            for i in range(count(real)):
                assert get(real, i).get_name() == get(simulated, i).get_name()
                assert get(real, i).size() == get(simulated, i).size()
    assert link_size("command") == 7 and link_size("command", True) == 8 and link_size("feedback") == 12


def test_one_diagram_the_real_link_stands_in_for_the_simulated_one(tcp):
    server, client = tcp
    links = {
        "simulated": RateMismatchDelay(
            7, sender_rate_hz=200, receiver_rate_hz=100, delay_s=0.005, initial_value=np.zeros(7)
        ),
        "real": SocketLink(
            "command",
            "right",
            sender=client,
            receiver=server,
            sender_rate_hz=200,
            receiver_rate_hz=100,
            initial_value=np.zeros(7),
        ),
    }
    for name, link in links.items():
        simulator = diagram_with(link, Q)  # the same wiring for both
        simulator.set_target_realtime_rate(1.0)  # the socket runs in wall time
        simulator.AdvanceTo(0.3)
        context = simulator.get_context()
        np.testing.assert_array_equal(read(link, context, "output"), Q, err_msg=name)
        assert 20 <= read(link, context, "delivered_count")[0] <= 31, name
        assert 0.0 <= read(link, context, "age")[0] <= 0.02, name  # stamp-based: within a couple of ticks
        assert read(link, context, "lost_count")[0] == 0 and read(link, context, "rejected_count")[0] == 0, name


def test_before_anything_arrives_the_initial_value_is_held_and_ages_from_zero():
    with UdpEndpoint() as endpoint:
        link = SocketLink("feedback", "right", receiver=endpoint, receiver_rate_hz=100, initial_value=FEEDBACK)
        simulator = diagram_with(link)
        simulator.AdvanceTo(0.125)
        context = simulator.get_context()
        np.testing.assert_array_equal(read(link, context, "output"), FEEDBACK)
        assert read(link, context, "age")[0] == pytest.approx(0.125)
        assert read(link, context, "delivered_count")[0] == 0


def test_two_diagrams_feedback_over_udp_then_the_sender_stops_and_age_grows():
    operator_end = UdpEndpoint("127.0.0.1", 0)
    robot_end = UdpEndpoint("127.0.0.1", 0, remote=operator_end.address)
    try:
        wait_for_sessions(operator_end, robot_end)
        sending = SocketLink("feedback", "left", sender=robot_end, sender_rate_hz=100)
        receiving = SocketLink(
            "feedback", "left", receiver=operator_end, receiver_rate_hz=100, initial_value=np.zeros(12)
        )
        robot, operator = diagram_with(sending, FEEDBACK), diagram_with(receiving)
        # The two simulators share one clock by being advanced in lockstep, 10 ms at a time.
        for k in range(1, 21):
            robot.AdvanceTo(0.01 * k)
            operator.AdvanceTo(0.01 * k)
        context = operator.get_context()
        np.testing.assert_array_equal(read(receiving, context, "output"), FEEDBACK)
        age_running = read(receiving, context, "age")[0]
        assert age_running <= 0.02 + 1e-9
        delivered = read(receiving, context, "delivered_count")[0]
        assert delivered >= 18
        # The robot stops sending: the value is held and its age grows with the operator's clock.
        operator.AdvanceTo(0.5)
        assert read(receiving, context, "delivered_count")[0] == delivered
        np.testing.assert_array_equal(read(receiving, context, "output"), FEEDBACK)
        assert read(receiving, context, "age")[0] == pytest.approx(age_running + 0.3, abs=1e-9)
    finally:
        robot_end.close()
        operator_end.close()


def crafted_command(sequence, values, session=5, flags=0x1):
    payload = struct.pack("<8d", *values)
    body = HEADER.pack(MAGIC, 1, 1, flags, len(payload), session, sequence, sequence * 0.01) + payload
    return body + struct.pack("<I", zlib.crc32(body))


def raw_operator(server):
    """A raw socket that did the operator's handshake by hand: (socket, sealer of its session)."""
    raw = socket.create_connection(server.address, timeout=5.0)
    handshake = ClientHandshake(server.security)
    raw.sendall(handshake.hello)
    for kind in (CHALLENGE, ACCEPT):
        record = b""
        while len(record) < handshake_size(kind):
            server.poll()
            raw.settimeout(0.01)
            try:
                record += raw.recv(handshake_size(kind) - len(record))
            except TimeoutError:
                pass
        raw.sendall(handshake.receive(record))
    wait_for_sessions(server)
    return raw, handshake.sealer


def test_garbage_and_bad_values_are_refused_and_counted_and_never_reach_the_output():
    server = TcpServer("127.0.0.1", 0)
    raw, sealer = raw_operator(server)
    try:
        link = SocketLink("command", "right", receiver=server, receiver_rate_hz=100, initial_value=np.zeros(7))
        simulator = diagram_with(link)
        good = CommandMessage(sequence=3, stamp=0.03, session=5, arms={"right": ArmCommand(Q)})
        forged = bytearray(sealer.seal(encode(good)))
        forged[40] ^= 1  # altered after sealing
        raw.sendall(
            sealer.seal(encode(good))
            + sealer.seal(crafted_command(4, [math.nan] + [0.0] * 7))  # NaN, valid CRC
            + sealer.seal(crafted_command(5, [100.0] + [0.0] * 7))  # past a full turn
            + sealer.seal(crafted_command(2, list(-Q) + [0.0]))  # older than the one accepted
            + sealer.seal(encode(good))  # duplicate
            + sealer.seal(encode(good)[:-1] + b"\0")  # bad CRC
            + bytes(forged)
        )
        time.sleep(0.05)
        simulator.AdvanceTo(0.02)
        context = simulator.get_context()
        np.testing.assert_array_equal(read(link, context, "output"), Q)
        assert read(link, context, "delivered_count")[0] == 1
        assert read(link, context, "rejected_count")[0] == 6  # NaN, range, order, dup, CRC, MAC
        assert server.stats.rejects == {
            "bad_mac": 1,
            "non_finite": 1,
            "out_of_range": 1,
            "out_of_order": 1,
            "duplicate": 1,
            "bad_crc": 1,
        }
    finally:
        raw.close()
        server.close()


def test_a_non_finite_input_is_not_sent(tcp):
    server, client = tcp
    link = SocketLink("command", "left", sender=client, sender_rate_hz=100)
    simulator = diagram_with(link, np.r_[Q[:6], np.nan])
    simulator.AdvanceTo(0.055)
    assert read(link, simulator.get_context(), "rejected_count")[0] == 6  # ticks at 0, 10, ..., 50 ms
    time.sleep(0.02)
    assert server.poll() == [] and client.stats.frames_sent == 0


def test_injected_loss_is_the_seeded_draw_and_reproducible():
    seed, probability, ticks = 11, 0.3, 40
    expected_lost = sum(packet_uniforms(seed, n)[0] < probability for n in range(ticks))
    sent_runs = []
    for _ in range(2):
        receiver = UdpEndpoint("127.0.0.1", 0)
        sender = UdpEndpoint("127.0.0.1", 0, remote=receiver.address)
        try:
            wait_for_sessions(receiver, sender)
            link = SocketLink(
                "command", "right", sender=sender, sender_rate_hz=100, loss_probability=probability, seed=seed
            )
            simulator = diagram_with(link, Q)
            simulator.AdvanceTo((ticks - 0.5) * 0.01)  # ticks 0 .. ticks - 1
            assert read(link, simulator.get_context(), "lost_count")[0] == expected_lost
            time.sleep(0.02)
            sent_runs.append([m.sequence for m in receiver.poll()])
        finally:
            sender.close()
            receiver.close()
    assert sent_runs[0] == sent_runs[1]
    assert sent_runs[0] == [n for n in range(ticks) if packet_uniforms(seed, n)[0] >= probability]


def test_injected_jitter_reorders_and_the_receiver_keeps_only_newer():
    receiver_end = UdpEndpoint("127.0.0.1", 0)
    sender_end = UdpEndpoint("127.0.0.1", 0, remote=receiver_end.address)
    try:
        wait_for_sessions(receiver_end, sender_end)
        link = SocketLink("command", "right", sender=sender_end, sender_rate_hz=100, jitter_s=0.05, seed=3)
        simulator = diagram_with(link, Q)
        simulator.AdvanceTo(1.0)
        time.sleep(0.02)
        accepted = [m.sequence for m in receiver_end.poll()]
        assert accepted == sorted(set(accepted)) and len(accepted) > 10
        # Every frame went out but those still waiting out their jitter (at most 5 ticks' worth);
        # the overtaken ones were dropped as out of order.
        sent = sender_end.stats.frames_sent
        assert 100 - 6 <= sent <= 100  # ticks 0 .. 99
        assert receiver_end.stats.rejects["out_of_order"] > 0
        assert receiver_end.stats.frames_received + receiver_end.stats.rejects["out_of_order"] == sent
    finally:
        sender_end.close()
        receiver_end.close()


def test_gripper_entry_travels_and_is_held_when_absent(tcp):
    server, client = tcp
    link = SocketLink("command", "right", receiver=server, receiver_rate_hz=100, with_gripper=True)
    simulator = diagram_with(link)
    client.send(encode(CommandMessage(sequence=1, stamp=0.0, arms={"right": ArmCommand(Q, 1.0)})))
    client.send(encode(CommandMessage(sequence=2, stamp=0.0, arms={"right": ArmCommand(-Q)})))
    time.sleep(0.05)
    simulator.AdvanceTo(0.0)
    np.testing.assert_array_equal(read(link, simulator.get_context(), "output"), np.r_[-Q, 1.0])


def test_configuration_errors():
    with UdpEndpoint() as endpoint:
        with pytest.raises(ConfigurationError, match="sender endpoint, a receiver endpoint"):
            SocketLink("command", "right")
        with pytest.raises(ConfigurationError, match="receiver_rate_hz"):
            SocketLink("command", "right", receiver=endpoint)
        with pytest.raises(ConfigurationError, match="kind"):
            SocketLink("commands", "right", receiver=endpoint, receiver_rate_hz=10)
        with pytest.raises(ConfigurationError, match="side"):
            SocketLink("command", "middle", receiver=endpoint, receiver_rate_hz=10)
        with pytest.raises(ConfigurationError, match="with_gripper"):
            SocketLink("feedback", "right", receiver=endpoint, receiver_rate_hz=10, with_gripper=True)
        with pytest.raises(ConfigurationError, match="initial_value"):
            SocketLink("feedback", "right", receiver=endpoint, receiver_rate_hz=10, initial_value=np.zeros(7))
        with pytest.raises(ConfigurationError, match="loss_probability"):
            SocketLink("command", "right", sender=endpoint, sender_rate_hz=10, loss_probability=1.0)
        with pytest.raises(ConfigurationError, match="Endpoint"):
            SocketLink("command", "right", sender=("127.0.0.1", 5000), sender_rate_hz=10)
