"""fake-baxter is a Baxter to the Baxter SDK's own client library and example programs (issue 28).

One fake-baxter (diagrams/teleop_dual.yaml: both arms) on a private roscore serves every test; each
test runs a client process that imports the SDK's ``baxter_interface`` from
../shared/reference/baxter_sdk/src (tests/sdk_client.py: Limb, Gripper and Head are the SDK's files
unchanged; RobotEnable is robot_enable.py with its one Python 2 clause rewritten) and prints JSON.
Where the SDK's program cannot run under Python 3 (ik_service_client.py: print statements), the
client speaks the same service with the same poses, citing the file. The forward kinematics that
judge the endpoint and the IK answers are Drake's, of our plant (independent of the DH chain the
fake computes with). Skips, saying so, where roscore or the SDK is absent.
"""

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import sdk_client
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RigidTransform, RotationMatrix
from ros_nodes import FAKE_BAXTER_RAN, fake_seconds, node_on_private_roscore

from drake_baxter.robot import baxter_spec as spec

pytestmark = [pytest.mark.slow]

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "diagrams" / "teleop_dual.yaml"
#: What every client does first: a node, and the fake's joint states and endpoint states flowing
#: (the SDK's constructors wait only 1 s for them, baxter_dataflow/wait_for.py line 33).
PRELUDE = textwrap.dedent("""
    import json, os, sys, time
    import rospy
    from sensor_msgs.msg import JointState
    from baxter_core_msgs.msg import EndpointState
    import baxter_interface
    rospy.init_node("sdk_client", anonymous=True, disable_signals=True)
    rospy.wait_for_message("/robot/joint_states", JointState, timeout=30)
    for side in ("left", "right"):
        rospy.wait_for_message(f"/robot/limb/{side}/endpoint_state", EndpointState, timeout=30)
    def report(**values):
        print(json.dumps(values), flush=True)
""")
EPILOGUE = "\nrospy.signal_shutdown('done')\nos._exit(0)\n"


@contextlib.contextmanager
def running_fake(home: Path, scenario: Path, sim_time: bool = False, scenario_text: str | None = None):
    """(client environment, fake-baxter's log path, master URI) of a fake-baxter running ``scenario``
    (with ``scenario_text`` layered over it) on its own roscore, stopped (by id) at the end; with
    ``sim_time``, /use_sim_time is set first, so the fake publishes /clock and every client runs on the
    simulation's time."""
    if not sdk_client.available():
        pytest.skip(f"the Baxter SDK's client library is not at {sdk_client.SDK_SRC.resolve()}")

    def set_sim_time(env):
        subprocess.run(
            ["rosparam", "set", "/use_sim_time", "true"], env=env, check=True, timeout=30, capture_output=True
        )

    # --no-cameras: these tests time the SDK's motions, and the cameras' renders (tests/test_ros_cameras.py)
    # would take half a core of this machine from the fake's real-time pacing.
    argv = ["fake-baxter", "--scenario", str(scenario), "--duration", "600", "--no-cameras"]
    argv += ["--scenario-text", scenario_text] if scenario_text else []
    before = set_sim_time if sim_time else None
    with node_on_private_roscore(home, argv, ready=FAKE_BAXTER_RAN, before_start=before) as (env, log, uri):
        client_env = dict(env, PYTHONPATH=sdk_client.sdk_python_path(home / "sdk") + os.pathsep + str(ROOT))
        yield client_env, log, uri


@pytest.fixture(scope="module")
def fake(tmp_path_factory):
    """A fake-baxter of diagrams/teleop_dual.yaml (both arms) for the module's tests."""
    with running_fake(tmp_path_factory.mktemp("sdk_ros"), SCENARIO) as running:
        yield running


def behind_during(log: Path, lines_before: int) -> float:
    """The most fake-baxter fell behind real time [s] in the status lines it printed after the first
    ``lines_before`` lines of ``log`` (each line: the most in its simulated second)."""
    seconds = fake_seconds("\n".join(log.read_text().splitlines()[lines_before:]))
    return max((behind for _, behind in seconds), default=0.0)


def client(fake, code: str, timeout: float = 120.0) -> list[dict]:
    """Runs ``code`` after PRELUDE in a client process; the JSON lines it reported."""
    env, log, _ = fake
    result = subprocess.run(
        [sys.executable, "-c", PRELUDE + textwrap.dedent(code) + EPILOGUE],
        env=env,
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=timeout,
        check=False,
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-3000:] + log.read_text()[-1500:]
    return [json.loads(line) for line in result.stdout.splitlines() if line.startswith("{")]


def example(fake, name: str, *args, run_s: float | None = None, timeout: float = 120.0):
    """Runs the SDK's example program ``name`` as it is; with ``run_s``, Ctrl-C after that long (the
    examples that run until Ctrl-C). (return code, output); a program still running after ``timeout``
    gets SIGABRT, whose faulthandler dump of every thread's stack ends its output (a CI run saw the
    velocity wobbler hang after its Ctrl-C once in nine runs: the next one says where)."""
    env, _, _ = fake
    process = subprocess.Popen(
        [sys.executable, str(sdk_client.EXAMPLES / name), *args],
        env={**env, "PYTHONFAULTHANDLER": "1"},
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    try:
        if run_s is not None:
            try:
                process.wait(timeout=run_s)
            except subprocess.TimeoutExpired:
                process.send_signal(signal.SIGINT)
        try:
            output, _ = process.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            process.send_signal(signal.SIGABRT)
            output, _ = process.communicate(timeout=30)
            output += f"\n[test: still running {timeout:g} s on: SIGABRT, the stacks above]"
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate(timeout=10)
    return process.returncode, output


def plant_pose(side: str, angles: dict) -> np.ndarray:
    """X_BaseGripper of our Drake plant at the named joint angles (the independent reference)."""
    from pydrake.multibody.plant import MultibodyPlant

    from drake_baxter.robot.model import add_baxter

    plant = MultibodyPlant(0.0)
    add_baxter(plant)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    for name, value in angles.items():
        plant.GetJointByName(name).set_angle(context, value)
    return plant.GetFrameByName(f"{side}_gripper").CalcPose(context, plant.GetFrameByName("base")).GetAsMatrix4()


def fake_status(fake) -> str:
    return fake[1].read_text()


def test_the_sdks_limb_reads_the_joints_efforts_and_endpoint(fake):
    """Limb("right") starts, reads 7 angles near q0 with efforts, and an endpoint pose equal to Drake's FK of them."""
    [seen] = client(
        fake,
        """
        limb = baxter_interface.Limb("right")
        time.sleep(0.5)
        pose = limb.endpoint_pose()
        report(angles=limb.joint_angles(), efforts=limb.joint_efforts(), velocities=limb.joint_velocities(),
               p=list(pose["position"]), q_xyzw=list(pose["orientation"]), wrench=limb.endpoint_effort()["force"])
    """,
    )
    assert sorted(seen["angles"]) == sorted(seen["efforts"]) == sorted(spec.arm_joint_names("right"))
    assert all(np.isfinite(list(seen["efforts"].values())))
    X = plant_pose("right", seen["angles"])
    x, y, z, w = seen["q_xyzw"]
    # The endpoint message and the joint message are sampled on the same tick at rest: equal to 1e-6.
    np.testing.assert_allclose(seen["p"], X[:3, 3], atol=1e-5)
    R = RotationMatrix(Quaternion(w, x, y, z)).matrix()
    assert np.abs(R - X[:3, :3]).max() < 1e-4


def test_move_to_joint_positions_and_set_joint_velocities_move_the_arm(fake):
    """The SDK's move_to_joint_positions reaches its 0.5 degree threshold; set_joint_velocities moves w0 at the rate."""
    lines_before = len(fake[1].read_text().splitlines())
    [moved, spun] = client(
        fake,
        """
        limb = baxter_interface.Limb("right")
        start = limb.joint_angles()
        goal = dict(start, right_s0=start["right_s0"] + 0.3, right_e1=start["right_e1"] - 0.2)
        began = time.monotonic()
        efforts = []  # the largest |effort| seen at each of the SDK's checks while it moves
        limb.move_to_joint_positions(goal, timeout=20.0,
                                     test=lambda: efforts.append(max(map(abs, limb.joint_efforts().values()))))
        report(took_s=time.monotonic() - began, error=max(abs(limb.joint_angle(j) - goal[j]) for j in goal),
               effort=max(efforts))
        before = limb.joint_angle("right_w0")
        rate = rospy.Rate(100)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            limb.set_joint_velocities({"right_w0": 0.4})
            rate.sleep()
        after = limb.joint_angle("right_w0")
        time.sleep(2.0)  # no commands: the 0.2 s timeout leaves velocity mode and the arm holds
        stopped = limb.joint_angle("right_w0")
        time.sleep(1.0)
        report(moved=after - before, total=stopped - before, drift=limb.joint_angle("right_w0") - stopped)
        limb.exit_control_mode()
    """,
    )
    assert moved["error"] < 0.008726646 and moved["took_s"] < 20.0
    assert moved["effort"] > 0.1  # the joints' torques [N m] while they accelerate the arm (gravity is compensated)
    # 0.4 rad/s for 1 s of commands: the arm turns that way, then holds. The last command holds its rate
    # until the SDK's 0.2 s joint_command_timeout, as on Baxter, so it turns at most 0.4 x 1.2 rad of
    # simulated time. The client commands by the wall clock: a fake that was L behind real time when the
    # commands began and catches up runs up to L more simulated seconds in the window (a CI run turned
    # 0.50 rad against 0.49), so L, the most the fake fell behind meanwhile, widens the bound.
    late_s = behind_during(fake[1], lines_before)
    assert 0.02 < spun["moved"] <= spun["total"] + 0.01, spun
    assert spun["total"] <= 0.4 * (1.0 + 0.2 + late_s) + 0.01, (spun, late_s)
    assert abs(spun["drift"]) < 1e-3, spun


def test_the_sdks_gripper_calibrates_closes_and_opens(fake):
    """Gripper("right", versioned) is electric, passes the version check, calibrates, closes and opens (blocking)."""
    [seen] = client(
        fake,
        """
        gripper = baxter_interface.Gripper("right", True)
        calibrated = gripper.calibrate()
        closed = gripper.close(block=True)
        at_close = gripper.position()
        opened = gripper.open(block=True)
        at_open = gripper.position()
        time.sleep(1.0)  # the SDK returns within its dead zone; the fingers then stop at the end of the stroke
        report(type=gripper.type(), calibrated=calibrated, closed=closed, at_close=at_close, opened=opened,
               at_open=at_open, settled=gripper.position(), ready=gripper.ready(), missed=gripper.missed())
    """,
    )
    assert seen["type"] == "electric" and seen["calibrated"] and seen["closed"] and seen["opened"]
    assert seen["at_close"] < 5.0 and seen["at_open"] > 95.0  # within the SDK's dead zone, 5 %
    assert seen["settled"] > 99.0 and seen["ready"] and not seen["missed"]  # open: no grasp to miss


def test_the_sdks_head_pans_and_nods(fake):
    """Head().set_pan reaches the SDK's tolerance, and the state settles at the target; a nod shows and ends."""
    [seen] = client(
        fake,
        """
        head = baxter_interface.Head()
        head.set_pan(0.5, speed=1.0, timeout=10.0)
        reached = head.pan()
        time.sleep(1.5)
        settled = head.pan()
        head.command_nod()
        head.set_pan(0.0, speed=0.5, timeout=10.0)
        report(reached=reached, settled=settled, panning=head.panning(), back=head.pan())
    """,
    )
    assert abs(seen["reached"] - 0.5) <= 0.1396263401  # settings.HEAD_PAN_ANGLE_TOLERANCE
    assert abs(seen["settled"] - 0.5) < 0.01 and abs(seen["back"]) <= 0.1396263401


def test_robot_enable_disables_stops_resets_and_enables(fake):
    """RobotEnable: a disabled robot refuses joint commands and holds; stop needs reset; enable drives again."""
    [seen] = client(
        fake,
        """
        robot = baxter_interface.RobotEnable(True)
        limb = baxter_interface.Limb("left")
        robot.disable()
        start = limb.joint_angle("left_s0")
        for _ in range(100):
            limb.set_joint_positions(dict(limb.joint_angles(), left_s0=start + 0.3), raw=True)
            time.sleep(0.01)
        disabled_moved = limb.joint_angle("left_s0") - start
        robot.stop()
        stopped = robot.state().stopped
        robot.enable()  # the SDK resets a stopped robot first
        enabled = robot.state().enabled
        goal = dict(limb.joint_angles(), left_s0=start + 0.1)
        limb.move_to_joint_positions(goal, timeout=20.0)
        report(disabled_moved=disabled_moved, stopped=stopped, enabled=enabled,
               error=abs(limb.joint_angle("left_s0") - goal["left_s0"]))
    """,
    )
    assert abs(seen["disabled_moved"]) < 1e-3 and seen["stopped"] and seen["enabled"]
    assert seen["error"] < 0.008726646
    refused = [int(n) for n in re.findall(r"left: +\d+ commands \((\d+) refused\)", fake_status(fake))]
    assert refused and max(refused) >= 50  # the commands sent while disabled, refused and counted


def test_the_ik_service_answers_the_sdk_examples_poses(fake):
    """The IK service answers ik_service_client.py's poses with angles whose Drake FK meets them; bad frames are
    invalid."""
    answers = client(
        fake,
        """
        import struct
        from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion
        from std_msgs.msg import Header
        from baxter_core_msgs.srv import SolvePositionIK, SolvePositionIKRequest
        # The poses of the SDK's examples/scripts/ik_service_client.py (lines 58-90), asked as it asks.
        poses = {"left": ((0.657579481614, 0.851981417433, 0.0388352386502),
                          (-0.366894936773, 0.885980397775, 0.108155782462, 0.262162481772)),
                 "right": ((0.656982770038, -0.852598021641, 0.0388609422173),
                           (0.367048116303, 0.885911751787, -0.108908281936, 0.261868353356))}
        for side, (p, o) in poses.items():
            name = "ExternalTools/" + side + "/PositionKinematicsNode/IKService"
            rospy.wait_for_service(name, 5.0)
            service = rospy.ServiceProxy(name, SolvePositionIK)
            request = SolvePositionIKRequest()
            for frame in ("base", "world"):
                request.pose_stamp.append(PoseStamped(header=Header(stamp=rospy.Time.now(), frame_id=frame),
                                                      pose=Pose(position=Point(*p), orientation=Quaternion(*o))))
            response = service(request)
            seeds = struct.unpack("<%dB" % len(response.result_type), response.result_type)
            report(side=side, valid=list(response.isValid), seeds=list(seeds), p=p, xyzw=o,
                   joints=dict(zip(response.joints[0].name, response.joints[0].position)))
    """,
    )
    for answer in answers:
        assert answer["valid"] == [True, False] and answer["seeds"][0] in (1, 2, 3) and answer["seeds"][1] == 0
        X = plant_pose(answer["side"], answer["joints"])
        x, y, z, w = answer["xyzw"]
        target = RigidTransform(Quaternion(np.array([w, x, y, z]) / np.linalg.norm([w, x, y, z])), answer["p"])
        assert np.linalg.norm(X[:3, 3] - answer["p"]) < 2e-4  # our solver's 1e-4 m, to the plant's frame
        assert RotationMatrix(X[:3, :3]).InvertAndCompose(target.rotation()).ToAngleAxis().angle() < 2e-3
        limits = spec.arm_limits()
        q = np.array([answer["joints"][name] for name in spec.arm_joint_names(answer["side"])])
        assert np.all(q >= limits.lower) and np.all(q <= limits.upper)


def test_a_second_fake_baxter_on_the_master_is_refused_by_name(fake):
    """Another fake-baxter on the same master refuses to start, naming the robot already there (exit 1)."""
    env, _, uri = fake
    result = subprocess.run(
        [sys.executable, "-m", "drake_baxter.cli", "fake-baxter", "--scenario", str(SCENARIO), "--duration", "1"],
        env=dict(env, PYTHONPATH=str(ROOT)),
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert result.returncode == 1, result.stdout + result.stderr
    assert re.search(
        r"error: /drake_baxter_fake_baxter_\S+ already publishes /robot/state on " + re.escape(uri), result.stderr
    ), result.stderr


def test_head_wobbler_runs_unchanged(fake):
    """The SDK's head_wobbler.py runs as it is: enables, wobbles the head for its 10 s, and ends cleanly."""
    code, output = example(fake, "head_wobbler.py", timeout=90)
    assert code == 0 and "Wobbling" in output and "Done." in output, output[-2000:]


def test_joint_velocity_wobbler_runs_unchanged(fake):
    """The SDK's joint_velocity_wobbler.py runs as it is (velocity mode on both arms) until Ctrl-C, then ends
    cleanly."""
    code, output = example(fake, "joint_velocity_wobbler.py", run_s=12.0, timeout=60)
    assert code == 0 and "Wobbling" in output and "Exiting example" in output, output[-8000:]


def test_joint_position_file_playback_runs_unchanged(fake, tmp_path):
    """The SDK's joint_position_file_playback.py plays a recording as it is: the arm follows it, the gripper closes."""
    from drake_baxter.scenario import load_scenario

    q0 = {arm.side: np.asarray(arm.q0) for arm in load_scenario(SCENARIO).arms}
    names = ["time"] + [n for side in ("left", "right") for n in (*spec.arm_joint_names(side), f"{side}_gripper")]
    rows = []
    for t in np.arange(0.0, 2.01, 0.05):  # right_s0 ramps 0.15 rad over 2 s; the right gripper closes at 1 s
        left, right = q0["left"], q0["right"] + np.array([0.075 * t, 0, 0, 0, 0, 0, 0])
        rows.append([t, *left, 100.0, *right, 100.0 if t < 1.0 else 0.0])
    recording = tmp_path / "recording.csv"
    recording.write_text("\n".join([",".join(names)] + [",".join(f"{v:.6f}" for v in row) for row in rows]) + "\n")
    code, output = example(fake, "joint_position_file_playback.py", "-f", str(recording), timeout=120)
    assert code == 0 and "Record 41 of 41" in output and "Exiting example" in output, output[-2000:]
    [seen] = client(
        fake,
        """
        limb, gripper = baxter_interface.Limb("right"), baxter_interface.Gripper("right")
        time.sleep(1.0)
        report(s0=limb.joint_angle("right_s0"), gripper=gripper.position())
    """,
    )
    assert abs(seen["s0"] - (q0["right"][0] + 0.15)) < 0.02 and seen["gripper"] < 10.0, seen


def test_the_sdks_gripper_closes_on_a_bottle_and_holds_it_up(tmp_path):
    """In task_grip_bottle, the SDK's Limb (through the IK service) straddles the bottle, its Gripper closes on it
    (blocking, "gripping"), the fingers stay apart by the bottle through a lift, and open again."""
    with running_fake(tmp_path, ROOT / "diagrams" / "task_grip_bottle.yaml") as bottle_fake:
        seen = client(
            bottle_fake,
            """
            from geometry_msgs.msg import Point, Pose, PoseStamped, Quaternion
            from std_msgs.msg import Header
            from baxter_core_msgs.srv import SolvePositionIK, SolvePositionIKRequest
            limb, gripper = baxter_interface.Limb("right"), baxter_interface.Gripper("right", True)
            ik = rospy.ServiceProxy("ExternalTools/right/PositionKinematicsNode/IKService", SolvePositionIK)
            def move_to(z):  # the gripper pointing down over the white bottle (at x 0.65, y -0.35; top z 0.1)
                request = SolvePositionIKRequest()
                request.pose_stamp.append(PoseStamped(header=Header(frame_id="base"), pose=Pose(
                    position=Point(0.65, -0.35, z), orientation=Quaternion(0.0, 1.0, 0.0, 0.0))))
                answer = ik(request)
                limb.move_to_joint_positions(dict(zip(answer.joints[0].name, answer.joints[0].position)), timeout=20)
                return answer.isValid[0]
            gripper.open(block=True)
            above, around = move_to(0.30), move_to(0.20)  # the fingertips reach 0.13 m below the gripper frame
            closed = gripper.close(block=True, timeout=5.0)
            report(valid=[above, around], closed=closed, position=gripper.position(), gripping=gripper.gripping())
            move_to(0.30)
            time.sleep(0.5)
            report(lifted=gripper.position())
            report(opened=gripper.open(block=True), position=gripper.position())
        """,
            timeout=240,
        )
    grasp, lifted, opened = seen
    assert grasp["valid"] == [True, True] and grasp["closed"] and grasp["gripping"], seen
    # The bottle (4 cm across) keeps the fingers (4.17 cm apart open) near 80 % open: not 0, not 100.
    assert 50.0 < grasp["position"] < 95.0 and abs(lifted["lifted"] - grasp["position"]) < 5.0, seen
    assert opened["opened"] and opened["position"] > 95.0, seen


def test_the_wrist_range_sensors_publish_as_baxters_do(fake):
    """/robot/range/{side}_hand_range/state arrives as ROS's own sensor_msgs/Range (so its md5 is the standard's),
    infrared, in the hand_range frame, with the sensor's limits and the held arm's ray reading."""
    from drake_baxter.scenario import load_scenario
    from drake_baxter.stations.robot import held_robot_station

    seen = client(
        fake,
        """
        from sensor_msgs.msg import Range
        for side in ("left", "right"):
            m = rospy.wait_for_message(f"/robot/range/{side}_hand_range/state", Range, timeout=30)
            report(side=side, frame=m.header.frame_id, kind=m.radiation_type, low=m.min_range, high=m.max_range,
                   reading=repr(m.range), stamp=m.header.stamp.to_sec())
    """,
    )
    scenario = load_scenario(SCENARIO)
    _, station, context = held_robot_station(scenario)
    expected = {
        arm.side: station.GetOutputPort(f"{arm.side}.ir_range").Eval(station.GetMyContextFromRoot(context))[0]
        for arm in scenario.arms
    }
    assert {message["side"] for message in seen} == {"left", "right"}
    for message in seen:
        assert message["frame"] == f"{message['side']}_hand_range" and message["kind"] == 1  # Range.INFRARED
        assert (message["low"], message["high"]) == (pytest.approx(0.004), pytest.approx(0.4))
        reading = float(message["reading"])
        assert reading == pytest.approx(expected[message["side"]], abs=1e-4) or reading == expected[message["side"]]
        assert message["stamp"] > 0.0


#: What a client reports of the held right arm: its angles in N consecutive /robot/joint_states [rad].
HELD_ANGLES = """
    from sensor_msgs.msg import JointState
    names = [f"right_{joint}" for joint in ("s0", "s1", "e0", "e1", "w0", "w1", "w2")]
    rows = []
    while len(rows) < 60:
        m = rospy.wait_for_message("/robot/joint_states", JointState, timeout=30)
        rows.append([m.position[m.name.index(n)] for n in names])
    report(rows=rows)
"""


def test_joint_states_publish_the_sensed_angles_with_rethink_spec(tmp_path):
    """A real Baxter publishes what its encoders measure. The held right arm of diagrams/teleop_dual.yaml,
    in 60 consecutive /robot/joint_states: exact (a fresh fake: the module's has been moved by other tests),
    the same angles in every message; with robot.joint_sensing: rethink_spec (a second fresh fake), each
    joint scatters about the exact fake's angles as the specification's +-0.10 deg uniform error does
    (standard deviation 0.10 / sqrt 3 = 0.058 deg; no joint of the held pose is within 0.1 rad of a limit),
    never beyond it."""
    (tmp_path / "exact").mkdir()
    (tmp_path / "sensed").mkdir()
    with running_fake(tmp_path / "exact", SCENARIO) as exact_fake:
        [exact] = client(exact_fake, HELD_ANGLES)
    sensing = "{robot: {joint_sensing: rethink_spec}}"
    with running_fake(tmp_path / "sensed", SCENARIO, scenario_text=sensing) as sensed_fake:
        [sensed] = client(sensed_fake, HELD_ANGLES)
    exact, sensed = np.degrees(exact["rows"]), np.degrees(sensed["rows"])
    assert np.ptp(exact, axis=0).max() < 1e-3  # the plant's angles of an arm at rest [deg]
    errors = sensed - exact.mean(axis=0)  # against the plant's angles, from the other fake
    assert np.abs(errors).max() <= 0.10 + 0.005, errors
    assert np.all((0.035 < errors.std(axis=0)) & (errors.std(axis=0) < 0.08)), errors.std(axis=0)
    assert np.abs(errors.mean(axis=0)).max() < 0.04  # 5 standard errors of the mean of 60 draws
    assert np.all(np.any(np.diff(sensed, axis=0) != 0.0, axis=1))  # a new draw in every message
