"""``drake-baxter bench --ros-round-trip N``: latency through roscore, command to joint states back.

On a private roscore (:mod:`drake_baxter.ros.roscore`) with a ``fake-baxter`` process, this process
plays the robot-server's part: it publishes the right arm's JointCommand at the robot's 100 Hz
command rate (as the bridge does: Baxter needs them to keep coming) and, N times, steps w2's set
point by +-0.02 rad. The round trip of a step is the time from its first publish to the first
/robot/joint_states in which w2 has moved 1e-4 rad towards it: the transport both ways, the fake
Baxter's command tick (up to one command period), its guard's tick and its servo starting to move,
and its state tick (up to one state period). Also measured, from every joint state: its one-way
transport (arrival on this clock minus its stamp; one machine, one clock).
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from drake_baxter.errors import DrakeBaxterError
from drake_baxter.figures import save_figure
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.ros import messages
from drake_baxter.ros.joint_bridge import JOINT_STATES_TOPIC, command_topic
from drake_baxter.ros.node import shutdown, start_node
from drake_baxter.ros.roscore import start_roscore, stop_roscore
from drake_baxter.scenario import load_scenario

__all__ = ["bench_ros_round_trip", "format_ros_table", "plot_ros_round_trip"]

_STEP_RAD = 0.02
_MOVED_RAD = 1e-4
_STEP_EVERY_S = 0.3
_SCENARIO = Path(__file__).resolve().parents[2] / "diagrams" / "teleop_right.yaml"


def _percentiles_ms(samples) -> dict:
    values = 1e3 * np.asarray(samples)
    p50, p99 = np.percentile(values, [50, 99])
    return {"p50_ms": float(p50), "p99_ms": float(p99), "max_ms": float(values.max()), "n": int(values.size)}


def bench_ros_round_trip(steps: int, progress: bool = True) -> dict:
    """The round trip (module docstring) of ``steps`` set-point steps, and the joint states' transport."""
    scenario = load_scenario(str(_SCENARIO))
    q0 = np.asarray(scenario.arms[0].q0, dtype=float)
    w2 = spec.arm_joint_names("right").index("right_w2")
    with tempfile.TemporaryDirectory(prefix="drake_baxter_ros_bench_") as home:
        core, uri, env = start_roscore(Path(home))
        # --no-cameras: the latency of the joints, without our renderer's CPU (a real Baxter's cameras cost ours none).
        fake = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "drake_baxter.cli",
                "fake-baxter",
                "--scenario",
                str(_SCENARIO),
                "--ros-master",
                uri,
                "--no-cameras",
            ],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            stdin=subprocess.DEVNULL,
            start_new_session=True,
        )
        try:
            return _measure(start_node("drake_baxter_bench", uri), q0, w2, steps, progress)
        finally:
            shutdown("bench done")
            fake.terminate()
            try:
                fake.wait(timeout=15)
            except subprocess.TimeoutExpired:
                fake.kill()
                fake.wait(timeout=10)
            stop_roscore(core)


def _measure(rospy, q0: np.ndarray, w2: int, steps: int, progress: bool) -> dict:
    messages.ensure_ros_python(("sensor_msgs",))
    from sensor_msgs.msg import JointState

    lock, states, transport = threading.Lock(), [], []

    def on_state(message):
        arrival = time.monotonic()
        transport.append(time.time() - message.header.stamp.to_sec())
        with lock:
            states.append((arrival, message.position[list(message.name).index("right_w2")]))

    rospy.Subscriber(JOINT_STATES_TOPIC, JointState, on_state, queue_size=10, tcp_nodelay=True)
    publisher = rospy.Publisher(
        command_topic("right"), messages.message_class("baxter_core_msgs/JointCommand"), queue_size=1, tcp_nodelay=True
    )
    deadline = time.monotonic() + 60.0
    while not states:  # the fake Baxter builds its plant first
        if time.monotonic() > deadline:
            raise DrakeBaxterError("bench --ros-round-trip: the fake Baxter published no joint states within 60 s")
        time.sleep(0.05)
    target, round_trips = q0.copy(), []
    next_tick = time.monotonic()
    for k in range(steps):
        target[w2] = q0[w2] + (_STEP_RAD if k % 2 == 0 else 0.0)
        with lock:
            before = states[-1][1]
        sent = None
        step_end = time.monotonic() + _STEP_EVERY_S
        while time.monotonic() < step_end:
            publisher.publish(messages.joint_command("right", target))
            sent = time.monotonic() if sent is None else sent
            next_tick += 0.01
            time.sleep(max(0.0, next_tick - time.monotonic()))
        direction = np.sign(target[w2] - before)
        with lock:
            moved = [
                arrival for arrival, value in states if arrival >= sent and (value - before) * direction > _MOVED_RAD
            ]
        if moved:
            round_trips.append(moved[0] - sent)
        if progress and k % 10 == 9:
            print(f"bench: ros round trip {k + 1}/{steps}", file=sys.stderr, flush=True)
    if not round_trips:
        raise DrakeBaxterError("bench --ros-round-trip: the fake Baxter never followed a command")
    return {
        "steps": steps,
        "answered": len(round_trips),
        "round_trip": _percentiles_ms(round_trips),
        "joint_state_transport": _percentiles_ms(transport),
        "round_trips_s": round_trips,
    }


def format_ros_table(result: dict) -> str:
    """The Markdown rows of the ROS round trip."""
    trip, transport = result["round_trip"], result["joint_state_transport"]
    rows = [
        (
            f"command -> fake-baxter -> /robot/joint_states, {result['answered']} of {result['steps']} steps",
            f"p50 {trip['p50_ms']:.1f} ms, p99 {trip['p99_ms']:.1f} ms, max {trip['max_ms']:.1f} ms",
        ),
        (
            f"/robot/joint_states transport (stamp to arrival), {transport['n']} messages",
            f"p50 {transport['p50_ms']:.2f} ms, p99 {transport['p99_ms']:.2f} ms, max {transport['max_ms']:.2f} ms",
        ),
    ]
    return "\n".join(["| measurement | value |", "| --- | --- |"] + [f"| {a} | {b} |" for a, b in rows])


def plot_ros_round_trip(path: Path, result: dict) -> Path:
    """A histogram of the round trips (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trips = 1e3 * np.asarray(result["round_trips_s"])
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.hist(trips, bins=max(5, min(40, len(trips) // 2)), color="tab:blue")
    for name, style in (("p50_ms", "--"), ("p99_ms", ":")):
        ax.axvline(result["round_trip"][name], color="tab:red", linestyle=style, label=name.replace("_ms", ""))
    ax.set_xlabel("command -> fake-baxter -> joint states [ms]")
    ax.set_ylabel("steps")
    ax.set_title("ROS 1 round trip through roscore (100 Hz command and state rates)")
    ax.legend()
    return save_figure(fig, path)
