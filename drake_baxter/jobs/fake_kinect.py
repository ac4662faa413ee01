"""``drake-baxter fake-kinect``: the simulated Kinect publishing its cloud as the ROS drivers do (issue 23).

A process of its own, not a fake-baxter flag: a Kinect is another device with its own driver process
(openni_launch beside the robot's), and rendering 640 x 480 costs a fake-baxter's real time (about
0.2 s a frame here, docs/kinect.md). It holds the scenario's robot at its q0 in the scenario's scene
(the robot station with the Kinect on) and, at the estimator's rate of simulated time
(``kinect.estimator_rate_hz``), publishes the Kinect frame the in-process estimator would read then on
``/camera/depth_registered/points`` (:mod:`drake_baxter.ros.kinect`), paced to the wall clock (or
slower, when rendering cannot keep up: each message's stamp is its simulated time).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
import time

import numpy as np
from pydrake.systems.analysis import Simulator

from drake_baxter.ros.kinect import TOPIC, pointcloud2_message
from drake_baxter.ros.node import MasterWatch, RosMasterError, master_uri, shutdown, start_node
from drake_baxter.scenario import load_scenario
from drake_baxter.stations.kinect import kinect_camera_info
from drake_baxter.stations.robot import held_robot_station
from drake_baxter.validation import positive_finite

__all__ = ["add_arguments", "run"]

COMMAND = "fake-kinect"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the ``drake-baxter fake-kinect`` options (after the scenario arguments) to ``parser``."""
    parser.add_argument(
        "--ros-master", metavar="URI", help="the ROS master (default: $ROS_MASTER_URI, else http://localhost:11311)"
    )
    parser.add_argument(
        "--duration", type=float, default=None, help="simulated seconds to publish (default: until Ctrl-C or SIGTERM)"
    )
    parser.add_argument(
        "--colour",
        action="store_true",
        help="fill the rgb field from the colour image (a second render per frame; default grey)",
    )


def run(args: argparse.Namespace) -> int:
    try:
        return _publish(args)
    except RosMasterError as error:
        print(f"drake-baxter {COMMAND}: error: {error}", file=sys.stderr, flush=True)
        return 1
    finally:
        shutdown("fake-kinect done")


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
            simulator.AdvanceTo(t)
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
                    f"{frame / max(said - start, 1e-9):.1f} per wall second",
                    flush=True,
                )
    except KeyboardInterrupt:
        pass
    finally:
        watch.close()
    return 0
