"""The Baxter SDK's joint trajectory and navigator examples run unchanged against fake-baxter; its efforts are Drake's.

One fake-baxter (diagrams/teleop_dual.yaml) on a private roscore with /use_sim_time set, so the fake
publishes /clock and the SDK's programs run on simulated time: their wall-clock-free waits (the
trajectory client waits 15 s for a 12 s trajectory) hold on a machine too busy for real time.
Clients are the SDK's own programs (../shared/reference/baxter_sdk/examples/scripts, unchanged, through
tests/sdk_client.py) or processes that speak actionlib to the server as the SDK's clients do. The
references: the examples' own positions and recordings, Drake's inverse dynamics of our model.
"""

import json
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import sdk_client
from test_ros_sdk import EPILOGUE, PRELUDE, ROOT, SCENARIO, client, example, running_fake

from drake_baxter.robot import baxter_spec as spec

pytestmark = [pytest.mark.slow]

#: The positions joint_trajectory_client.py sends the right arm to (its lines 130-133): p1 at 7 s, 0.75 p1
#: at 9 s, 1.25 p1 at 12 s.
CLIENT_P1_RIGHT = np.array([0.11, -0.62, 1.15, 1.32, -0.80, 1.27, -2.39])


@pytest.fixture(scope="module")
def fake(tmp_path_factory):
    """A fake-baxter of diagrams/teleop_dual.yaml on simulated time, for the module's tests."""
    with running_fake(tmp_path_factory.mktemp("sdk_traj"), SCENARIO, sim_time=True) as running:
        yield running


def background(fake, code: str) -> subprocess.Popen:
    """A client process running ``code`` after PRELUDE, its JSON lines to read when it ends."""
    env, _, _ = fake
    return subprocess.Popen(
        [sys.executable, "-c", PRELUDE + textwrap.dedent(code) + EPILOGUE],
        env=env,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def reports(process: subprocess.Popen, timeout: float = 120.0) -> list[dict]:
    out, err = process.communicate(timeout=timeout)
    assert process.returncode == 0, out[-2000:] + err[-3000:]
    return [json.loads(line) for line in out.splitlines() if line.startswith("{")]


RESULT_LISTENER = """
    from control_msgs.msg import FollowJointTrajectoryActionResult
    results = []
    for side in {sides!r}:
        rospy.Subscriber("/robot/limb/" + side + "/follow_joint_trajectory/result", FollowJointTrajectoryActionResult,
                         lambda m, side=side: results.append(dict(side=side, status=m.status.status,
                                                                   code=m.result.error_code,
                                                                   text=m.result.error_string)))
    report(listening=True)
    end = time.monotonic() + 240
    while len(results) < {count} and time.monotonic() < end:
        time.sleep(0.1)
    for result in results:
        report(**result)
"""


def listen_for_results(fake, sides, count) -> subprocess.Popen:
    listener = background(fake, RESULT_LISTENER.format(sides=tuple(sides), count=count))
    assert json.loads(listener.stdout.readline()) == {"listening": True}
    time.sleep(1.0)  # the subscriptions connect
    return listener


def test_joint_trajectory_client_runs_unchanged(fake):
    """joint_trajectory_client.py -l right: its goal succeeds (error_code 0) and the arm ends at its last point."""
    listener = listen_for_results(fake, ["right"], 1)
    code, output = example(fake, "joint_trajectory_client.py", "-l", "right", timeout=240)
    assert code == 0 and "Exiting - Joint Trajectory Action Test Complete" in output, output[-2000:]
    [result] = reports(listener)
    assert result["status"] == 3 and result["code"] == 0, result  # SUCCEEDED, SUCCESSFUL
    [seen] = client(
        fake,
        """
        limb = baxter_interface.Limb("right")
        report(q=[limb.joint_angle(name) for name in limb.joint_names()])
    """,
    )
    np.testing.assert_allclose(seen["q"], 1.25 * CLIENT_P1_RIGHT, atol=0.01)


def test_joint_trajectory_file_playback_runs_unchanged(fake, tmp_path):
    """joint_trajectory_file_playback.py plays a recording through both arms' servers: both succeed, the arms and
    the gripper end where the recording does."""
    from drake_baxter.scenario import load_scenario

    q0 = {arm.side: np.asarray(arm.q0) for arm in load_scenario(SCENARIO).arms}
    names = ["time"] + [n for side in ("left", "right") for n in (*spec.arm_joint_names(side), f"{side}_gripper")]
    rows = []
    for t in np.arange(0.0, 3.01, 0.1):  # s0 of each arm ramps 0.2 rad in 3 s; the right gripper closes at 1.5 s
        left = q0["left"] - np.array([0.2 * t / 3.0, 0, 0, 0, 0, 0, 0])
        right = q0["right"] + np.array([0.2 * t / 3.0, 0, 0, 0, 0, 0, 0])
        rows.append([t, *left, 100.0, *right, 100.0 if t < 1.5 else 0.0])
    recording = tmp_path / "recording.csv"
    recording.write_text("\n".join([",".join(names)] + [",".join(f"{v:.6f}" for v in row) for row in rows]) + "\n")
    listener = listen_for_results(fake, ["left", "right"], 2)
    code, output = example(fake, "joint_trajectory_file_playback.py", "-f", str(recording), timeout=240)
    assert code == 0 and "Playback loop 1 of 1" in output and "File Playback Complete" in output, output[-2000:]
    assert "Trajectory action failed" not in output, output[-2000:]
    assert sorted((r["side"], r["status"], r["code"]) for r in reports(listener)) == [("left", 3, 0), ("right", 3, 0)]
    [seen] = client(
        fake,
        """
        left, right = baxter_interface.Limb("left"), baxter_interface.Limb("right")
        gripper = baxter_interface.Gripper("right")
        time.sleep(0.5)
        report(left=left.joint_angle("left_s0"), right=right.joint_angle("right_s0"), gripper=gripper.position())
    """,
    )
    assert abs(seen["left"] - (q0["left"][0] - 0.2)) < 0.01 and abs(seen["right"] - (q0["right"][0] + 0.2)) < 0.01
    assert seen["gripper"] < 10.0, seen


def test_the_trajectory_server_refuses_aborts_preempts_and_reports(fake):
    """The server's result codes as the SDK's: INVALID_JOINTS, INVALID_GOAL, PATH_ and GOAL_TOLERANCE_VIOLATED, a
    preemption that stops the arm, and feedback whose error is desired minus actual."""
    seen = client(
        fake,
        """
        import actionlib
        from control_msgs.msg import FollowJointTrajectoryAction, FollowJointTrajectoryGoal, JointTolerance
        from trajectory_msgs.msg import JointTrajectoryPoint
        server = actionlib.SimpleActionClient("robot/limb/left/follow_joint_trajectory", FollowJointTrajectoryAction)
        assert server.wait_for_server(rospy.Duration(10.0))
        limb = baxter_interface.Limb("left")
        names = limb.joint_names()
        def goal(points, names=names, path=(), end=(), goal_time=0.0):
            g = FollowJointTrajectoryGoal()
            g.trajectory.joint_names = list(names)
            for q, t in points:
                g.trajectory.points.append(JointTrajectoryPoint(positions=list(q), time_from_start=rospy.Duration(t)))
            g.path_tolerance = [JointTolerance(name=n, position=p) for n, p in path]
            g.goal_tolerance = [JointTolerance(name=n, position=p) for n, p in end]
            g.goal_time_tolerance = rospy.Duration(goal_time)
            return g
        def run(g, feedback=None):
            server.send_goal(g, feedback_cb=feedback)
            server.wait_for_result(rospy.Duration(30.0))
            result = server.get_result()
            return dict(state=server.get_state(), code=result.error_code, text=result.error_string)
        q = [limb.joint_angle(n) for n in names]
        moved = list(q); moved[0] += 0.3
        report(case="right_names", **run(goal([(q, 1.0)], names=[n.replace("left", "right") for n in names])))
        report(case="backwards", **run(goal([(q, 1.0), (moved, 0.5)])))
        report(case="past_limit", **run(goal([(q[:3] + [3.0] + q[4:], 1.0)])))
        report(case="path", **run(goal([(q, 0.0), (moved, 1.0)], path=[("left_s0", 1e-4)])))
        q = [limb.joint_angle(n) for n in names]
        back = list(q); back[0] -= 0.3
        report(case="goal", **run(goal([(q, 0.0), (back, 0.3)], end=[("left_s0", 1e-3)], goal_time=0.01)))
        rospy.sleep(1.0)
        feedback = []
        def on_feedback(f):
            feedback.append(max(abs(d - a - e) for d, a, e in zip(f.desired.positions, f.actual.positions,
                                                                    f.error.positions)))
        q = [limb.joint_angle(n) for n in names]
        far = list(q); far[0] += 0.4
        server.send_goal(goal([(q, 0.0), (far, 8.0)]), feedback_cb=on_feedback)
        rospy.sleep(2.0)
        server.cancel_goal()
        server.wait_for_result(rospy.Duration(5.0))
        at_cancel = limb.joint_angle("left_s0")
        rospy.sleep(1.0)
        report(case="preempt", state=server.get_state(), moved=at_cancel - q[0], drift=limb.joint_angle("left_s0") -
               at_cancel, feedback=len(feedback), feedback_error=max(feedback))
        q = [limb.joint_angle(n) for n in names]
        mid = list(q); mid[0] = (q[0] + moved[0]) / 2.0
        report(case="ok", **run(goal([(q, 0.0), (mid, 1.5), (moved, 3.0)], end=[("left_s0", 0.05)])))
    """,
        timeout=240,
    )
    cases = {entry.pop("case"): entry for entry in seen}
    ABORTED, SUCCEEDED, PREEMPTED = 4, 3, 2
    assert cases["right_names"]["state"] == ABORTED and cases["right_names"]["code"] == -2, cases
    assert cases["backwards"]["code"] == -1 and "must not decrease" in cases["backwards"]["text"], cases
    assert cases["past_limit"]["code"] == -1 and "left_e1" in cases["past_limit"]["text"], cases
    assert cases["path"]["state"] == ABORTED and cases["path"]["code"] == -4, cases
    assert "left_s0" in cases["path"]["text"], cases
    assert cases["goal"]["state"] == ABORTED and cases["goal"]["code"] == -5, cases
    preempt = cases["preempt"]
    # 0.4 rad over 8 s, cancelled at 2 s: about 0.1 rad on the way, then held where it was.
    assert preempt["state"] == PREEMPTED and 0.02 < preempt["moved"] < 0.2 and abs(preempt["drift"]) < 2e-3, preempt
    assert preempt["feedback"] > 20 and preempt["feedback_error"] < 1e-12, preempt
    assert cases["ok"]["state"] == SUCCEEDED and cases["ok"]["code"] == 0, cases


def press(fake, navigator: str, *buttons_held) -> None:
    """Publishes on fake-baxter's navigator input what a finger does: each button pattern held 1 s."""
    client(
        fake,
        f"""
        from baxter_core_msgs.msg import NavigatorState
        pub = rospy.Publisher("/fake_baxter/navigators/{navigator}_navigator/buttons", NavigatorState, queue_size=10)
        rospy.sleep(1.0)
        for buttons in {list(buttons_held)!r} + [[False, False, False]]:
            end = time.monotonic() + 1.0
            while time.monotonic() < end:
                pub.publish(NavigatorState(buttons=buttons, wheel=0))
                time.sleep(0.05)
    """,
    )


def test_joint_position_waypoints_runs_unchanged(fake, tmp_path):
    """joint_position_waypoints.py -l right records two waypoints at two OK presses, and after the Rethink button
    plays them back: the arm passes through both."""
    env, _, _ = fake
    log = tmp_path / "waypoints.log"
    with open(log, "w") as out:
        program = subprocess.Popen(
            [sys.executable, str(sdk_client.EXAMPLES / "joint_position_waypoints.py"), "-l", "right", "-s", "1.0"],
            env=env,
            cwd=ROOT,
            stdout=out,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
    try:
        deadline = time.monotonic() + 120
        while "Press Navigator 'Rethink' button" not in log.read_text():
            assert program.poll() is None and time.monotonic() < deadline, log.read_text()[-2000:]
            time.sleep(0.2)
        waypoints = []
        for offset in (0.25, -0.25):  # move the arm (as a person would by hand), then press OK
            [seen] = client(
                fake,
                f"""
                limb = baxter_interface.Limb("right")
                goal = dict(limb.joint_angles())
                goal["right_s0"] += {offset}
                limb.move_to_joint_positions(goal, timeout=20.0)
                report(q=limb.joint_angles())
            """,
            )
            waypoints.append(seen["q"])
            press(fake, "right", [True, False, False])
        watcher = background(
            fake,
            """
            from sensor_msgs.msg import JointState
            # Every joint state, not a poll: the SDK's playback turns to the next waypoint on the first
            # state within its tolerance, and a poll at 50 Hz missed it by 0.1 mrad in a CI run.
            samples, end = [], rospy.get_time() + 10.0  # simulated seconds
            def sample(message):
                if "right_s0" in message.name:
                    samples.append(message.position[message.name.index("right_s0")])
            rospy.Subscriber("/robot/joint_states", JointState, sample, queue_size=1000)
            while rospy.get_time() < end:
                rospy.sleep(0.05)
            report(s0=list(samples))
        """,
        )
        press(fake, "right", [False, False, True])  # Rethink: recording ends, playback loops
        [watched] = reports(watcher, timeout=120)
        program.send_signal(signal.SIGINT)
        program.wait(timeout=30)
    finally:
        if program.poll() is None:
            program.kill()
            program.wait(timeout=10)
    output = log.read_text()
    assert output.count("Waypoint Recorded") == 2 and "Waypoint playback loop #1" in output, output[-2000:]
    s0 = np.array(watched["s0"])
    for waypoint in waypoints:  # the SDK's JOINT_ANGLE_TOLERANCE, 0.5 degrees, its move threshold
        assert np.min(np.abs(s0 - waypoint["right_s0"])) < 0.008726646, (waypoint["right_s0"], s0.min(), s0.max())


def test_joint_states_efforts_are_drakes_inverse_dynamics_at_rest(fake):
    """An arm held still reports as efforts the torques Drake's inverse dynamics of our model (gravity on) needs
    to hold it there, within the PD's residual."""
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.multibody.tree import MultibodyForces

    from drake_baxter.robot.model import add_baxter

    [seen] = client(
        fake,
        """
        rospy.sleep(3.0)  # the other tests' motions have settled
        m = rospy.wait_for_message("/robot/joint_states", JointState, timeout=10)
        report(names=list(m.name), q=list(m.position), v=list(m.velocity), effort=list(m.effort))
    """,
    )
    plant = MultibodyPlant(0.0)
    instances = add_baxter(plant, grippers=True)
    for instance in instances.all():
        plant.set_gravity_enabled(instance, True)
    plant.Finalize()
    context = plant.CreateDefaultContext()
    positions = plant.GetPositions(context)
    for name, q in zip(seen["names"], seen["q"]):
        if plant.HasJointNamed(name) and plant.GetJointByName(name).num_positions() == 1:
            positions[plant.GetJointByName(name).position_start()] = q
    plant.SetPositions(context, positions)
    forces = MultibodyForces(plant)
    plant.CalcForceElementsContribution(context, forces)  # gravity (Drake's inverse dynamics takes it as a force)
    tau = plant.CalcInverseDynamics(context, np.zeros(plant.num_velocities()), forces)
    effort = dict(zip(seen["names"], seen["effort"]))
    assert max(abs(v) for v in seen["v"]) < 1e-3  # at rest
    for side in spec.SIDES:
        names = spec.arm_joint_names(side)
        expected = np.array([tau[plant.GetJointByName(n).velocity_start()] for n in names])
        reported = np.array([effort[n] for n in names])
        assert np.abs(expected).max() > 5.0  # the arm's weight is felt [N m]
        np.testing.assert_allclose(reported, expected, atol=0.05)
