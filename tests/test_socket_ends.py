"""The two ends of the real link (stations/socket_ends.py): the NetworkLink's ports on each side, and
in one diagram over loopback TCP the robot's guard holds once commands stop arriving, the gripper with it."""

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_baxter.network.transport import TcpClient, TcpServer, UdpEndpoint, wait_for_sessions
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.scenario import load_scenario
from drake_baxter.stations.network import make_network_link
from drake_baxter.stations.robot import make_robot_station
from drake_baxter.stations.socket_ends import (
    command_send_rate_hz,
    connect_robot_link_end,
    held_gripper_command,
    make_operator_link_end,
    make_robot_link_end,
    operator_clock_phase,
    socket_robot_scenario,
)
from drake_baxter.stations.timing import plan_timing
from drake_baxter.systems.gripper_servo import finger_desired_state

SCENARIO = load_scenario(overlay="{duration_s: 2}")


def _ports(system, kind):
    count = system.num_input_ports() if kind == "input" else system.num_output_ports()
    get = system.get_input_port if kind == "input" else system.get_output_port
    return {get(i).get_name(): get(i).size() for i in range(count)}


def test_each_end_has_the_network_links_ports_of_its_side():
    timing = plan_timing(SCENARIO)
    network = make_network_link(SCENARIO, timing)
    with UdpEndpoint() as endpoint:
        operator_end = make_operator_link_end(SCENARIO, timing, endpoint)
        robot_end = make_robot_link_end(SCENARIO, timing, endpoint)
    inputs, outputs = _ports(network, "input"), _ports(network, "output")
    for side in ("right", "left"):
        operator_side = {f"{side}.q_command", f"{side}.gripper"}
        robot_side = {f"{side}.q_measured", f"{side}.collision_feedback"}
        assert all(_ports(operator_end, "input")[name] == inputs[name] for name in operator_side)
        assert all(_ports(robot_end, "input")[name] == inputs[name] for name in robot_side)
        for name in ("q_measured", "force_W", "distance", "contact"):
            assert _ports(operator_end, "output")[f"{side}.{name}"] == outputs[f"{side}.{name}"]
        for name in ("q_command", "gripper", "command_age"):
            assert _ports(robot_end, "output")[f"{side}.{name}"] == outputs[f"{side}.{name}"]
    assert set(_ports(operator_end, "input")) == {
        f"{side}.{name}" for side in ("right", "left") for name in ("q_command", "gripper")
    }
    assert set(_ports(robot_end, "input")) == {
        f"{side}.{name}" for side in ("right", "left") for name in ("q_measured", "collision_feedback")
    }


def test_schedules_follow_the_timing_plan():
    timing = plan_timing(SCENARIO)
    assert command_send_rate_hz(timing) == SCENARIO.robot.command_rate_hz  # thinned as the simulated link
    assert operator_clock_phase(timing) == (0.005, 0.01)  # half a robot command period
    lossy = plan_timing(
        load_scenario(overlay="{command_link: {loss_probability: 0.1}, feedback_link: {delay_s: 0.005}}")
    )
    assert command_send_rate_hz(lossy) == SCENARIO.planner_rate_hz  # every tick, the simulated link's draws
    # The guard's timeout is Baxter's own, from arrival: the modelled delay is not added to it.
    assert socket_robot_scenario(SCENARIO).command_link.delay_s == 0.0 and SCENARIO.command_link.delay_s == 0.01


@given(delivered=st.floats(0.0, 1.0) | st.just(float("nan")), hold=st.booleans(), closure=st.floats(0.0, 1.0))
def test_the_gripper_follows_the_delivered_command_and_a_hold_keeps_the_servos_own_closure(delivered, hold, closure):
    target = finger_desired_state(closure, 0.3)
    command = held_gripper_command(delivered, hold, target)
    expected = closure if hold or not np.isfinite(delivered) else delivered
    assert 0.0 <= command <= 1.0 and abs(command - expected) <= 1e-12


def test_commands_over_loopback_reach_the_guard_and_it_holds_when_they_stop():
    timing = plan_timing(SCENARIO)
    q_target = np.asarray(SCENARIO.arms[0].q0) + 0.05  # a small step the guard follows within its speed clamp
    server = TcpServer("127.0.0.1", 0)
    client = TcpClient(*server.address)
    try:
        wait_for_sessions(server, client)
        builder = DiagramBuilder()
        robot, plant, instances = make_robot_station(socket_robot_scenario(SCENARIO), timing)
        builder.AddSystem(robot)
        robot_end = builder.AddSystem(make_robot_link_end(SCENARIO, timing, server))
        operator_end = builder.AddSystem(make_operator_link_end(SCENARIO, timing, client))
        sides = [arm.side for arm in SCENARIO.arms]
        connect_robot_link_end(builder, robot_end, robot, sides)
        for arm in SCENARIO.arms:
            value = q_target if arm.side == "right" else np.asarray(arm.q0)
            source = builder.AddSystem(ConstantVectorSource(value))
            builder.Connect(source.get_output_port(), operator_end.GetInputPort(f"{arm.side}.q_command"))
            # Close the right gripper from the start: a full stroke takes GRIPPER_STROKE_TIME_S (1 s).
            close = builder.AddSystem(ConstantVectorSource([1.0 if arm.side == "right" else 0.0]))
            builder.Connect(close.get_output_port(), operator_end.GetInputPort(f"{arm.side}.gripper"))
        diagram = builder.Build()
        simulator = Simulator(diagram)
        context = simulator.get_mutable_context()
        for arm in SCENARIO.arms:
            plant.SetPositions(plant.GetMyMutableContextFromRoot(context), instances.arms[arm.side], arm.q0)
        simulator.set_target_realtime_rate(1.0)  # the sockets run in wall time
        simulator.Initialize()
        simulator.AdvanceTo(0.5)

        def read(system, port):
            return system.GetOutputPort(port).Eval(system.GetMyContextFromRoot(context))

        np.testing.assert_array_equal(read(robot_end, "right.q_command"), q_target)
        assert read(robot_end, "right.command_delivered")[0] >= 40
        assert read(robot_end, "right.command_age")[0] <= 0.02  # from arrival: at most a couple of ticks
        assert read(robot, "right.timed_out")[0] == 0.0
        np.testing.assert_allclose(read(robot, "right.desired_state")[:7], q_target, atol=1e-12)

        def closure(side):  # of the gripper servo's target, 0 open .. 1 closed
            return 1.0 - read(robot, f"{side}.gripper_desired_state")[0] / spec.FINGER_STROKE

        assert read(robot_end, "right.gripper")[0] == 1.0 and read(robot_end, "left.gripper")[0] == 0.0
        assert 0.3 < closure("right") < 0.6 and closure("left") == 0.0  # closing at the gripper's speed
        # The operator goes away: nothing arrives, the age grows on the robot's clock and the guard holds.
        client.close()
        delivered = read(robot_end, "right.command_delivered")[0]
        simulator.AdvanceTo(0.65)
        assert read(robot, "right.timed_out")[0] == 0.0
        simulator.AdvanceTo(0.9)
        assert read(robot_end, "right.command_delivered")[0] <= delivered + 1  # one may have been in flight
        assert read(robot_end, "right.command_age")[0] > SCENARIO.robot.command_timeout_s
        assert read(robot, "right.timed_out")[0] == 1.0
        # The stale command stops the gripper where it was, short of closed, and keeps it there.
        held = closure("right")
        assert 0.6 < held < 0.8 < 1.0
        simulator.AdvanceTo(1.1)
        assert closure("right") == held and read(robot_end, "right.gripper")[0] == 1.0
        fingers = read(robot, "right.gripper_state")
        assert abs(1.0 - fingers[0] / spec.FINGER_STROKE - held) < 0.05 and np.abs(fingers[2:]).max() < 0.01
    finally:
        client.close()
        server.close()
