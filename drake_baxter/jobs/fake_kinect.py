"""``drake-baxter fake-kinect``: the simulated Kinect publishing its cloud as the ROS drivers do (issue 23).

A process of its own, not a fake-baxter flag: a Kinect is another device with its own driver process
(openni_launch beside the robot's), and rendering 640 x 480 costs a fake-baxter's real time (about
0.2 s a frame here, docs/kinect.md). It renders the scenario's scene (the robot station with the Kinect
on) with the arms at the angles of the latest ``/robot/joint_states`` message (a fake-baxter's or a real
Baxter's; the scenario's q0 until one is taken, malformed ones refused and counted:
:class:`~drake_baxter.ros.kinect.JointStateReader`) and, at the estimator's rate of simulated time
(``kinect.estimator_rate_hz``), publishes the Kinect frame the in-process estimator would read then on
``/camera/depth_registered/points`` (:mod:`drake_baxter.ros.kinect`), paced to the wall clock (or
slower, when rendering cannot keep up: each message's stamp is its simulated time).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

import numpy as np
from pydrake.systems.analysis import Simulator

from drake_baxter.ros.kinect import JOINT_STATES, TOPIC, JointStateReader, pointcloud2_message
from drake_baxter.ros.node import MasterWatch, add_master_argument, master_uri, run_node, start_node
from drake_baxter.scenario import load_scenario
from drake_baxter.stations.kinect import kinect_camera_info
from drake_baxter.stations.robot import held_robot_station
from drake_baxter.validation import positive_finite

__all__ = ["add_arguments", "run"]

COMMAND = "fake-kinect"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the ``drake-baxter fake-kinect`` options (after the scenario arguments) to ``parser``."""
    add_master_argument(parser)
    parser.add_argument(
        "--duration", type=float, default=None, help="simulated seconds to publish (default: until Ctrl-C or SIGTERM)"
    )
    parser.add_argument(
        "--colour",
        action="store_true",
        help="fill the rgb field from the colour image (a second render per frame; default grey)",
    )


def run(args: argparse.Namespace) -> int:
    return run_node(COMMAND, _publish, args)


def _publish(args: argparse.Namespace) -> int:
    duration = math.inf if args.duration is None else positive_finite(args.duration, "--duration")
    scenario = load_scenario(args.scenario, overlay=args.scenario_text)
    if not scenario.kinect.enabled:  # the Kinect is what this command is for (a new scenario, not the caller's)
        scenario = dataclasses.replace(scenario, kinect=dataclasses.replace(scenario.kinect, enabled=True))
    uri = master_uri(args.ros_master)
    rospy = start_node("drake_baxter_fake_kinect", uri)
    watch = MasterWatch(uri)
    from sensor_msgs.msg import PointCloud2

    publisher = rospy.Publisher(TOPIC, PointCloud2, queue_size=2, latch=True)
    diagram, station, context = held_robot_station(scenario)
    simulator = Simulator(diagram, context)
    joints = JointStateReader({arm.side: arm.q0 for arm in scenario.arms})
    subscriber = joints.subscribe(rospy)
    follow = _ArmFollower(diagram, station, context, [arm.side for arm in scenario.arms])
    station_context = station.GetMyContextFromRoot(context)
    sensor = station.GetSubsystemByName("kinect.sensor")
    info = kinect_camera_info()
    period = 1.0 / scenario.kinect.estimator_rate_hz
    print(
        f"{COMMAND}: publishing {TOPIC} (640 x 480, x y z rgb) every {period:.3f} s of simulated time on {uri} "
        f"(scenario {scenario.name}); Ctrl-C stops",
        flush=True,
    )
    start, frame, said = time.monotonic(), 0, 0.0
    try:
        while frame * period <= duration + 1e-9:
            watch.check()
            t = frame * period
            follow.advance_to(simulator, t, joints.latest)
            depth = np.asarray(station.GetOutputPort("kinect.depth_image").Eval(station_context).data)
            rgba = (
                np.asarray(sensor.color_image_output_port().Eval(sensor.GetMyContextFromRoot(context)).data)
                if args.colour
                else None
            )
            publisher.publish(
                pointcloud2_message(
                    depth, info.focal_x(), info.center_x(), info.center_y(), rgba=rgba, stamp_s=t, seq=frame
                )
            )
            frame += 1
            ahead = start + frame * period - time.monotonic()
            if ahead > 0:
                time.sleep(ahead)
            if time.monotonic() - said >= 1.0:
                said = time.monotonic()
                print(
                    f"{COMMAND}: t = {t:6.1f} s, {frame} clouds published, "
                    f"{frame / max(said - start, 1e-9):.1f} per wall second; {_joint_summary(joints)}",
                    flush=True,
                )
    except KeyboardInterrupt:
        pass
    finally:
        subscriber.unregister()
        watch.close()
        print(f"{COMMAND}: {frame} clouds published; {_joint_summary(joints)}", flush=True)
    return 0


def _joint_summary(joints: JointStateReader) -> str:
    refused = ", ".join(f"{reason} {count}" for reason, count in sorted(joints.rejects.items())) or "none"
    return f"{JOINT_STATES}: {joints.accepted} taken, {joints.rejected} refused ({refused})"


class _ArmFollower:
    """Puts the held robot's arms at given angles just before each Kinect frame is taken.

    The held station's arms are simulated (PD towards a held command through the safety layers), so a new
    pose both becomes the held command (the arm stays near it) and is set exactly in the plant, with zero
    velocity, immediately before each of KinectDepth's frame-taking events: the frame renders that pose.
    """

    def __init__(self, diagram, station, context, sides):
        self._plant = station.GetSubsystemByName("plant")
        self._plant_context = self._plant.GetMyMutableContextFromRoot(context)
        self._arms = {side: self._plant.GetModelInstanceByName(f"baxter_{side}_arm") for side in sides}
        self._holds = {}
        for side in sides:
            hold = diagram.GetSubsystemByName(f"{side}.q_hold")
            self._holds[side] = hold.get_mutable_source_value(hold.GetMyMutableContextFromRoot(context))
        self._period, self._offset = station.GetSubsystemByName("kinect.depth").take_schedule_s

    def _next_take_after(self, now: float) -> float:
        """The first frame-taking time strictly after ``now`` [s]."""
        n = max(0, math.floor((now - self._offset) / self._period + 1e-9) + 1)
        return self._offset + n * self._period

    def _apply(self, angles: dict | None) -> None:
        if angles is None:  # none taken yet: the station holds q0 itself, as before the topic spoke
            return
        for side, q in angles.items():
            self._plant.SetPositions(self._plant_context, self._arms[side], q)
            self._plant.SetVelocities(self._plant_context, self._arms[side], np.zeros(len(q)))
            self._holds[side].set_value(q)

    def advance_to(self, simulator: Simulator, t: float, angles) -> None:
        """Advances to ``t`` [s], the arms set to ``angles()`` (None: left as they are) before each frame taken
        on the way (an event at the context's time is still pending: the next step takes it)."""
        while True:
            self._apply(angles())
            now = simulator.get_context().get_time()
            take = self._next_take_after(now)
            if take >= t - 1e-12:
                simulator.AdvanceTo(t)
                return
            simulator.AdvanceTo(take)
