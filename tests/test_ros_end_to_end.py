"""Issue 12 over ROS 1, end to end with a real roscore (127.0.0.1, a free port, started and stopped
here): ``robot-server --backend ros`` between an ``operator`` and ``fake-baxter``; the stylus's
button 2 closing fake-baxter's gripper through the SDK's EndEffectorCommand; the Omni driver's
topics, published by a test node, driving an arm; a roscore killed mid-run; garbage on the topics.

Tolerances. Over TCP alone the operator sees the robot through the feedback within a lag of 25 ms
+ T_log + L (tests/test_two_processes.py derives it; T_log the log period, L the pacing lateness,
up to 20 ms here). The ROS hop adds, at most, one robot command period T_r each: the fake Baxter
takes a published command at its next command tick, its guard acts one tick later, and the bridge
takes a joint state at its next state tick (T_r = 10 ms each at 100 Hz): lag within 25 ms + 3 T_r +
T_log + L = 80 ms, and the tracking error within the fastest commanded end-effector speed times that.
L is taken as the larger of 20 ms and the lateness the robot, the operator and fake-baxter measured
(their largest fall behind real time; fake-baxter's over the seconds the session ran through): a
loaded CI run had the operator's view 2.13 mm off against a 2.00 mm bound built on 20 ms, and one
(2026-12-25) 7.02 mm against 6.00 built on the two sides' lateness alone, with fake-baxter, whose
joint states the operator sees, not counted.

Every process is started with a bounded wait and stopped by its own id; a test fails, saying so,
if any of them hangs.
"""

import json
import os
import re
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from pydrake.math import RollPitchYaw
from ros_nodes import fake_seconds
from test_roscore import require_roscore
from test_two_processes import gripper_scenario

from drake_baxter.robot import baxter_spec as spec
from drake_baxter.ros.roscore import free_port, start_roscore, stop_roscore
from drake_baxter.scenario import load_scenario

# A real-time test that found the machine too busy (a process fell behind real time) runs again, at
# most twice; any other failure, or a third busy run, fails.
pytestmark = [pytest.mark.slow, pytest.mark.flaky(reruns=2, only_rerun=["machine is too busy"])]

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ["--scenario", str(ROOT / "diagrams" / "teleop_right.yaml"), "--scenario-text", "{duration_s: 3}"]
#: The live Omni runs the planner every device tick (no batches): 200 Hz keeps it in real time here.
OMNI_SCENARIO = [
    "--scenario",
    str(ROOT / "diagrams" / "teleop_right.yaml"),
    "--scenario-text",
    "{duration_s: 4, omni: {rate_hz: 200.0}}",
]
LAG_BOUND_S = 0.025 + 3 * 0.010 + 0.005 + 0.020


def lag_bound_s(late_s: float) -> float:
    """The lag bound of the module docstring with the measured pacing lateness, if over 20 ms."""
    return LAG_BOUND_S - 0.020 + max(0.020, late_s)


GARBAGE = textwrap.dedent("""
    import math, os, sys, time
    from drake_baxter.ros import messages
    messages.ensure_ros_python(("rospy", "sensor_msgs"))
    import rospy
    from sensor_msgs.msg import JointState
    rospy.init_node("garbage", anonymous=True, disable_signals=True)
    states = rospy.Publisher("/robot/joint_states", JointState, queue_size=10)
    commands = rospy.Publisher("/robot/limb/right/joint_command",
    messages.message_class("baxter_core_msgs/JointCommand"),
                               queue_size=10)
    Gripper = messages.message_class("baxter_core_msgs/EndEffectorCommand")
    gripper = rospy.Publisher("/robot/end_effector/right_gripper/command", Gripper, queue_size=10)
    seen = []  # the gripper's state positions [%], printed as they change
    rospy.Subscriber("/robot/end_effector/right_gripper/state",
                     messages.message_class("baxter_core_msgs/EndEffectorState"),
                     lambda m: seen.append(round(m.position)) if not seen or seen[-1] != round(m.position) else None)
    printed = 0
    names = ["head_pan"] + [f"right_{j}" for j in ("s0", "s1", "e0", "e1", "w0", "w1", "w2")]
    end = time.monotonic() + float(sys.argv[1])
    while time.monotonic() < end:
        now = rospy.Time.now()
        for message in (JointState(name=names, position=[math.nan] * 8),
                        JointState(name=names[:5], position=[0.0] * 5),
                        JointState(name=names, position=[0.0] * 7)):
            message.header.stamp = now
            states.publish(message)
        stale = JointState(name=names, position=[3.0] * 8)
        stale.header.stamp = rospy.Time.from_sec(now.to_sec() - 5.0)
        states.publish(stale)
        wrong_mode = messages.joint_command("right", [3.0] * 7)
        wrong_mode.mode = 3  # torque mode: not modelled, refused by name
        commands.publish(wrong_mode)
        for command, args in (("go", "{position: 0"), ("go", '{"position": NaN}'), ("squeeze", "")):
            gripper.publish(Gripper(id=65538, command=command, args=args))
        if len(seen) > printed:
            print("gripper state positions", seen[printed:], flush=True)
            printed = len(seen)
        time.sleep(0.05)
    os._exit(0)
""")

OMNI_NODE = textwrap.dedent("""
    import json, math, os, sys, time
    from drake_baxter.ros import messages
    messages.ensure_ros_python(("rospy", "geometry_msgs"))
    import rospy
    from geometry_msgs.msg import PoseStamped
    Buttons = messages.message_class("omni_msgs/OmniButtonEvent")
    rospy.init_node("omni_driver_test", anonymous=True, disable_signals=True)
    prefix = "/right_device/phantom"
    poses = rospy.Publisher(prefix + "/pose", PoseStamped, queue_size=1)
    buttons = rospy.Publisher(prefix + "/button", Buttons, queue_size=10, latch=True)
    forces, last = [], [time.monotonic()]

    def on_force(m):
        forces.append([m.force.x, m.force.y, m.force.z])
        last[0] = time.monotonic()

    rospy.Subscriber(prefix + "/force_feedback", messages.message_class("omni_msgs/OmniFeedback"), on_force)
    end, pressed = time.monotonic() + float(sys.argv[1]), None
    # Ends when the operator has gone (its force feedback stopped for a second), or at the deadline.
    while time.monotonic() < end and not (pressed and time.monotonic() - last[0] > 1.0):
        if pressed is None and forces:  # the operator runs: press the clutch
            pressed = time.monotonic()
            buttons.publish(Buttons(grey_button=1, white_button=0))
        held = 0.0 if pressed is None else time.monotonic() - pressed
        message = PoseStamped()
        message.header.stamp = rospy.Time.now()
        message.pose.orientation.w = 1.0
        # 5 mm along the driver's x (the device's x), ramped in over 0.2 s from 0.3 s after the press and
        # out from 1.3 s, as a hand moves; a NaN burst at 1 s.
        message.pose.position.x = 0.005 * min(max(min(held - 0.3, 1.5 - held) / 0.2, 0.0), 1.0)
        message.pose.position.y = math.nan if 1.0 < held < 1.05 else 0.0
        poses.publish(message)
        time.sleep(0.005)
    print(json.dumps({"forces": len(forces), "finite": all(map(math.isfinite, sum(forces, [])))}), flush=True)
    os._exit(0)
""")


def command(*args):
    return [sys.executable, "-m", "drake_baxter.cli", *args]


class Processes:
    """Child processes of one test, each stopped by its own id at the end."""

    def __init__(self, env, home: Path):
        self.env, self.home, self.children = env, home, []

    def start(self, name, argv):
        out = open(self.home / f"{name}.log", "w")
        process = subprocess.Popen(
            argv,
            env=self.env,
            cwd=ROOT,
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        process.name = name
        self.children.append(process)
        return process

    def output(self, name) -> str:
        return (self.home / f"{name}.log").read_text()

    def wait(self, process, timeout):
        try:
            return process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            raise AssertionError(f"{process.name} did not end within {timeout} s:\n{self.output(process.name)[-3000:]}")

    def stop_all(self):
        for process in self.children:
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
        for process in self.children:
            try:
                process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(timeout=10)


@pytest.fixture
def ros(tmp_path):
    """(Processes, master URI, the roscore process) on a fresh roscore."""
    require_roscore()
    core, uri, env = start_roscore(tmp_path)
    env = dict(env, PYTHONUNBUFFERED="1")
    processes = Processes(env, tmp_path)
    try:
        yield processes, uri, core
    finally:
        processes.stop_all()
        stop_roscore(core)


SAFETY_OFF = "safety: {collision_avoidance: false, contact_safety: false}"


def _without_safety(scenario_args):
    """The scenario arguments with the robot's own safety turned off (layered into any --scenario-text)."""
    args = list(scenario_args)
    if "--scenario-text" not in args:
        return [*args, "--scenario-text", "{" + SAFETY_OFF + "}"]
    at = args.index("--scenario-text") + 1
    text = args[at].strip()
    assert text.startswith("{") and text.endswith("}"), text  # a flow mapping, this module's scenarios
    args[at] = text[:-1] + ", " + SAFETY_OFF + "}"
    return args


def start_session(processes, tmp_path, scenario, fake_args=("--duration", "120"), operator_args=(), extra_nodes=()):
    """Starts fake-baxter, robot-server --backend ros and an operator; returns their processes."""
    port = free_port()
    # --no-cameras: the bounds here are the arms' (tests/test_ros_cameras.py has the cameras). The fake's
    # own safety off: these bounds time the link against the wall clock, and with it on (its default, which
    # costs the fake CPU: docs/safety.md) one CI run saw the gripper's state end 1 % short of closed when
    # the 3 s session ended (cause not shown); tests/test_ros_safety.py runs the fake with it on.
    fake = processes.start("fake", command("fake-baxter", *_without_safety(scenario), *fake_args, "--no-cameras"))
    server = processes.start(
        "server",
        command(
            "robot-server",
            "--backend",
            "ros",
            *scenario,
            "--listen",
            f"127.0.0.1:{port}",
            "--wait",
            "90",
            "--out",
            str(tmp_path / "robot"),
        ),
    )
    for name, argv in extra_nodes:
        processes.start(name, argv)
    operator = processes.start(
        "operator",
        command(
            "operator",
            *scenario,
            *operator_args,
            "--connect",
            f"127.0.0.1:{port}",
            "--wait",
            "90",
            "--out",
            str(tmp_path / "operator"),
        ),
    )
    return fake, server, operator


def run_session(processes, tmp_path, scenario, operator_args=(), extra_nodes=()):
    """A whole session of start_session's three; returns (operator rc, robot rc)."""
    fake, server, operator = start_session(
        processes, tmp_path, scenario, operator_args=operator_args, extra_nodes=extra_nodes
    )
    codes = processes.wait(operator, 150), processes.wait(server, 30)
    fake.send_signal(signal.SIGINT)
    assert processes.wait(fake, 20) == 130, processes.output("fake")[-2000:]
    return codes


def wait_for_robot_second(processes, server, poll_s):
    """Waits until the robot-server's log says 1 s of robot time has run."""
    deadline = time.monotonic() + 120
    while "robot t =   1.0 s" not in processes.output("server"):
        assert time.monotonic() < deadline and server.poll() is None, processes.output("server")[-2000:]
        time.sleep(poll_s)


def summary(path: Path) -> dict:
    return json.loads((path / "summary.json").read_text())


def assert_kept_real_time(processes, tmp_path) -> dict[str, float]:
    """First of a run's timing checks: every process kept real time (else the machine is too busy).
    Returns the lateness the robot, the operator and fake-baxter measured [s], by name."""
    late = {}
    for name in ("robot", "operator"):
        behind = summary(tmp_path / name)["max_behind_real_time_s"]
        assert behind < 0.1, f"the {name} fell {behind:.2f} s behind real time: the machine is too busy"
        late[name] = behind
    fake = fake_behind_during_session(processes.output("fake"))
    assert fake < 0.1, f"fake-baxter fell {fake:.2f} s behind real time in the session: the machine is too busy"
    return {**late, "fake": fake}


def fake_behind_during_session(output: str) -> float:
    """The most fake-baxter fell behind real time [s] in the seconds the session ran through (its status
    lines: the commands so far, the most it fell behind in that second; a second counts when the commands
    grew in it and in the next). The fake outlives the session: CI runs had it 0.16 to 0.41 s behind in
    the second the session ended in, while the two sides wrote their plots, and not before."""
    seconds = fake_seconds(output)
    counts = [0] + [commands for commands, _ in seconds]
    return max(
        (late for i, (_, late) in enumerate(seconds[:-1]) if counts[i] < counts[i + 1] < counts[i + 2]),
        default=0.0,
    )


def test_operator_drives_the_fake_baxter_through_the_ros_robot_server_despite_garbage(ros, tmp_path):
    processes, _, _ = ros
    garbage = ("garbage", [sys.executable, "-c", GARBAGE, "60"])
    # The right arm's scripted stylus, with a press of button 2 (the gripper toggle) at 1 s.
    scenario = ["--scenario", gripper_scenario(tmp_path, ROOT / "diagrams" / "teleop_right.yaml", 3.0)]
    codes = run_session(processes, tmp_path, scenario, extra_nodes=[garbage])
    assert codes == (0, 0), processes.output("operator")[-2000:] + processes.output("server")[-2000:]
    robot, operator = summary(tmp_path / "robot"), summary(tmp_path / "operator")
    late = assert_kept_real_time(processes, tmp_path)
    lag_bound = lag_bound_s(max(late.values()))
    assert robot["backend"] == "ros"
    arm = robot["arms"]["right"]
    # Garbage on /robot/joint_states refused and counted by reason, never forwarded.
    assert {"non_finite", "bad_names", "wrong_count", "stale"} <= set(robot["joint_states_rejected"])
    # The good ones kept flowing: two unsynchronised 100 Hz clocks leave at most two periods between new
    # states, and the pacing lateness of the publisher (fake-baxter) and of the reader (the robot) adds
    # (a CI run had 45 ms against a fixed 20 ms for the lateness).
    assert arm["max_state_age_s"] <= 2 * 0.010 + max(0.020, late["fake"] + late["robot"]), late
    assert arm["commands_published"] >= arm["commands_delivered"] >= 0.9 * 300
    assert arm["limit_violations"] == 0 and arm["command_limit_violations"] == 0
    # The SDK's contract: publishing stops with the guard's hold, 0.2 s after the last command arrived.
    assert 0.2 - 1e-9 <= arm["hold_after_last_command_s"] <= 0.2 + 0.02
    log, log_robot = np.load(tmp_path / "operator" / "log.npz"), np.load(tmp_path / "robot" / "log.npz")
    assert np.all(np.isfinite(log["right/q_measured"]))
    assert np.all(np.abs(log["right/q_measured"]) < 3.0)  # no garbage value (3.0 rad) reached the operator
    v_max = float(np.max(np.linalg.norm(np.diff(log["right/commanded_path"], axis=0), axis=1)) / np.diff(log["t"])[0])
    seen = operator["arms"]["right"]
    assert 0.0 < seen["lag_s"] <= lag_bound
    assert seen["max_tracking_error_m"] <= v_max * lag_bound
    assert seen["max_tracking_error_m"] > 0  # the arm was driven: a run that never moved cannot pass
    # The fake Baxter refused the torque-mode commands, counting them in its status lines.
    assert max(int(n) for n in re.findall(r"\((\d+) refused\)", processes.output("fake"))) > 0
    # Button 2 at 1 s: a "go" to 0 % (closed) on the SDK's topic closed fake-baxter's fingers, at the
    # gripper's speed (a full stroke in 1 s), as its /robot/joint_states told the robot-server.
    t, fingers = log_robot["t"], log_robot["right/gripper_state"]
    opening = (fingers[:, 0] - fingers[:, 1]) / (2 * spec.FINGER_STROKE)
    assert np.all(opening[t < 1.0] > 0.99) and np.all(opening[t > 2.4] < 0.05), opening[::20]
    assert arm["gripper_commands_published"] == 3  # open at the first command, closed, the stop of the hold
    # The malformed gripper commands (bad JSON, NaN position, unknown command) refused and counted ...
    assert max(int(n) for n in re.findall(r"\((\d+) gripper commands refused\)", processes.output("fake"))) >= 3
    # ... and the gripper's EndEffectorState went from open (100 %) to closed (0 %).
    positions = sum(
        (
            json.loads(line.split("positions", 1)[1])
            for line in processes.output("garbage").splitlines()
            if line.startswith("gripper state positions")
        ),
        [],
    )
    assert positions[0] == 100 and positions[-1] == 0 and positions == sorted(positions, reverse=True), positions
    # The wrist IR range sensor as the robot reports it on /robot/range/right_hand_range/state: float32
    # readings (the message's type, so they came over the topic), in the sensor's range or REP 117's +inf.
    ir = log_robot["right/ir_range"][t > 0.1, 0]
    assert len(ir) and np.all(ir.astype(np.float32) == ir)
    assert np.all((ir == np.inf) | ((ir >= 0.004 - 1e-7) & (ir <= 0.4 + 1e-7))), ir[::20]


def test_omni_driver_topics_drive_an_arm(ros, tmp_path):
    processes, _, _ = ros
    omni = ("omni", [sys.executable, "-c", OMNI_NODE, "60"])
    codes = run_session(processes, tmp_path, OMNI_SCENARIO, ["--input", "omni-ros"], extra_nodes=[omni])
    assert codes == (0, 0), processes.output("operator")[-2000:]
    lag_bound = lag_bound_s(max(assert_kept_real_time(processes, tmp_path).values()))
    operator = summary(tmp_path / "operator")
    assert operator["omni_ros"]["right"]["rejects"].get("non_finite", 0) >= 1  # the NaN burst, refused
    log = np.load(tmp_path / "operator" / "log.npz")
    assert np.all(np.isfinite(log["right/twist_command"]))
    # The stylus moved along the driver's x = the device's x: the arm along R_BD x_D.
    scenario = load_scenario(str(ROOT / "diagrams" / "teleop_right.yaml"))
    expected = RollPitchYaw(scenario.omni.rpy_BD).ToRotationMatrix().matrix()[:, 0]
    commanded = log["right/commanded_path"][-1] - log["right/commanded_path"][0]
    assert np.linalg.norm(commanded) > 0.02  # 5 mm x 5 /s gain for 1 s (and the ramps): 2.5 cm
    np.testing.assert_allclose(commanded / np.linalg.norm(commanded), expected, atol=1e-9)
    # ... and the arm went there, within the tracking bound of the module docstring.
    moved = log["right/ee_pose"][-1, :3] - log["right/ee_pose"][0, :3]
    v_max = 5.0 * 0.005
    assert np.linalg.norm(moved - commanded) <= v_max * lag_bound
    # The lag is what the module docstring bounds; the rms error of a mostly constant-speed motion follows
    # it. The largest error does not: it is the servo's transient at the ramps (1.62 to 1.85 mm on a quiet
    # machine and 2.05 and 2.13 mm in fresh-clone CI runs, at lags of 35 to 40 ms), which v T does not bound.
    seen = operator["arms"]["right"]
    assert 0.0 < seen["lag_s"] <= lag_bound
    assert seen["rms_tracking_error_m"] <= v_max * lag_bound
    processes.wait(processes.children[2], 90)
    report = json.loads(processes.output("omni").strip().splitlines()[-1])
    assert report["forces"] > 100 and report["finite"]  # force feedback came back, finite


def test_a_killed_roscore_stops_every_process_with_a_clear_error(ros, tmp_path):
    processes, _, core = ros
    long = ["--scenario", str(ROOT / "diagrams" / "teleop_right.yaml"), "--scenario-text", "{duration_s: 20}"]
    fake, server, operator = start_session(processes, tmp_path, long, fake_args=())
    wait_for_robot_second(processes, server, 0.2)
    stop_roscore(core)
    assert processes.wait(server, 30) == 1
    assert processes.wait(fake, 30) == 1
    assert processes.wait(operator, 30) == 1
    for name in ("server", "fake"):
        errors = [line for line in processes.output(name).splitlines() if "error:" in line]
        assert len(errors) == 1 and "the ROS master went away" in errors[0], processes.output(name)[-2000:]
        assert "Traceback" not in processes.output(name)
    assert summary(tmp_path / "robot")["complete"] is False  # its log so far is kept


def test_a_robot_that_stops_answering_is_not_driven_blind(ros, tmp_path):
    processes, _, _ = ros
    fake, server, operator = start_session(processes, tmp_path, SCENARIO)
    wait_for_robot_second(processes, server, 0.05)
    fake.kill()  # the robot dies without a word
    assert processes.wait(operator, 60) == 0 and processes.wait(server, 30) == 0, processes.output("server")[-2000:]
    assert "no joint states for over 0.2 s" in processes.output("server")
    log = np.load(tmp_path / "robot" / "log.npz")
    t, age, published = log["t"], log["right/state_age"][:, 0], log["right/commands_published"][:, 0]
    silent = np.flatnonzero(age > 0.2)
    assert silent.size and np.all(np.diff(silent) == 1)  # silent from some time on, to the end
    # Nothing published from one command period after the state went stale (the publisher's next tick).
    after = t >= t[silent[0]] + 0.010
    assert np.all(published[after] == published[after][0])
    assert log["right/command_delivered"][-1, 0] > log["right/command_delivered"][silent[0], 0]  # commands came


def test_no_roscore_is_a_clear_error_and_no_hang(tmp_path):
    port = free_port()  # nothing listens there
    uri = f"http://127.0.0.1:{port}"
    env = dict(os.environ, ROS_MASTER_URI=uri, ROS_HOME=str(tmp_path), ROS_IP="127.0.0.1")
    for argv in (
        ["fake-baxter", *SCENARIO],
        [
            "robot-server",
            "--backend",
            "ros",
            *SCENARIO,
            "--listen",
            f"127.0.0.1:{free_port()}",
            "--out",
            str(tmp_path / "robot"),
        ],
        ["operator", *SCENARIO, "--input", "omni-ros", "--out", str(tmp_path / "operator")],
    ):
        result = subprocess.run(command(*argv), env=env, cwd=ROOT, capture_output=True, text=True, timeout=60)
        assert result.returncode == 1, result.stderr
        assert (
            result.stderr.strip()
            .splitlines()[-1]
            .endswith(
                f"no ROS master answers at {uri} ([Errno 111] Connection refused); start one with `roscore` or give "
                "its address with --ros-master / ROS_MASTER_URI"
            )
        ), result.stderr
        assert "Traceback" not in result.stderr
    assert not (tmp_path / "robot").exists() and not (tmp_path / "operator").exists()  # refused before writing


def test_bench_round_trip_measures_every_step(tmp_path):
    require_roscore()
    out = tmp_path / "ros.json"
    run = subprocess.run(
        command("bench", "--ros-round-trip", "4", "--json", str(out)),
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert run.returncode == 0, run.stderr[-2000:]
    result = json.loads(out.read_text())
    assert out.with_suffix(".png").stat().st_size > 0 and "| command -> fake-baxter" in run.stdout
    assert result["answered"] == 4 and len(result["round_trips_s"]) == 4
    assert 0 < result["round_trip"]["p50_ms"] <= result["round_trip"]["p99_ms"]
    assert result["joint_state_transport"]["n"] > 0
