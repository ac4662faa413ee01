"""The ROS bridge's checks and conversions without a roscore: joint states (and the grippers' fingers)
picked by name and refused when malformed, stale or out of order; gripper commands as the Baxter SDK's
baxter_interface/gripper.py sends them, malformed ones refused; the Omni driver's frames and units
against the driver's own formulas; a stale or NaN pose never driving the arm; a dead master refused fast.

The references: the Omni driver's source (omni_common/src/omni_state.cpp) maps the OpenHaptics
device frame D to its published frame P as p_P = (x_D, -z_D, y_D) and its force feedback back as
F_D = (F_x, F_z, -F_y); both are written out here as the driver writes them, independently of
R_DP_DRIVER."""

import json
import math
import socket

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.math import RollPitchYaw, RotationMatrix
from pydrake.systems.analysis import Simulator

from drake_baxter.errors import ConfigurationError
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.ros import gripper_bridge, messages
from drake_baxter.ros.joint_bridge import JointStateFilter, robot_joint_names
from drake_baxter.ros.node import RosMasterError, check_master, master_uri
from drake_baxter.ros.omni import (
    MAX_REACH_M,
    R_DP_DRIVER,
    OmniRosConfig,
    OmniRosStylus,
    parse_prefixes,
    pose_in_device_frame,
)

messages.ensure_ros_python(("sensor_msgs", "geometry_msgs"))
import genpy  # noqa: E402  (Debian's, made importable above)
from geometry_msgs.msg import PoseStamped  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402


def joint_state(names, positions, velocities=(), stamp=0.0):
    message = JointState(name=list(names), position=list(positions), velocity=list(velocities))
    message.header.stamp = genpy.Time.from_sec(stamp)
    return message


class Clock:
    def __init__(self, now=1000.0):
        self.now = now

    def __call__(self):
        return self.now


@settings(max_examples=50)
@given(st.permutations(robot_joint_names()), st.lists(st.floats(-3, 3), min_size=20, max_size=20))
def test_joint_states_are_picked_by_name_in_any_order(names, values):
    clock = Clock()
    joint_filter = JointStateFilter(["right", "left"], max_age_s=0.2, clock=clock)
    joint_filter(joint_state(names, values, values, stamp=clock.now))
    _, value = joint_filter.latest.take()
    for side in ("right", "left"):
        expected = [values[names.index(name)] for name in spec.arm_joint_names(side)]
        np.testing.assert_array_equal(value[side][0], expected)
        np.testing.assert_array_equal(value[side][1], expected)  # velocities by name too
    assert joint_filter.rejected == 0


def test_malformed_stale_and_reordered_joint_states_are_refused_and_counted():
    clock = Clock()
    joint_filter = JointStateFilter(["right"], max_age_s=0.2, clock=clock)
    names = robot_joint_names()
    good = list(np.linspace(-1, 1, len(names)))
    joint_filter(joint_state(names, good, stamp=clock.now))
    count, first = joint_filter.latest.take()
    assert count == 1
    bad = [
        joint_state(names, good[:-1], stamp=clock.now + 0.01),  # count
        joint_state(names, good, good[:3], stamp=clock.now + 0.01),  # velocities
        joint_state([n for n in names if n != "right_w1"] + ["x"], good, stamp=clock.now + 0.01),  # names
        joint_state(names[:-1] + ["right_s0"], good, stamp=clock.now + 0.01),  # repeated
        joint_state(names, [math.nan if n == "right_e1" else g for n, g in zip(names, good)], stamp=clock.now + 0.01),
        joint_state(names, good, stamp=clock.now - 0.5),  # stale
        joint_state(names, good, stamp=clock.now + 0.5),  # from the future
        joint_state(names, good, stamp=clock.now),
    ]  # not newer
    for message in bad:
        joint_filter(message)
    assert joint_filter.latest.take() == (1, first)  # nothing forwarded
    assert joint_filter.rejects == {"wrong_count": 2, "bad_names": 2, "non_finite": 1, "stale": 2, "out_of_order": 1}
    # A NaN in a joint of an arm not driven is not ours to refuse.
    left_nan = [math.nan if n == "left_e1" else g for n, g in zip(names, good)]
    clock.now += 0.01
    joint_filter(joint_state(names, left_nan, stamp=clock.now))
    assert joint_filter.latest.take()[0] == 2


def test_velocity_falls_back_to_the_difference_of_stamped_positions():
    clock = Clock()
    joint_filter = JointStateFilter(["left"], max_age_s=0.2, clock=clock)
    names = robot_joint_names()
    q = np.zeros(len(names))
    joint_filter(joint_state(names, q, stamp=clock.now))
    np.testing.assert_array_equal(joint_filter.latest.take()[1]["left"][1], np.zeros(7))
    step = np.where([n.startswith("left_") for n in names], 0.01, 0.0)
    clock.now += 0.02
    joint_filter(joint_state(names, q + step, stamp=clock.now))
    # ROS stamps have 1 ns resolution: over 20 ms, a relative error up to 1e-7.
    np.testing.assert_allclose(joint_filter.latest.take()[1]["left"][1], np.full(7, 0.5), rtol=1e-7)


def pose(p, wxyz=(1.0, 0.0, 0.0, 0.0)):
    message = PoseStamped()
    message.pose.position.x, message.pose.position.y, message.pose.position.z = p
    (message.pose.orientation.w, message.pose.orientation.x, message.pose.orientation.y, message.pose.orientation.z) = (
        wxyz
    )
    return message


@settings(max_examples=50)
@given(st.lists(st.floats(-0.08, 0.08), min_size=3, max_size=3), st.lists(st.floats(-3, 3), min_size=3, max_size=3))
def test_driver_pose_maps_back_to_the_device_frame_as_the_driver_wrote_it(p_D, rpy):
    x, y, z = p_D
    p_P = (x, -z, y)  # omni_state.cpp: position = (T[3][0], -T[3][2], T[3][1])
    R_PS = RotationMatrix(RollPitchYaw(rpy))
    p, R = pose_in_device_frame(pose(p_P, R_PS.ToQuaternion().wxyz()), OmniRosConfig())
    np.testing.assert_allclose(p, p_D, atol=1e-15)
    np.testing.assert_allclose(R, R_DP_DRIVER @ R_PS.matrix(), atol=1e-12)
    # The force the driver renders, from what we publish (F_P = R_DP^T F_D): F_D = (F_x, F_z, -F_y).
    F_D = np.array([0.3, -0.2, 0.1]) + np.asarray(p_D)
    F_P = R_DP_DRIVER.T @ F_D
    np.testing.assert_allclose([F_P[0], F_P[2], -F_P[1]], F_D, atol=1e-15)


def test_units_and_garbage_poses_are_refused():
    config = OmniRosConfig()
    for message, reason in (
        (pose((0.0, math.nan, 0.0)), "non_finite"),
        (pose((0.0, 0.0, 0.0), (1, 1, 0, 0)), "bad_value"),
        (pose((45.0, 0.0, 0.0)), "out_of_reach"),
    ):  # 45 mm published as if metres
        with pytest.raises(messages.RosMessageError, match=reason):
            pose_in_device_frame(message, config)
    scaled = pose_in_device_frame(pose((45.0, 0.0, 0.0)), OmniRosConfig(position_scale=1e-3))[0]
    np.testing.assert_allclose(scaled, [0.045, 0.0, 0.0])
    assert MAX_REACH_M < 1.0  # a reading in millimetres of any real tip position exceeds it


@settings(max_examples=30)
@given(
    st.lists(st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-0.05, 0.05)), min_size=7, max_size=7),
    st.booleans(),
)
def test_nothing_non_finite_reaches_the_haptic_source(values, grey):
    clock = Clock()
    stylus = OmniRosStylus("right", OmniRosConfig(), stale_s=0.2, clock=clock)
    Buttons = messages.message_class("omni_msgs/OmniButtonEvent")
    stylus.on_pose(pose((0.01, 0.02, 0.03)))
    stylus.on_buttons(Buttons(grey_button=int(grey), white_button=0))
    stylus.on_pose(pose(values[:3], values[3:]))
    sample = stylus.sample(0.0)
    assert np.all(np.isfinite(sample.p_DS_D)) and np.all(np.isfinite(sample.R_DS))
    assert sample.button1 == grey


def test_a_stale_pose_releases_the_clutch_until_poses_flow_again(capsys):
    clock = Clock(0.0)
    stylus = OmniRosStylus("left", OmniRosConfig(), stale_s=0.2, clock=clock)
    assert not stylus.sample(0.0).button1  # nothing received yet: released, at the origin
    clock.now = 1.5
    assert not stylus.sample(1.5).button1
    assert "no pose from the left Omni on /left_device/phantom/pose" in capsys.readouterr().err
    clock.now = 0.0
    Buttons = messages.message_class("omni_msgs/OmniButtonEvent")
    stylus.on_buttons(Buttons(grey_button=1, white_button=1))
    stylus.on_pose(pose((0.01, 0.0, 0.0)))
    assert (stylus.sample(0.0).button1, stylus.sample(0.0).button2) == (True, True)
    clock.now += 0.2
    assert stylus.sample(0.2).button1  # exactly the timeout: still fresh
    clock.now += 0.01
    sample = stylus.sample(0.21)
    assert (sample.button1, sample.button2) == (False, False) and stylus.stale_episodes == 1
    np.testing.assert_allclose(sample.p_DS_D, [0.01, 0.0, 0.0])  # the last good pose, held
    stylus.on_pose(pose((0.02, 0.0, 0.0)))
    assert stylus.sample(0.3).button1  # the driver sends buttons on change only: the state holds
    assert "clutch released" in capsys.readouterr().err
    stylus.on_buttons(Buttons(grey_button=2, white_button=0))
    assert stylus.rejects == {"bad_value": 1}


def test_topic_prefixes():
    assert parse_prefixes("", ["right"]) == {"right": "/right_device/phantom"}
    assert parse_prefixes("left=/l/phantom", ["right", "left"]) == {
        "right": "/right_device/phantom",
        "left": "/l/phantom",
    }
    for bad in ("right", "middle=/x", "right=x/phantom", "right=/x/"):
        with pytest.raises(ConfigurationError, match="--omni-topics"):
            parse_prefixes(bad, ["right"])


def test_a_dead_master_is_a_clear_error():
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]  # closed again: nothing listens there
    with pytest.raises(RosMasterError, match=f"no ROS master answers at http://127.0.0.1:{port}"):
        check_master(f"http://127.0.0.1:{port}", timeout_s=1.0)
    with pytest.raises(RosMasterError, match="expected http://HOST:PORT"):
        master_uri("127.0.0.1:11311")


def end_effector_command(command, args=""):
    return messages.message_class("baxter_core_msgs/EndEffectorCommand")(id=65538, command=command, args=args)


def test_gripper_commands_follow_the_sdks_conventions_and_malformed_ones_are_refused_and_counted():
    # baxter_interface/gripper.py: close() is command_position(0.0), open() is 100.0: "go" with JSON args.
    assert gripper_bridge.position_percent(1.0) == 0.0 and gripper_bridge.position_percent(0.0) == 100.0
    sent = gripper_bridge.end_effector_command("go", 3, gripper_bridge.position_percent(0.25))
    assert (sent.command, json.loads(sent.args), sent.sequence) == ("go", {"position": 75.0}, 3)
    assert sent.command == sent.CMD_GO and gripper_bridge.end_effector_command("stop", 4).command == sent.CMD_STOP
    inbox = gripper_bridge.EndEffectorInbox("right")
    inbox(sent)
    assert inbox.latest.take() == (1, ("go", 75.0))
    for message in (
        end_effector_command("go", "{position: 20"),  # not JSON
        end_effector_command("go", '{"position": NaN}'),  # Python's json reads NaN
        end_effector_command("go", '{"position": Infinity}'),
        end_effector_command("go", '{"position": 120.0}'),
        end_effector_command("go", '{"position": "50"}'),
        end_effector_command("go", "[50]"),
        end_effector_command("go"),
        end_effector_command("squeeze", '{"position": 0.0}'),
    ):
        inbox(message)
    inbox(end_effector_command("configure", '{"velocity": 50.0}'))  # an SDK client's set-up: taken, ignored
    assert inbox.latest.take() == (1, ("go", 75.0))  # nothing refused or ignored forwarded
    assert dict(inbox.rejects) == {"bad_args": 4, "non_finite": 2, "out_of_range": 1, "bad_command": 1}
    inbox(end_effector_command("stop"))
    assert inbox.latest.take() == (2, ("stop", None))


def test_the_fingers_are_picked_from_the_joint_states_by_their_official_names():
    clock = Clock()
    joint_filter = JointStateFilter(["right", "left"], max_age_s=0.2, clock=clock)
    names = robot_joint_names()
    assert {
        "r_gripper_l_finger_joint",
        "r_gripper_r_finger_joint",
        "l_gripper_l_finger_joint",
        "l_gripper_r_finger_joint",
    } <= set(names)
    values = list(np.linspace(-0.02, 0.02, len(names)))
    joint_filter(joint_state(names, values, stamp=clock.now))
    fingers = joint_filter.latest_fingers.take()[1]
    for side in ("right", "left"):
        expected = [values[names.index(name)] for name in spec.finger_joint_names(side)]
        np.testing.assert_array_equal(fingers[side], expected + [0.0, 0.0])
    # Without grippers (no finger joints listed) the arms are still taken, the fingers not.
    arms_only = [n for n in names if "finger" not in n]
    clock.now += 0.01
    joint_filter(joint_state(arms_only, np.zeros(len(arms_only)), stamp=clock.now))
    assert joint_filter.latest.take()[0] == 2 and joint_filter.latest_fingers.take()[0] == 1


def test_the_gripper_publisher_sends_a_go_on_each_change_and_a_stop_on_the_hold():
    sent = []
    publisher = gripper_bridge.GripperCommandPublisher(
        ["right"], lambda side, message: sent.append(message), rate_hz=100.0
    )
    context = publisher.CreateDefaultContext()
    ports = {name: publisher.GetInputPort(f"right.{name}") for name in ("gripper", "timed_out", "command_delivered")}
    simulator = Simulator(publisher, context)

    def run(until, gripper, timed_out, delivered=1.0):
        for name, value in (("gripper", gripper), ("timed_out", timed_out), ("command_delivered", delivered)):
            ports[name].FixValue(context, [value])
        simulator.AdvanceTo(until)

    run(0.05, 1.0, 0.0, delivered=0.0)
    assert sent == []  # nothing before the first operator command
    run(0.10, 0.0, 0.0)
    run(0.20, 1.0, 0.0)
    run(0.30, 1.0, 1.0)  # the guard holds: one stop
    run(0.40, 1.0, 0.0)  # commands again: the position again
    assert [(m.command, m.args) for m in sent] == [
        ("go", '{"position": 100.0}'),
        ("go", '{"position": 0.0}'),
        ("stop", ""),
        ("go", '{"position": 0.0}'),
    ]
    assert [m.sequence for m in sent] == [0, 1, 2, 3]
    assert publisher.GetOutputPort("right.gripper_commands_published").Eval(context)[0] == 4
    np.testing.assert_allclose(publisher.GetOutputPort("right.gripper_desired_state").Eval(context), 0.0, atol=1e-15)
