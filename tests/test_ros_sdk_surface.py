"""The fake Baxter's SDK surface without ROS running: limb modes and settings, robot switches, the
gripper's calibration and parameters, the head, the IK solver; bad input refused and counted by reason."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drake_baxter.numerics.kinematics import BaxterArm
from drake_baxter.numerics.position_ik import (
    TOLERANCE_M,
    TOLERANCE_RAD,
    pose_error,
    solve_position_ik,
)
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.ros import messages
from drake_baxter.ros.gripper_bridge import EndEffectorInbox
from drake_baxter.ros.head_bridge import HeadInbox
from drake_baxter.ros.limb_bridge import DEFAULT_SPEED_RATIO, LimbInbox, step_set_point
from drake_baxter.ros.robot_state import RobotSwitches
from drake_baxter.systems.head_pan import step_pan

LIMITS = spec.arm_limits()
NAMES = spec.arm_joint_names("right")


class Data:
    def __init__(self, data):
        self.data = data


def command(mode, values, names=NAMES):
    return messages.message_class("baxter_core_msgs/JointCommand")(mode=mode, command=list(values), names=list(names))


def test_the_limb_takes_position_raw_and_velocity_modes_and_refuses_the_rest_by_name():
    """Modes 1, 2, 4 and joint subsets are taken; torque, unknown modes, other arms, NaN, a disabled robot refused."""
    enabled = [True]
    inbox = LimbInbox("right", lambda: enabled[0])
    inbox.command(command(messages.POSITION_MODE, np.arange(7) * 0.1))
    inbox.command(command(messages.VELOCITY_MODE, [0.5], ["right_w0"]))  # one joint, as joint_position_keyboard does
    inbox.command(command(messages.RAW_POSITION_MODE, [0.2, 0.1], ["right_e1", "right_s0"]))
    assert inbox.accepted == 3 and inbox.latest.take()[1] == (4, {3: 0.2, 0: 0.1})
    inbox.command(command(messages.TORQUE_MODE, np.zeros(7)))
    inbox.command(command(7, np.zeros(7)))
    inbox.command(command(1, np.zeros(7), spec.arm_joint_names("left")))
    inbox.command(command(1, [0.0, 0.0], ["right_s0", "right_s0"]))
    inbox.command(command(1, [math.nan], ["right_s0"]))
    inbox.command(command(1, [0.0, 1.0], ["right_s0"]))
    enabled[0] = False
    inbox.command(command(1, np.zeros(7)))
    assert inbox.rejects == {
        "torque_mode": 1,
        "bad_mode": 1,
        "bad_names": 2,
        "non_finite": 1,
        "wrong_count": 1,
        "disabled": 1,
    }
    assert inbox.latest.count == 3


def test_timeout_and_speed_ratio_settings_are_checked():
    """joint_command_timeout is taken in (0, 10] s; the speed ratio is clipped to [0, 1]; NaN refused."""
    inbox = LimbInbox("right")
    assert inbox.speed_ratio == DEFAULT_SPEED_RATIO
    inbox.set_timeout(Data(0.5))
    inbox.set_speed_ratio(Data(1.7))
    assert (inbox.timeout_s, inbox.speed_ratio) == (0.5, 1.0)
    for bad in (0.0, -1.0, 11.0, math.nan):
        inbox.set_timeout(Data(bad))
    inbox.set_speed_ratio(Data(math.inf))
    assert inbox.timeout_s == 0.5 and inbox.rejects == {"out_of_range": 3, "non_finite": 2}


@settings(max_examples=100, deadline=None)
@given(
    st.lists(st.floats(-4, 4), min_size=7, max_size=7),
    st.lists(st.floats(-10, 10), min_size=7, max_size=7),
    st.sampled_from([1, 2, 4]),
    st.floats(0, 1),
)
def test_a_set_point_step_stays_in_the_limits_and_at_the_modes_speed(q, target, mode, ratio):
    """Every mode's step ends inside the joint limits; position mode moves at most ratio x the speed limit."""
    q = np.clip(q, LIMITS.lower, LIMITS.upper)
    after = step_set_point(q, np.asarray(target), np.asarray(target), mode, ratio, 0.01, LIMITS)
    assert np.all(after >= LIMITS.lower) and np.all(after <= LIMITS.upper)
    bound = {1: ratio * LIMITS.velocity, 2: LIMITS.velocity, 4: np.full(7, np.inf)}[mode] * 0.01
    assert np.all(np.abs(after - q) <= bound + 1e-12)


def test_the_switches_follow_the_sdks_enable_reset_and_stop():
    """Disable and enable; a stop disables and blocks enabling until a reset; the AssemblyState says so."""
    switches = RobotSwitches()
    assert switches.enabled()
    switches.set_enable(Data(False))
    assert not switches.enabled() and not switches.message().enabled
    switches.stop(None)
    switches.set_enable(Data(True))
    state = switches.message()
    assert state.stopped and not state.enabled and state.estop_source != 0 and switches.rejects == {"stopped": 1}
    switches.reset(None)
    state = switches.message()
    assert (state.enabled, state.stopped, state.error, state.estop_button, state.estop_source) == (
        False,
        False,
        False,
        0,
        0,
    )
    switches.set_enable(Data(True))
    assert switches.enabled() and switches.message().ready


def gripper_command(command, args="", sequence=1):
    return messages.message_class("baxter_core_msgs/EndEffectorCommand")(
        id=65538, command=command, args=args, sender="test", sequence=sequence
    )


def test_the_gripper_calibrates_configures_and_refuses_bad_parameters():
    """clear_calibration blocks a "go" (refused, counted); calibrate allows it; configure checks names and ranges."""
    inbox = EndEffectorInbox("right")
    inbox(gripper_command("clear_calibration", sequence=1))
    inbox(gripper_command("go", '{"position": 0.0}', sequence=2))
    assert not inbox.report()[0] and inbox.rejects == {"uncalibrated": 1}
    inbox(gripper_command("calibrate", sequence=3))
    inbox(gripper_command("go", '{"position": 0.0}', sequence=4))
    assert inbox.report() == (True, 5.0, 0.0, ("test", 4))  # the newest accepted command is acknowledged
    inbox(
        gripper_command(
            "configure", '{"velocity": 50.0, "moving_force": 40.0, "holding_force": 30.0, "dead_zone": 2.0}', sequence=5
        )
    )
    assert inbox.parameters["dead_zone"] == 2.0
    for args in ('{"dead_zone": 101}', '{"squeeze": 1}', '{"velocity": NaN}', "[1]", "{"):
        inbox(gripper_command("configure", args))
    assert inbox.rejects == {"uncalibrated": 1, "out_of_range": 1, "bad_args": 3, "non_finite": 1}
    assert inbox.parameters["dead_zone"] == 2.0 and inbox.report()[3] == ("test", 5)


def head_command(target, ratio=1.0, request=1):
    return messages.message_class("baxter_core_msgs/HeadPanCommand")(
        target=target, speed_ratio=ratio, enable_pan_request=request
    )


def test_the_head_refuses_targets_past_its_limits_and_nods_for_a_moment():
    """Targets past the head_pan limits, ratios outside [0, 1], NaN and bad requests are refused; a nod ends."""
    now = [0.0]
    inbox = HeadInbox(-1.5, 1.5, clock=lambda: now[0])
    inbox.pan(head_command(0.5))
    for message in (head_command(1.6), head_command(0.1, 1.5), head_command(math.nan), head_command(0.1, 0.5, 3)):
        inbox.pan(message)
    assert inbox.latest.take()[1] == (0.5, 1.0) and inbox.rejects == {
        "out_of_range": 2,
        "non_finite": 1,
        "bad_value": 1,
    }
    inbox.pan(head_command(0.2, 1.0, 0))  # disables pan: not followed
    assert inbox.latest.count == 1 and not inbox.pan_enabled
    inbox.nod(Data(True))
    assert inbox.nodding()
    now[0] = 1.01
    assert not inbox.nodding()


@settings(max_examples=100, deadline=None)
@given(st.floats(-1.5, 1.5), st.floats(-10, 10), st.floats(-1, 2))
def test_the_head_set_point_stays_in_its_limits_at_its_speed(pan, target, ratio):
    """A head step ends inside the limits and moves at most the clipped ratio x the max speed x dt."""
    after = step_pan(pan, target, ratio, 2.0, 0.01, -1.5, 1.5)
    assert -1.5 <= after <= 1.5 and abs(after - pan) <= min(max(ratio, 0.0), 1.0) * 0.02 + 1e-12


@settings(max_examples=25, deadline=None)
@given(st.sampled_from(spec.SIDES), st.integers(0, 2**31))
def test_ik_meets_reachable_poses_inside_the_limits(side, seed):
    """For the pose of a random configuration, the solver from the neutral pose is valid and meets it inside the
    limits."""
    rng = np.random.default_rng(seed)
    arm = BaxterArm(side, tool="gripper")
    # Targets within 0.3 rad of the neutral pose, away from the limits: reachable from that seed.
    q_true = np.clip(
        np.array([0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0]) + rng.uniform(-0.3, 0.3, 7),
        LIMITS.lower + 0.05,
        LIMITS.upper - 0.05,
    )
    X = arm.fk(q_true)
    result = solve_position_ik(arm, X, [0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0])
    error, _ = pose_error(arm, result.q, X)
    assert result.valid and np.linalg.norm(error[:3]) <= TOLERANCE_M and np.linalg.norm(error[3:]) <= TOLERANCE_RAD
    assert np.all(result.q >= LIMITS.lower) and np.all(result.q <= LIMITS.upper)


def test_ik_of_an_unreachable_pose_is_invalid():
    """A pose 3 m away is answered invalid, never as a solution."""
    arm = BaxterArm("right", tool="gripper")
    X = np.eye(4)
    X[:3, 3] = [3.0, 0.0, 0.0]
    assert not solve_position_ik(arm, X, np.zeros(7)).valid


@pytest.mark.parametrize(
    "frame, values, reason",
    [
        ("world", (0.5, 0, 0, 1, 0, 0, 0), "bad_frame"),
        ("base", (math.nan, 0, 0, 1, 0, 0, 0), "non_finite"),
        ("base", (0.5, 0, 0, 0, 0, 0, 0), "bad_value"),
    ],
)
def test_ik_service_answers_bad_poses_invalid_and_counts_them(frame, values, reason):
    """A pose in another frame, non-finite or with a zero quaternion: invalid (RESULT_INVALID) and counted."""
    from drake_baxter.ros.ik_service import IkService

    messages.ensure_ros_python(("sensor_msgs", "geometry_msgs"))
    from geometry_msgs.msg import PoseStamped
    from sensor_msgs.msg import JointState

    SolvePositionIK = messages.service_class("baxter_core_msgs/SolvePositionIK")
    service = IkService(
        "right",
        lambda: np.zeros(7),
        SolvePositionIK._response_class,
        lambda names, position: JointState(name=names, position=position),
    )
    request = SolvePositionIK._request_class()
    pose = PoseStamped()
    pose.header.frame_id = frame
    (
        pose.pose.position.x,
        pose.pose.position.y,
        pose.pose.position.z,
        pose.pose.orientation.w,
        pose.pose.orientation.x,
        pose.pose.orientation.y,
        pose.pose.orientation.z,
    ) = values
    request.pose_stamp.append(pose)
    response = service(request)
    assert response.isValid == [False] and list(response.result_type) == [0] and service.rejects == {reason: 1}
