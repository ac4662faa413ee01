"""Our ROS message definitions hash like the reference's; genpy's classes round-trip; ROS input checks.

The md5 comparison reads the Baxter SDK's and the Omni driver's own .msg files from
../shared/reference and skips, saying so, where that folder is absent."""

import io
import math
import random
import sys
from pathlib import Path

import numpy as np
import pytest

from drake_baxter.ros import messages

REFERENCE = Path(__file__).resolve().parents[1] / ".." / "shared" / "reference"
REFERENCE_MSG = {
    "baxter_core_msgs": REFERENCE / "baxter_common" / "baxter_core_msgs" / "msg",
    "omni_msgs": REFERENCE / "omni_msgs" / "msg",
}
# Published md5sums of the standard types (the same in every ROS 1 distribution since Groovy).
KNOWN_MD5 = {
    "std_msgs/Header": "2176decaecbce78abc3b96ef049fabed",
    "geometry_msgs/Vector3": "4a842b65f413084dc2b10fb484ea7f17",
    "geometry_msgs/Point": "4a842b65f413084dc2b10fb484ea7f17",
    "geometry_msgs/Quaternion": "a779879fadf0160734f906b8c19c7004",
    "geometry_msgs/Pose": "e45d45a5a1ce597b249e23fb30fc871f",
    "geometry_msgs/PoseStamped": "d3812c3cbc69362b77dc0b19b345f8f5",
    "geometry_msgs/Twist": "9f195f881246fdfa2798d1d3eebca84a",
    "geometry_msgs/Wrench": "4f539cf138b23283b520fd271b567936",
    "sensor_msgs/JointState": "3066dcd76a6cfaef579bd0f34173e9fd",
    # actionlib's, the trajectory's and control_msgs' (the release the Baxter SDK uses), as
    # published in ROS 1's generated code (e.g. rosserial's control_msgs headers)
    "actionlib_msgs/GoalID": "302881f31927c1df708a2dbab0e80ee8",
    "actionlib_msgs/GoalStatus": "d388f9b87b3c471f784434d671988d4a",
    "actionlib_msgs/GoalStatusArray": "8b2b82f13216d0a8ea88bd3af735e619",
    "trajectory_msgs/JointTrajectory": "65b4f94a94d1ed67169da35a02f33d3f",
    "trajectory_msgs/JointTrajectoryPoint": "f3cd1e1c4d320c79d6985c904ae5dcd3",
    "control_msgs/JointTolerance": "f544fe9c16cf04547e135dd6063ff5be",
    "control_msgs/FollowJointTrajectoryAction": "bc4f9b743838566551c0390c65f1a248",
    "control_msgs/FollowJointTrajectoryActionGoal": "cff5c1d533bf2f82dd0138d57f4304bb",
    "control_msgs/FollowJointTrajectoryActionResult": "c4fb3b000dc9da4fd99699380efcc5d9",
    "control_msgs/FollowJointTrajectoryActionFeedback": "d8920dc4eae9fc107e00999cce4be641",
    "control_msgs/FollowJointTrajectoryGoal": "69636787b6ecbde4d61d711979bc7ecb",
    "control_msgs/FollowJointTrajectoryResult": "493383b18409bfb604b4e26c676401d2",
    "control_msgs/FollowJointTrajectoryFeedback": "10817c60c2486ef6b33e97dcd87f4474",
}
REFERENCE_SRV = REFERENCE / "baxter_common" / "baxter_core_msgs" / "srv"


@pytest.fixture(scope="module")
def reference_path():
    if not all(folder.is_dir() for folder in REFERENCE_MSG.values()):
        pytest.skip(
            f"reference message definitions not found under {REFERENCE.resolve()} "
            "(only the project's CI machines have them)"
        )
    # The reference's packages, with our std_msgs and geometry_msgs for the types they use.
    return messages.search_path(overrides={package: [folder] for package, folder in REFERENCE_MSG.items()})


@pytest.fixture(scope="module")
def classes(tmp_path_factory):
    return messages.load_message_classes(tmp_path_factory.mktemp("ros_msgs"))


def test_we_define_the_messages_the_link_needs():
    assert set(messages.message_types(packages=("baxter_core_msgs", "omni_msgs"))) >= {
        "baxter_core_msgs/JointCommand",
        "baxter_core_msgs/EndEffectorCommand",
        "omni_msgs/OmniButtonEvent",
        "omni_msgs/OmniFeedback",
    }


def test_we_define_what_the_sdk_client_library_needs():
    """Every baxter_core_msgs type the SDK's Limb, Gripper, Head, RobotEnable and IK example use is ours."""
    assert set(messages.message_types(packages=("baxter_core_msgs",))) >= {
        "baxter_core_msgs/EndpointState",
        "baxter_core_msgs/AssemblyState",
        "baxter_core_msgs/EndEffectorProperties",
        "baxter_core_msgs/EndEffectorState",
        "baxter_core_msgs/HeadPanCommand",
        "baxter_core_msgs/HeadState",
    }
    assert messages.service_types() == ["baxter_core_msgs/SolvePositionIK"]


def test_service_md5sums_equal_the_reference_definitions(reference_path):
    """SolvePositionIK hashes like the reference's .srv (request and response)."""
    path = dict(reference_path, baxter_core_msgs=[*reference_path["baxter_core_msgs"], str(REFERENCE_SRV)])
    for srv_type in messages.service_types():
        assert messages.service_md5sum(srv_type, path) == messages.service_md5sum(srv_type), srv_type


def test_md5sums_equal_the_reference_definitions(reference_path):
    ours = messages.md5sums(packages=("baxter_core_msgs", "omni_msgs"))
    assert len(ours) >= 4
    for msg_type, md5 in ours.items():
        assert messages.md5sum(msg_type, reference_path) == md5, msg_type


def test_every_reference_message_we_copy_has_the_same_fields_and_constants(reference_path):
    # Beyond the md5: the parsed field and constant lists are equal too, so a failure says what differs.
    messages.ensure_ros_python()
    from genmsg.msg_loader import MsgContext, load_msg_by_type

    for msg_type in messages.message_types(packages=("baxter_core_msgs", "omni_msgs")):
        theirs = load_msg_by_type(MsgContext.create_default(), msg_type, reference_path)
        ours = load_msg_by_type(MsgContext.create_default(), msg_type, messages.search_path())
        assert list(zip(ours.types, ours.names)) == list(zip(theirs.types, theirs.names)), msg_type
        assert [(c.type, c.name, c.val_text) for c in ours.constants] == [
            (c.type, c.name, c.val_text) for c in theirs.constants
        ], msg_type


def test_standard_types_hash_as_published():
    """Our std, geometry, sensor, actionlib, trajectory and control_msgs definitions hash as ROS 1 publishes them."""
    for msg_type, md5 in KNOWN_MD5.items():
        assert messages.md5sum(msg_type) == md5, msg_type


def test_an_action_expands_into_its_seven_messages_and_a_malformed_one_is_refused():
    """FollowJointTrajectory.action gives genaction's seven messages; an action without three parts is refused."""
    assert set(messages.message_types(packages=("control_msgs",))) == {
        "control_msgs/JointTolerance",
        *(
            f"control_msgs/FollowJointTrajectory{part}"
            for part in ("Action", "ActionGoal", "ActionResult", "ActionFeedback", "Goal", "Result", "Feedback")
        ),
    }
    assert messages.action_types() == ["control_msgs/FollowJointTrajectory"]
    with pytest.raises(messages.RosMessageError, match="bad_definition: action Broken has 2 parts"):
        messages.expand_action("Broken", "int32 a\n---\nint32 b\n")


def test_installed_ros_classes_hash_like_our_definitions(classes):
    """Where Debian installs a package we define (actionlib_msgs, trajectory_msgs, std_msgs...), its classes carry
    our md5."""
    installed = [t for t in classes if "/usr/lib/python3" in sys.modules[classes[t].__module__].__file__]
    assert (
        any(t.startswith("trajectory_msgs/") for t in installed)
        or not Path("/usr/lib/python3/dist-packages/trajectory_msgs").is_dir()
    )
    for msg_type in installed:
        assert classes[msg_type]._md5sum == messages.md5sum(msg_type), msg_type


def test_a_changed_definition_changes_the_md5(tmp_path):
    # The check can fail: one renamed field, one changed constant, one changed type.
    for package in messages.PACKAGES:
        (tmp_path / package).mkdir()
        for source in (messages.MSG_ROOT / package).glob("*.msg"):
            (tmp_path / package / source.name).write_text(source.read_text())
    original = messages.md5sum("baxter_core_msgs/JointCommand", messages.search_path(tmp_path))
    target = tmp_path / "baxter_core_msgs" / "JointCommand.msg"
    text = target.read_text()
    for edit in (
        text.replace("names", "name"),
        text.replace("TORQUE_MODE=3", "TORQUE_MODE=5"),
        text.replace("int32 mode", "uint32 mode"),
    ):
        target.write_text(edit)
        assert messages.md5sum("baxter_core_msgs/JointCommand", messages.search_path(tmp_path)) != original
    target.write_text(text + "\nstring extra\n")
    assert messages.md5sum("baxter_core_msgs/JointCommand", messages.search_path(tmp_path)) != original
    target.write_text(text + "\n# only a comment\n")
    assert messages.md5sum("baxter_core_msgs/JointCommand", messages.search_path(tmp_path)) == original


def test_a_broken_definition_is_a_clear_error(tmp_path):
    (tmp_path / "omni_msgs").mkdir()
    (tmp_path / "omni_msgs" / "Broken.msg").write_text("int33 nonsense\n")
    with pytest.raises(messages.RosMessageError, match="omni_msgs/Broken"):
        messages.md5sum("omni_msgs/Broken", messages.search_path(tmp_path))


def test_generated_classes_carry_our_md5_and_live_in_the_cache(classes, tmp_path_factory):
    for msg_type, cls in classes.items():
        assert cls._type == msg_type
        assert cls._md5sum == messages.md5sum(msg_type)
    # Generated at run time into a cache, never into the package's own folders.
    generated = Path(sys.modules[classes["baxter_core_msgs/JointCommand"].__module__].__file__)
    assert generated.name == "_JointCommand.py" and messages.MSG_ROOT.parent not in generated.parents
    assert not list(messages.MSG_ROOT.parent.rglob("_JointCommand.py"))
    JointCommand = classes["baxter_core_msgs/JointCommand"]
    assert (JointCommand.POSITION_MODE, JointCommand.RAW_POSITION_MODE) == (1, 4)
    assert classes["baxter_core_msgs/EndEffectorCommand"].CMD_GRIP == "grip"
    assert classes["baxter_core_msgs/EndEffectorState"].POSITION_OPEN == 100.0


def test_generation_is_cached_by_content(tmp_path):
    first = messages.generate_python(tmp_path)
    stamp = (first / ".complete").stat().st_mtime_ns
    assert messages.generate_python(tmp_path) == first
    assert (first / ".complete").stat().st_mtime_ns == stamp
    assert (first / "omni_msgs" / "msg" / "_OmniFeedback.py").is_file()


def roundtrip(message):
    buffer = io.BytesIO()
    message.serialize(buffer)
    back = type(message)()
    back.deserialize(buffer.getvalue())
    return back, len(buffer.getvalue())


def test_generated_classes_round_trip(classes):
    rng = random.Random(5)
    JointCommand = classes["baxter_core_msgs/JointCommand"]
    command = JointCommand(
        mode=JointCommand.POSITION_MODE,
        command=[rng.uniform(-3, 3) for _ in range(7)],
        names=[f"right_{j}" for j in ("s0", "s1", "e0", "e1", "w0", "w1", "w2")],
    )
    back, size = roundtrip(command)
    assert back == command and list(back.command) == command.command
    # The wire layout: int32 mode, uint32 count + 7 float64, uint32 count + 7 length-prefixed strings.
    assert size == 4 + 4 + 56 + 4 + sum(4 + len(name) for name in command.names)

    Vector3 = classes["geometry_msgs/Vector3"]
    feedback = classes["omni_msgs/OmniFeedback"](force=Vector3(0.1, -0.2, 0.3), position=Vector3(1, 2, 3))
    assert roundtrip(feedback)[0] == feedback
    buttons = classes["omni_msgs/OmniButtonEvent"](grey_button=1, white_button=0)
    assert roundtrip(buttons) == (buttons, 8)
    state = classes["omni_msgs/OmniState"](locked=True, close_gripper=False)
    state.header.frame_id, state.pose.orientation.w, state.velocity.x = "omni", 1.0, 0.25
    assert roundtrip(state)[0] == state
    gripper = classes["baxter_core_msgs/EndEffectorCommand"](
        id=65538, command="go", args='{"position": 100.0}', sender="drake_baxter", sequence=3
    )
    assert roundtrip(gripper)[0] == gripper
    end_effector = classes["baxter_core_msgs/EndEffectorState"](id=65538, position=42.5, force=10.0, ready=1)
    assert roundtrip(end_effector)[0] == end_effector


def test_joint_command_helper():
    message = messages.joint_command("left", np.arange(7) * 0.1)
    assert message.names[0] == "left_s0" and message.mode == 1 and len(message.command) == 7
    with pytest.raises(messages.RosMessageError, match="non_finite"):
        messages.joint_command("left", [math.nan] * 7)
    with pytest.raises(messages.RosMessageError, match="wrong_count"):
        messages.joint_command("left", [0.0] * 6)
    assert messages.omni_feedback([0, 0, 0.5], [0.1, 0.2, 0.3]).force.z == 0.5


def test_malformed_ros_input_is_refused_and_counted(classes):
    JointCommand = classes["baxter_core_msgs/JointCommand"]
    names = [f"right_{j}" for j in ("s0", "s1", "e0", "e1", "w0", "w1", "w2")]
    guard = messages.RosInputGuard("right")
    ok = guard.joint_command(JointCommand(mode=1, command=list(range(7)), names=names[::-1]))
    np.testing.assert_array_equal(ok, np.arange(7)[::-1])  # picked by name, not by position
    bad = [
        JointCommand(mode=1, command=[0.0] * 6, names=names[:6]),  # 6 joints
        JointCommand(mode=1, command=[0.0] * 7, names=[n.replace("right", "left") for n in names]),
        JointCommand(mode=1, command=[0.0] * 7, names=names[:6] + ["right_s0"]),  # repeated
        JointCommand(mode=1, command=[0.0] * 6 + [math.nan], names=names),
        JointCommand(mode=1, command=[0.0] * 8, names=names),  # count mismatch
        JointCommand(mode=2, command=[0.0] * 7, names=names),
    ]  # velocity mode
    assert all(guard.joint_command(message) is None for message in bad)
    assert guard.rejects == {"wrong_count": 2, "bad_names": 2, "non_finite": 1, "bad_mode": 1}
    assert guard.accepted == 1

    messages.ensure_ros_python(("sensor_msgs",))
    from sensor_msgs.msg import JointState

    every = ["head_pan"] + [f"left_{n[6:]}" for n in names] + names
    state = JointState(name=every, position=[float(i) for i in range(15)])
    np.testing.assert_array_equal(guard.joint_state(state), np.arange(8, 15))
    assert guard.joint_state(JointState(name=every, position=[0.0] * 14)) is None
    assert guard.joint_state(JointState(name=every[:8], position=[0.0] * 8)) is None  # no right joints
    state.position[10] = math.inf
    assert guard.joint_state(state) is None

    buttons = classes["omni_msgs/OmniButtonEvent"]
    assert guard.buttons(buttons(grey_button=1, white_button=0)) == (True, False)
    assert guard.buttons(buttons(grey_button=2, white_button=0)) is None
    Vector3 = classes["geometry_msgs/Vector3"]
    assert guard.feedback_force(classes["omni_msgs/OmniFeedback"](force=Vector3(math.nan, 0, 0))) is None
    assert guard.rejects["bad_value"] == 1 and guard.rejects["non_finite"] == 3
