"""The rate the object pose estimator sustains on /camera/depth_registered/points (docs/kinect.md, Speed).

    PYTHONPATH=$PWD python tools/kinect_topic_rate.py [--seconds 20] [--hz 30]

Starts a private roscore, renders one Kinect frame of the default scene (the arms at q0), publishes it at
``--hz`` (the Kinect's 30 Hz) as the drivers do, and runs KinectTopicEstimator on the topic in the same
process for ``--seconds`` of wall time: prints the clouds published, those estimated per wall second, and
the estimator's CPU time per frame (median, p95; its callback thread's clock, the decoding excluded), a
cloud's age when its estimate starts, and this process's CPU time per wall second. With
``--publisher-process`` the clouds are published by a second process (this script with ``--publish``), so
that rospy serialising 9.8 MB at 30 Hz does not share the estimator's interpreter (its GIL). The rest of
the machine is whatever else runs.
"""

import argparse
import os
import subprocess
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


def _publish_loop(rospy, depth, hz, stop, published) -> None:
    from sensor_msgs.msg import PointCloud2

    info = kinect_camera_info()
    publisher = rospy.Publisher(TOPIC, PointCloud2, queue_size=1)
    while publisher.get_num_connections() == 0 and not stop.is_set():
        time.sleep(0.05)
    start = time.monotonic()
    while not stop.is_set():
        message = pointcloud2_message(
            depth, info.focal_x(), info.center_x(), info.center_y(), stamp_s=time.time(), seq=published[0]
        )
        publisher.publish(message)
        published[0] += 1
        time.sleep(max(0.0, start + published[0] / hz - time.monotonic()))


def _publisher_process(uri: str, depth_path: str, hz: float, seconds: float) -> int:
    """The second process of ``--publisher-process``: publishes the saved depth frame for ``seconds``."""
    rospy = start_node("kinect_rate_publisher", uri)
    stop, published = threading.Event(), [0]
    threading.Timer(seconds, stop.set).start()
    _publish_loop(rospy, np.load(depth_path), hz, stop, published)
    print(f"published {published[0]}", flush=True)
    rospy.signal_shutdown("done")
    return 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--hz", type=float, default=30.0)
    parser.add_argument("--publisher-process", action="store_true", help="publish from a second process")
    parser.add_argument("--publish", nargs=2, metavar=("URI", "DEPTH_NPY"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.publish:
        return _publisher_process(args.publish[0], args.publish[1], args.hz, args.seconds + 1.0)
    scenario = load_scenario(None, overlay="{kinect: {enabled: true}}")
    diagram, station, context = held_robot_station(scenario)
    Simulator(diagram, context).AdvanceTo(0.3)
    depth = np.asarray(station.GetOutputPort("kinect.depth_image").Eval(station.GetMyContextFromRoot(context)).data)
    home = Path(tempfile.mkdtemp(prefix="kinect_rate_"))
    core, uri, env = start_roscore(home)
    os.environ.update({key: env[key] for key in ("ROS_IP", "ROS_HOME", "ROS_LOG_DIR")})
    try:
        rospy = start_node("kinect_rate", uri)
        estimator = KinectTopicEstimator(
            rospy,
            kinect_pose(scenario.kinect).GetAsMatrix4(),
            {arm.side: arm.q0 for arm in scenario.arms},
            seed=scenario.random_seed,
        )
        ages, estimate = [], estimator.estimate

        def timed(cloud_W, stamp_s):  # a cloud's age when its estimate starts (the stamp is its wall time)
            ages.append(time.time() - stamp_s)
            estimate(cloud_W, stamp_s)

        estimator.estimate = timed
        published, stop = [0], threading.Event()
        if args.publisher_process:
            np.save(home / "depth.npy", depth)
            child = subprocess.Popen(
                [sys.executable, __file__, "--seconds", str(args.seconds), "--hz", str(args.hz)]
                + ["--publish", uri, str(home / "depth.npy")],
                env=dict(os.environ),
                stdout=subprocess.PIPE,
                text=True,
            )
        else:
            thread = threading.Thread(target=_publish_loop, args=(rospy, depth, args.hz, stop, published), daemon=True)
            thread.start()
        while estimator.counter.accepted == 0:  # the first cloud is through: the link is up
            time.sleep(0.01)
        begin, first, cpu_begin = time.monotonic(), estimator.counter.accepted, time.process_time()
        frames_begin = len(estimator.frame_seconds)
        time.sleep(args.seconds)
        stop.set()
        done, wall = estimator.counter.accepted - first, time.monotonic() - begin
        process_cpu = time.process_time() - cpu_begin
        estimator_cpu = sum(estimator.frame_seconds[frames_begin:])
        cpu = np.asarray(estimator.frame_seconds[1:]) * 1e3
        if args.publisher_process:
            published[0] = int(child.communicate(timeout=60)[0].split()[-1])
        print(
            f"published {published[0]} clouds at {args.hz:.0f} Hz "
            f"({'another process' if args.publisher_process else 'this process'}); "
            f"in {args.seconds:.0f} s estimated {done} "
            f"({done / wall:.1f} per wall second); estimator CPU per frame "
            f"{np.median(cpu):.1f} ms median, {np.percentile(cpu, 95):.1f} ms p95; "
            f"a cloud's age at its estimate {1e3 * np.median(ages[1:]):.0f} ms median; "
            f"this process's CPU {process_cpu / wall:.2f} s per wall second, the estimates "
            f"{estimator_cpu / wall:.2f} of it; refused {dict(estimator.counter.rejects)}; "
            f"boxes {[box.name for box in estimator.boxes()]}; load average {os.getloadavg()[0]:.1f}"
        )
        rospy.signal_shutdown("done")
    finally:
        stop_roscore(core)
    return 0


if __name__ == "__main__":
    sys.exit(main())
