"""The rate the object pose estimator sustains on /camera/depth_registered/points (docs/kinect.md, Speed).

    PYTHONPATH=$PWD python tools/kinect_topic_rate.py [--seconds 20] [--hz 30]

Starts a private roscore, renders one Kinect frame of the default scene (the arms at q0), publishes it at
``--hz`` (the Kinect's 30 Hz) as the drivers do, and runs KinectTopicEstimator on the topic in the same
process for ``--seconds`` of wall time: prints the clouds published, those estimated per wall second, and
the estimator's CPU time per frame (median, p95). The rest of the machine is whatever else runs.
"""

import argparse
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from pydrake.systems.analysis import Simulator

from drake_baxter.ros.kinect import TOPIC, KinectTopicEstimator, pointcloud2_message
from drake_baxter.ros.node import start_node
from drake_baxter.ros.roscore import start_roscore, stop_roscore
from drake_baxter.scenario import load_scenario
from drake_baxter.stations.kinect import kinect_camera_info, kinect_pose
from drake_baxter.stations.robot import held_robot_station


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--hz", type=float, default=30.0)
    args = parser.parse_args()
    scenario = load_scenario(None, overlay="{kinect: {enabled: true}}")
    diagram, station, context = held_robot_station(scenario)
    Simulator(diagram, context).AdvanceTo(0.3)
    depth = np.asarray(station.GetOutputPort("kinect.depth_image").Eval(station.GetMyContextFromRoot(context)).data)
    info = kinect_camera_info()
    home = Path(tempfile.mkdtemp(prefix="kinect_rate_"))
    core, uri, env = start_roscore(home)
    os.environ.update({key: env[key] for key in ("ROS_IP", "ROS_HOME", "ROS_LOG_DIR")})
    try:
        rospy = start_node("kinect_rate", uri)
        from sensor_msgs.msg import PointCloud2

        estimator = KinectTopicEstimator(
            rospy,
            kinect_pose(scenario.kinect).GetAsMatrix4(),
            {arm.side: arm.q0 for arm in scenario.arms},
            seed=scenario.random_seed,
        )
        publisher = rospy.Publisher(TOPIC, PointCloud2, queue_size=1)
        while publisher.get_num_connections() == 0:
            time.sleep(0.05)
        published, stop = [0], threading.Event()

        def publish():
            start = time.monotonic()
            while not stop.is_set():
                publisher.publish(
                    pointcloud2_message(
                        depth,
                        info.focal_x(),
                        info.center_x(),
                        info.center_y(),
                        stamp_s=published[0] / args.hz,
                        seq=published[0],
                    )
                )
                published[0] += 1
                time.sleep(max(0.0, start + published[0] / args.hz - time.monotonic()))

        thread = threading.Thread(target=publish, daemon=True)
        time.sleep(1.0)
        begin, first = time.monotonic(), estimator.counter.accepted
        thread.start()
        time.sleep(args.seconds)
        stop.set()
        done = estimator.counter.accepted - first
        cpu = np.asarray(estimator.frame_seconds[1:]) * 1e3
        print(
            f"published {published[0]} clouds at {args.hz:.0f} Hz for {args.seconds:.0f} s; estimated {done} "
            f"({done / (time.monotonic() - begin):.1f} per wall second); estimator CPU per frame "
            f"{np.median(cpu):.1f} ms median, {np.percentile(cpu, 95):.1f} ms p95; "
            f"refused {dict(estimator.counter.rejects)}; "
            f"boxes {[box.name for box in estimator.boxes()]}; load average {os.getloadavg()[0]:.1f}"
        )
        rospy.signal_shutdown("done")
    finally:
        stop_roscore(core)
    return 0


if __name__ == "__main__":
    sys.exit(main())
