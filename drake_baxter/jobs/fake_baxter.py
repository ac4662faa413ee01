"""``drake-baxter fake-baxter``: our simulated Baxter serving the Baxter SDK's topics and IK service over ROS 1.

So that ``robot-server --backend ros`` and ``operator`` run the whole path without hardware, and
the Baxter SDK's own client library (``baxter_interface``: Limb, Gripper, Head, RobotEnable) and
example programs run against a simulated Baxter: the RobotStation (plant, SafetySaturation, FK,
collision feedback, head-pan servo) of ``--scenario``, paced at real time, serves
``/robot/joint_states`` (positions, velocities, efforts), ``/robot/state`` and its switches, each
arm's ``joint_command`` (position, raw position, velocity; torque refused), ``joint_command_timeout``,
``set_speed_ratio`` and ``endpoint_state``, each gripper's ``command``, ``state`` and ``properties``,
the head's pan, nod and state, the cameras' images (``--no-cameras``: none), each wrist IR range
sensor's ``/robot/range/{side}_hand_range/state``, each arm's ``collision_avoidance_state`` and
``collision_detection_state`` and its two suppress topics (ros/safety_bridge.py, docs/safety.md: as on a
real Baxter, the self-collision avoidance and contact safety are on unless ``--scenario-text`` turns
them off, and a program suppresses them per arm on those topics),
``ExternalTools/{side}/PositionKinematicsNode/IKService``, each arm's ``follow_joint_trajectory`` action,
the navigators (buttons from ``/fake_baxter/navigators/...``) and, when the master's ``/use_sim_time``
is true, ``/clock`` (docs/ros.md has the table). Malformed input is refused and counted. The arm holds once the
newest command is ``joint_command_timeout`` (0.2 s) old.

A second robot on the master (a node already publishing ``/robot/state``) is refused by name, exit 1.
Runs until ``--duration`` robot seconds (default: until Ctrl-C or SIGTERM), printing one line per
second. Exit codes: 0 the duration ran out, 1 the ROS master cannot be reached or went away, or
another robot is on it, 2 a refused input, 128 + N on a signal.
"""

from __future__ import annotations

import argparse
import math
import sys

from drake_baxter.jobs.link_common import PacedRun
from drake_baxter.ros.baxter_bridge import ROBOT_TOPICS, make_fake_baxter
from drake_baxter.ros.camera_bridge import with_baxter_cameras
from drake_baxter.ros.node import (
    MasterWatch,
    RosMasterError,
    add_master_argument,
    master_uri,
    publishers_of,
    run_node,
    start_node,
)
from drake_baxter.scenario import Scenario, load_scenario, overlay_scenario
from drake_baxter.stations.teleop import set_initial_state
from drake_baxter.stations.timing import plan_timing
from drake_baxter.validation import positive_finite

__all__ = ["add_arguments", "run"]

COMMAND = "fake-baxter"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the ``drake-baxter fake-baxter`` options (after the scenario arguments) to ``parser``."""
    add_master_argument(parser)
    parser.add_argument(
        "--duration", type=float, default=None, help="robot seconds to run (default: until Ctrl-C or SIGTERM)"
    )
    parser.add_argument(
        "--no-cameras",
        action="store_true",
        help="render and publish no camera (default: the "
        "scenario's, or Baxter's three at their defaults, on /cameras/{name}/image)",
    )


def _status(robot, commands, grippers, context, sides) -> str:
    parts = []
    sub, robot_sub = commands.GetMyContextFromRoot(context), robot.GetMyContextFromRoot(context)
    gripper_sub = grippers.GetMyContextFromRoot(context)
    for side in sides:
        delivered = commands.GetOutputPort(f"{side}.command_delivered").Eval(sub)[0]
        rejected = commands.GetOutputPort(f"{side}.command_rejected").Eval(sub)[0]
        holding = ", holding" if robot.GetOutputPort(f"{side}.timed_out").Eval(robot_sub)[0] > 0.5 else ""
        fingers = robot.GetOutputPort(f"{side}.gripper_state").Eval(robot_sub)
        gripper_refused = grippers.GetOutputPort(f"{side}.gripper_rejected").Eval(gripper_sub)[0]
        parts.append(
            f"{side}: {delivered:6.0f} commands ({rejected:.0f} refused){holding}, fingers "
            f"{1e3 * (fingers[0] - fingers[1]):4.1f} mm apart "
            f"({gripper_refused:.0f} gripper commands refused)"
        )
    return "  ".join(parts)


def _other_robots(uri: str, own_name: str) -> tuple[str, str] | list:
    """(another node, the robot topic it publishes), or [] when we are the only robot on the master."""
    for topic in ROBOT_TOPICS:
        others = [node for node in publishers_of(uri, topic) if node != own_name]
        if others:
            return others[0], topic
    return []


def refuse_a_second_robot(uri: str, own_name: str) -> None:
    """RosMasterError naming the node when another one already publishes a robot topic on the master
    (a second fake-baxter, or a real Baxter, would alternate with us in /robot/joint_states)."""
    other = _other_robots(uri, own_name)
    if other:
        raise RosMasterError(
            f"{other[0]} already publishes {other[1]} on {uri}: one robot per master "
            "(stop it, or give this fake-baxter its own master with --ros-master)"
        )


def fake_baxter_scenario(scenario_file, scenario_text: str | None) -> Scenario:
    """fake-baxter's scenario: ``scenario_file`` (None: the default one) with Baxter's self-collision
    avoidance and contact safety on, as a real Baxter has them (its SDK suppresses them per arm, it
    cannot turn them off), then ``scenario_text`` over it (``{safety: {collision_avoidance: false}}``
    turns one off)."""
    scenario = load_scenario(scenario_file)
    scenario.safety.collision_avoidance = scenario.safety.contact_safety = True
    return overlay_scenario(scenario, scenario_text)


def run(args: argparse.Namespace) -> int:
    return run_node(COMMAND, _serve, args)


def _serve(args: argparse.Namespace) -> int:
    duration = math.inf if args.duration is None else positive_finite(args.duration, "--duration")
    scenario = with_baxter_cameras(fake_baxter_scenario(args.scenario, args.scenario_text), not args.no_cameras)
    uri = master_uri(args.ros_master)
    sides = [arm.side for arm in scenario.arms]
    timing = plan_timing(scenario)
    rospy = start_node("drake_baxter_fake_baxter", uri)
    refuse_a_second_robot(uri, rospy.get_name())
    watch = MasterWatch(uri)
    try:
        diagram, robot, commands, grippers, plant, instances = make_fake_baxter(scenario, timing, rospy)
        print(
            f"{COMMAND}: serving the Baxter SDK's topics (/robot/joint_states, /robot/state, "
            f"/robot/limb/{{{','.join(sides)}}}/..., /robot/end_effector/{{{','.join(sides)}}}_gripper/..., "
            f"/robot/head/...) and IK service on {uri} (scenario {scenario.name}); Ctrl-C stops",
            flush=True,
        )
        paced = PacedRun.start(
            diagram,
            scenario.simulator,
            "fake-baxter",
            COMMAND,
            lambda context: set_initial_state({}, plant, instances, scenario, context),
        )
        context = paced.simulator.get_context()
        warned = False
        while paced.time < duration - 1e-9:
            paced.advance(duration)
            watch.check()
            if paced.line_due():
                # The most it fell behind this second: a client timing its motions by the wall clock needs it.
                behind = f"  (at most {1e3 * paced.take_line_behind():.0f} ms behind real time)"
                paced.say(_status(robot, commands, grippers, context, sides) + behind)
                others = [] if warned else _other_robots(uri, rospy.get_name())
                if others:
                    warned = True
                    print(
                        f"drake-baxter {COMMAND}: warning: {others[0]} now publishes {others[1]} too: two robots "
                        "on one master alternate in it",
                        file=sys.stderr,
                        flush=True,
                    )
    finally:
        watch.close()
    return 0
