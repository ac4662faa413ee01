"""fake-baxter's safety topics: the two states published, the two suppress topics honoured and lapsing.

The node runs in a child process on a private roscore (one rospy node per process): it builds a
RobotStation with the avoidance and contact safety on, wires it with ros/safety_bridge.py, listens to
its own state topics (ROS checks each connection's md5 against the publisher's), publishes
std_msgs/Empty on suppress_contact_safety at 20 Hz (from a thread) for 0.8 s and then stops, stepping the diagram in
step with the wall clock, and prints what the station's suppress input was in each phase.
"""

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
from test_roscore import require_roscore

from drake_baxter.errors import ConfigurationError
from drake_baxter.jobs.fake_baxter import fake_baxter_scenario
from drake_baxter.ros.roscore import start_roscore, stop_roscore
from drake_baxter.ros.safety_bridge import SUPPRESS_LAPSE_S, SuppressInbox, safety_topic

ROOT = Path(__file__).resolve().parents[1]

NODE = textwrap.dedent("""
    import json, time
    import numpy as np
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder
    from pydrake.systems.primitives import ConstantVectorSource
    from drake_baxter.ros.node import start_node
    from drake_baxter.ros.safety_bridge import add_safety_topics, safety_topic
    from drake_baxter.scenario import load_scenario
    from drake_baxter.stations.robot import make_robot_station
    from drake_baxter.stations.teleop import set_initial_state
    from drake_baxter.stations.timing import plan_timing

    rospy = start_node("safety_topics_test")
    from std_msgs.msg import Empty
    from drake_baxter.ros.messages import message_class
    scenario = load_scenario(overlay="{safety: {collision_avoidance: true, contact_safety: true}}")
    builder = DiagramBuilder()
    robot, plant, instances = make_robot_station(scenario, plan_timing(scenario))
    builder.AddSystem(robot)
    for side, value in ((arm.side, arm.q0) for arm in scenario.arms):
        q = builder.AddSystem(ConstantVectorSource(np.asarray(value)))
        builder.Connect(q.get_output_port(), robot.GetInputPort(f"{side}.q_command"))
        age = builder.AddSystem(ConstantVectorSource([0.0]))
        builder.Connect(age.get_output_port(), robot.GetInputPort(f"{side}.command_age"))
    inboxes = add_safety_topics(builder, robot, ["right"], rospy, rate_hz=50.0, command_rate_hz=100.0)
    diagram = builder.Build()
    simulator = Simulator(diagram)
    set_initial_state({}, plant, instances, scenario, simulator.get_mutable_context())
    simulator.Initialize()
    heard = {"collision_avoidance_state": [], "collision_detection_state": []}
    for name in heard:
        kind = "CollisionAvoidanceState" if "avoidance" in name else "CollisionDetectionState"
        rospy.Subscriber(safety_topic("right", name), message_class(f"baxter_core_msgs/{kind}"),
                         lambda message, name=name: heard[name].append(message))
    suppress = rospy.Publisher(safety_topic("right", "suppress_contact_safety"), Empty, queue_size=10)
    deadline = time.monotonic() + 20
    while suppress.get_num_connections() == 0 or not all(heard.values()):
        assert time.monotonic() < deadline, "no connection"
        simulator.AdvanceTo(simulator.get_context().get_time() + 0.02)
        time.sleep(0.02)
    context = robot.GetMyContextFromRoot(simulator.get_context())
    port = robot.GetInputPort("right.suppress_contact_safety")
    avoidance_port = robot.GetInputPort("right.suppress_collision_avoidance")

    import threading
    publishing = threading.Event()

    def publisher():  # 20 Hz while publishing is set, whatever the simulation's pace
        while not rospy.is_shutdown():
            if publishing.is_set():
                suppress.publish(Empty())
            time.sleep(0.05)

    threading.Thread(target=publisher, daemon=True).start()

    def run(seconds, publish):
        if publish:
            publishing.set()
        start, values = time.monotonic(), []
        while time.monotonic() - start < seconds:
            simulator.AdvanceTo(simulator.get_context().get_time() + 0.01)
            values.append(float(port.Eval(context)[0]))
        publishing.clear()
        return values

    before = run(0.4, False)
    during = run(0.8, True)
    after = run(0.6, False)
    print(json.dumps({"before": before, "during": during, "after": after,
                      "avoidance": float(avoidance_port.Eval(context)[0]),
                      "inboxes": sorted(f"{side}.{kind}" for side, kind in inboxes),
                      "other_arm": [m.other_arm for m in heard["collision_avoidance_state"]],
                      "objects": [list(m.collision_object) for m in heard["collision_avoidance_state"]],
                      "collision_state": [m.collision_state for m in heard["collision_detection_state"]]}), flush=True)
    rospy.signal_shutdown("done")
""")


class Clock:
    def __init__(self):
        self.now = 100.0

    def __call__(self):
        return self.now


def test_a_suppression_lasts_its_lapse_after_the_last_message():
    """SuppressInbox: active from a message until SUPPRESS_LAPSE_S (0.2 s, the SDK's 5 Hz) after the newest."""
    clock = Clock()
    inbox = SuppressInbox(clock)
    assert not inbox.active()
    inbox()
    clock.now += SUPPRESS_LAPSE_S * 0.9
    assert inbox.active()
    inbox()
    clock.now += SUPPRESS_LAPSE_S * 0.9
    assert inbox.active()
    clock.now += SUPPRESS_LAPSE_S * 0.2
    assert not inbox.active()


def test_topic_names_are_the_sdks():
    """The four topics are under /robot/limb/{side}/, as the SDK names them; an unknown side is refused."""
    assert safety_topic("left", "suppress_contact_safety") == "/robot/limb/left/suppress_contact_safety"
    with pytest.raises(Exception, match="side"):
        safety_topic("middle", "collision_avoidance_state")


@pytest.mark.slow
def test_states_are_published_and_suppression_is_honoured_then_lapses(tmp_path):
    """On a private roscore: both states arrive (nothing held: other_arm false, no objects, no impact);
    suppress_contact_safety at 20 Hz sets the station's input, which lapses once the messages stop."""
    require_roscore()
    core, _, env = start_roscore(tmp_path)
    try:
        result = subprocess.run(
            [sys.executable, "-c", NODE],
            env=dict(env, PYTHONPATH=str(ROOT)),
            cwd=ROOT,
            capture_output=True,
            text=True,
            timeout=240,
        )
    finally:
        stop_roscore(core)
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert report["inboxes"] == ["right.suppress_collision_avoidance", "right.suppress_contact_safety"]
    assert set(report["before"]) == {0.0}
    assert report["during"][-1] == 1.0 and report["during"].count(1.0) >= len(report["during"]) // 2
    assert report["after"][-1] == 0.0
    assert report["avoidance"] == 0.0
    assert report["other_arm"] and not any(report["other_arm"]) and not any(report["objects"])
    assert report["collision_state"] and not any(report["collision_state"])


def test_fake_baxter_has_avoidance_and_contact_safety_on_by_default_as_a_real_baxter():
    """fake-baxter's scenario: both on by default (a real Baxter's are), each turned off by --scenario-text
    alone, the rest of the scenario's safety as the file has it; a bad margin refused by name."""
    default = fake_baxter_scenario(None, None).safety
    assert default.collision_avoidance and default.contact_safety and not default.check_body
    off = fake_baxter_scenario(None, "{safety: {collision_avoidance: false}}").safety
    assert not off.collision_avoidance and off.contact_safety
    with pytest.raises(ConfigurationError, match="margin_m"):
        fake_baxter_scenario(None, "{safety: {margin_m: -0.01}}")


def _topic_nodes(uri: str) -> dict:
    """{topic: (publishers, subscribers)} as the master at ``uri`` lists them."""
    import xmlrpc.client

    _, _, (publishers, subscribers, _) = xmlrpc.client.ServerProxy(uri).getSystemState("/test")
    topics = {name: (nodes, []) for name, nodes in publishers}
    for name, nodes in subscribers:
        topics.setdefault(name, ([], []))[1].extend(nodes)
    return topics


@pytest.mark.slow
def test_fake_baxter_by_default_publishes_both_states_and_hears_both_suppress_topics(tmp_path):
    """`drake-baxter fake-baxter` with its defaults on a private roscore: it publishes each arm's
    collision_avoidance_state and collision_detection_state and subscribes to both suppress topics
    (with a safety off there is nothing to suppress and the topic is not subscribed: ros/safety_bridge.py)."""
    import time

    require_roscore()
    core, uri, env = start_roscore(tmp_path)
    log = open(tmp_path / "fake.log", "w")
    fake = subprocess.Popen(
        [sys.executable, "-m", "drake_baxter.cli", "fake-baxter", "--no-cameras", "--duration", "600"],
        env=dict(env, PYTHONPATH=str(ROOT)),
        cwd=ROOT,
        stdout=log,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    wanted = [
        (safety_topic(side, name), kind)
        for side in ("right", "left")
        for name, kind in (
            ("collision_avoidance_state", 0),
            ("collision_detection_state", 0),
            ("suppress_collision_avoidance", 1),
            ("suppress_contact_safety", 1),
        )
    ]
    try:
        deadline, topics = time.monotonic() + 240, {}
        while time.monotonic() < deadline and fake.poll() is None:
            topics = _topic_nodes(uri)
            if all(any("fake_baxter" in n for n in topics.get(t, ([], []))[k]) for t, k in wanted):
                break
            time.sleep(1.0)
        missing = [t for t, k in wanted if not any("fake_baxter" in n for n in topics.get(t, ([], []))[k])]
        assert not missing, (missing, (tmp_path / "fake.log").read_text()[-2000:])
    finally:
        if fake.poll() is None:
            fake.terminate()
            fake.wait(60)
        log.close()
        stop_roscore(core)
