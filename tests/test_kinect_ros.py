"""The Kinect over ROS (ros/kinect.py, jobs/fake_kinect.py): the drivers' PointCloud2 layout, and on a private
roscore the estimate from /camera/depth_registered/points equal to the in-process one, garbage refused and
counted by reason."""

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
from pydrake.math import RigidTransform
from pydrake.perception import BaseField, DepthImageToPointCloud
from pydrake.systems.analysis import Simulator
from pydrake.systems.sensors import ImageDepth32F, PixelType
from ros_nodes import node_on_private_roscore

from drake_baxter.perception.object_pose import EstimatorSettings, estimate_boxes
from drake_baxter.perception.pointcloud2 import cloud_from_pointcloud2
from drake_baxter.ros.messages import RosUnavailableError, ensure_ros_python
from drake_baxter.scenario import load_scenario
from drake_baxter.stations.kinect import kinect_camera_info
from drake_baxter.stations.robot import held_robot_station
from drake_baxter.systems.object_pose_estimator import RobotShapes

ROOT = Path(__file__).resolve().parents[1]
#: The client compares the first frame the fake publishes at or after this simulated time [s].
FRAME_AT_S = 0.3


def _ros():
    try:
        ensure_ros_python(("genpy", "sensor_msgs", "std_msgs"))
    except RosUnavailableError as error:
        pytest.skip(str(error))
    from drake_baxter.ros import kinect

    return kinect


def _depth_image(seed=0):
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.8, 3.0, (480, 640)).astype(np.float32)
    depth[rng.random((480, 640)) < 0.2] = 0.0  # no depth
    return depth


def test_message_has_the_drivers_layout_and_round_trips():
    """The message is 640 x 480, fields x y z rgb FLOAT32 at 0, 4, 8, 16 of 32 bytes, not dense, NaN where
    there is no depth; decoded, its z is the depth image to float32."""
    kinect = _ros()
    depth = _depth_image()
    message = kinect.pointcloud2_message(depth, 589.4, 319.5, 239.5, stamp_s=1.5, seq=3)
    assert (message.height, message.width, message.point_step, message.row_step) == (480, 640, 32, 32 * 640)
    assert [(f.name, f.offset, f.datatype, f.count) for f in message.fields] == [
        ("x", 0, 7, 1),
        ("y", 4, 7, 1),
        ("z", 8, 7, 1),
        ("rgb", 16, 7, 1),
    ]
    assert not message.is_dense and message.header.frame_id == "camera_rgb_optical_frame"
    assert message.header.stamp.to_sec() == 1.5
    points = cloud_from_pointcloud2(message)
    assert np.array_equal(np.isnan(points[:, 2]), depth.reshape(-1) == 0)
    assert np.array_equal(points[depth.reshape(-1) > 0, 2], depth[depth > 0].astype(float))


def test_points_in_the_camera_frame_match_drakes_depth_image_to_point_cloud():
    """organized_points_K gives Drake's DepthImageToPointCloud's points (camera pose identity) to 1e-6 m, and
    NaN (the drivers' "no depth") where Drake gives inf."""
    kinect = _ros()
    depth = _depth_image(1)
    info = kinect_camera_info()
    image = ImageDepth32F(640, 480)
    image.mutable_data[:, :, 0] = depth
    converter = DepthImageToPointCloud(info, PixelType.kDepth32F, 1.0, BaseField.kXYZs)
    context = converter.CreateDefaultContext()
    converter.depth_image_input_port().FixValue(context, image)
    converter.camera_pose_input_port().FixValue(context, RigidTransform())
    drake = converter.point_cloud_output_port().Eval(context).xyzs().T
    ours = kinect.organized_points_K(depth, info.focal_x(), info.center_x(), info.center_y()).reshape(-1, 3)
    assert np.array_equal(~np.isfinite(drake), np.isnan(ours))
    finite = np.isfinite(drake)
    assert np.max(np.abs(drake[finite] - ours[finite])) < 1e-6


CLIENT = textwrap.dedent("""
    import json, os, sys, time
    import numpy as np
    from types import SimpleNamespace
    from drake_baxter.ros.node import start_node
    from drake_baxter.ros.kinect import KinectTopicEstimator, TOPIC, pointcloud2_message
    from drake_baxter.scenario import load_scenario
    from drake_baxter.stations.kinect import kinect_pose
    rospy = start_node("kinect_test_client", os.environ["ROS_MASTER_URI"])
    from sensor_msgs.msg import PointCloud2, PointField
    scenario = load_scenario(None, overlay="{kinect: {enabled: true}}")
    estimator = KinectTopicEstimator(rospy, kinect_pose(scenario.kinect).GetAsMatrix4(),
                                     {arm.side: arm.q0 for arm in scenario.arms}, seed=scenario.random_seed)
    deadline = time.monotonic() + 240
    while (estimator.last is None or estimator.last[0] < %(last)r - 1e-6) and time.monotonic() < deadline:
        time.sleep(0.05)
    stamp, count, plane, boxes = estimator.last
    good = estimator.counter.accepted
    # Garbage on the same topic, from a second publisher.
    garbage = rospy.Publisher(TOPIC, PointCloud2, queue_size=10)
    while garbage.get_num_connections() == 0 and time.monotonic() < deadline:
        time.sleep(0.05)
    base = pointcloud2_message(np.full((4, 5), 1.5, np.float32), 5.0, 2.0, 1.5)
    def variant(**change):
        message = pointcloud2_message(np.full((4, 5), 1.5, np.float32), 5.0, 2.0, 1.5)
        for key, value in change.items():
            setattr(message, key, value)
        return message
    bad = [variant(fields=[f for f in base.fields if f.name != "z"]),                        # missing_field
           variant(fields=[PointField(name=f.name, offset=f.offset, datatype=8, count=1)  # bad_field
                           for f in base.fields]),
           pointcloud2_message(np.zeros((4, 5), np.float32), 5.0, 2.0, 1.5),                    # no_points (NaN only)
           variant(height=100000, width=100000, row_step=32 * 100000),                          # absurd_size
           variant(data=base.data[:-7]),                                                        # truncated
           variant(header=type(base.header)(frame_id="base"))]                                  # wrong_frame
    for message in bad:
        garbage.publish(message)
        time.sleep(0.3)
    while estimator.counter.rejected < len(bad) + 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    print(json.dumps({"stamp": stamp, "count": count, "accepted_before_garbage": good,
                      "plane": [plane.normal.tolist(), plane.offset],
                      "boxes": [[b.p_WBo_W.tolist(), b.half_extents.tolist(), b.yaw] for b in boxes],
                      "rejects": dict(estimator.counter.rejects), "accepted": estimator.counter.accepted,
                      "tracked": [b.name for b in estimator.boxes()]}), flush=True)
    rospy.signal_shutdown("done")
    os._exit(0)
""")


@pytest.mark.slow
def _run_client(script: str, env, node_log) -> str:
    """Runs a client script beside the node; its output (the node's log tail on a failure)."""
    client = subprocess.run(
        [sys.executable, "-c", script], env=env, cwd=ROOT, capture_output=True, text=True, timeout=400
    )
    assert client.returncode == 0, client.stderr[-3000:] + node_log.read_text()[-2000:]
    return client.stdout


def test_estimate_from_the_topic_equals_the_in_process_one_and_garbage_is_counted(tmp_path):
    """On a private roscore, fake-kinect's cloud of the default scene gives the estimate the in-process
    Kinect chain gives on the same frame (same box count, centres, sizes and plane to 1 mm, yaw to 0.02
    rad: the float32 camera-frame points against Drake's float32 world-frame ones); six malformed clouds
    are refused, each counted under its reason."""
    _ros()
    with node_on_private_roscore(tmp_path, ["fake-kinect", "--duration", "600"]) as (env, log, _):
        report = json.loads(_run_client(CLIENT % {"last": FRAME_AT_S}, env, log).strip().splitlines()[-1])
    assert report["rejects"] == {
        "no_points": report["rejects"]["no_points"],
        "missing_field": 1,
        "bad_field": 1,
        "absurd_size": 1,
        "truncated": 1,
        "wrong_frame": 1,
    }
    assert report["rejects"]["no_points"] in (1, 2)  # the NaN-only garbage, and the blank frame at t = 0 if seen
    assert report["accepted"] >= report["accepted_before_garbage"] >= 1
    assert report["tracked"][0] == "kinect_plane" and len(report["tracked"]) == 1 + len(report["boxes"])

    # The in-process chain on the same frame: the robot station's cloud at the message's stamp.
    scenario = load_scenario(None, overlay="{kinect: {enabled: true}}")
    diagram, station, context = held_robot_station(scenario)
    Simulator(diagram, context).AdvanceTo(report["stamp"])
    cloud = station.GetOutputPort("kinect.point_cloud").Eval(station.GetMyContextFromRoot(context)).xyzs()
    shapes = RobotShapes()
    shapes.set_arms({arm.side: arm.q0 for arm in scenario.arms})
    plane, boxes = estimate_boxes(
        cloud, EstimatorSettings(), np.random.default_rng([scenario.random_seed, report["count"]]), shapes.primitives()
    )
    assert len(boxes) == len(report["boxes"]) == 2
    normal, offset = report["plane"]
    assert abs(offset - plane.offset) < 1e-3 and np.max(np.abs(np.array(normal) - plane.normal)) < 1e-3
    for ours, (centre, half, yaw) in zip(boxes, report["boxes"]):
        assert np.max(np.abs(ours.p_WBo_W - centre)) < 1e-3
        assert np.max(np.abs(ours.half_extents - half)) < 1e-3
        assert abs(ours.yaw - yaw) < 0.02


#: The right arm swung out by its shoulder (s0 -0.5 rad from the ready pose): in the Kinect's view, clear of
#: where it starts (ours, chosen by rendering it).
SWUNG_RIGHT = [-0.5, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0]
#: The right arm's links whose origins the clouds are counted around [m] (0.1 m balls).
ARM_LINKS = ("right_lower_forearm", "right_wrist", "right_hand")


def _joint_state(q_right, q_left, *, names=None, positions=None):
    """A JointState-like message of the whole robot as Baxter lists it (head_pan first, both arms)."""
    from types import SimpleNamespace

    from drake_baxter.robot.baxter_spec import arm_joint_names

    all_names = ["head_pan"] + arm_joint_names("right") + arm_joint_names("left")
    all_positions = [0.0] + list(q_right) + list(q_left)
    return SimpleNamespace(
        name=all_names if names is None else names, position=all_positions if positions is None else positions
    )


def _garbage_joint_states(q0):
    """Four malformed JointStates, with the reasons JointStateReader must count them under."""
    good = _joint_state(q0, q0)
    nan = list(good.position)
    nan[1] = float("nan")  # right_s0
    repeated = list(good.name)
    repeated[-1] = repeated[1]
    return [
        (_joint_state(q0, q0, names=good.name[:8], positions=good.position[:8]), "bad_names"),  # no left arm
        (_joint_state(q0, q0, positions=nan), "non_finite"),
        (_joint_state(q0, q0, positions=good.position[:-1]), "wrong_count"),
        (_joint_state(q0, q0, names=repeated), "bad_names"),
    ]


def test_joint_state_reader_takes_whole_messages_and_counts_garbage_by_reason():
    """JointStateReader starts at q0, refuses each malformed message under its reason leaving the angles as
    they were, and takes a good one whole (both arms, by name, in any order)."""
    kinect = _ros()
    q0 = [0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0]
    reader = kinect.JointStateReader({"right": q0, "left": q0})
    assert reader.latest() is None and np.array_equal(reader.angles()["right"], q0)
    for message, _ in _garbage_joint_states(q0):
        assert not reader.take(message)
    assert dict(reader.rejects) == {"bad_names": 2, "non_finite": 1, "wrong_count": 1} and reader.accepted == 0
    assert reader.latest() is None and np.array_equal(reader.angles()["left"], q0)
    message = _joint_state(SWUNG_RIGHT, q0)
    message.name, message.position = message.name[::-1], message.position[::-1]
    assert reader.take(message)
    latest = reader.latest()
    assert np.array_equal(latest["right"], SWUNG_RIGHT) and np.array_equal(latest["left"], q0)


def _link_origins_W(q_right):
    """The right arm's ARM_LINKS origins in W at q_right, by Drake's forward kinematics on the station's plant."""
    scenario = load_scenario(None, overlay="{kinect: {enabled: true}}")
    _, station, _ = held_robot_station(scenario)
    plant = station.GetSubsystemByName("plant")
    context = plant.CreateDefaultContext()
    arm = plant.GetModelInstanceByName("baxter_right_arm")
    plant.SetPositions(context, arm, np.asarray(q_right, dtype=float))
    return [plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(name, arm)).translation() for name in ARM_LINKS]


def _points_near(points_W, centres, radius_m=0.1) -> int:
    """How many finite points lie within radius_m of any of the centres."""
    points = points_W[np.isfinite(points_W).all(axis=1)]
    near = np.zeros(len(points), dtype=bool)
    for centre in centres:
        near |= np.linalg.norm(points - centre, axis=1) < radius_m
    return int(near.sum())


def test_follower_renders_the_arms_at_the_given_angles():
    """fake-kinect's _ArmFollower: the frame after the right arm is given SWUNG_RIGHT has points around its
    links' new origins (Drake's forward kinematics, a fresh plant) and none left around their q0 origins; given
    nothing, the arm is rendered at q0."""
    from drake_baxter.jobs.fake_kinect import _ArmFollower

    kinect = _ros()
    scenario = load_scenario(None, overlay="{kinect: {enabled: true}}")
    diagram, station, context = held_robot_station(scenario)
    simulator = Simulator(diagram, context)
    follower = _ArmFollower(diagram, station, context, [arm.side for arm in scenario.arms])
    info = kinect_camera_info()
    from drake_baxter.stations.kinect import kinect_pose

    X_WK = kinect_pose(scenario.kinect).GetAsMatrix4()

    def cloud_at(t, angles):
        follower.advance_to(simulator, t, lambda: angles)
        depth = np.asarray(station.GetOutputPort("kinect.depth_image").Eval(station.GetMyContextFromRoot(context)).data)
        points_K = kinect.organized_points_K(depth, info.focal_x(), info.center_x(), info.center_y())
        return kinect.cloud_in_world(points_K.reshape(-1, 3), X_WK)

    q0 = {arm.side: np.asarray(arm.q0, dtype=float) for arm in scenario.arms}
    at_start, swung = _link_origins_W(q0["right"]), _link_origins_W(SWUNG_RIGHT)
    before = cloud_at(0.2, None)
    after = cloud_at(0.3, dict(q0, right=np.asarray(SWUNG_RIGHT)))
    assert _points_near(before, at_start) > 1000 and _points_near(before, swung) == 0
    assert _points_near(after, swung) > 1000 and _points_near(after, at_start) == 0


FOLLOW_CLIENT = textwrap.dedent("""
    import json, os, sys, time
    import numpy as np
    from drake_baxter.ros.node import start_node
    from drake_baxter.ros.kinect import TOPIC, JOINT_STATES
    from drake_baxter.perception.pointcloud2 import cloud_from_pointcloud2
    from drake_baxter.robot.baxter_spec import arm_joint_names
    rospy = start_node("kinect_follow_client", os.environ["ROS_MASTER_URI"])
    from sensor_msgs.msg import JointState, PointCloud2
    clouds = []
    rospy.Subscriber(TOPIC, PointCloud2, lambda m: clouds.append(m), queue_size=5, buff_size=2**24)
    deadline = time.monotonic() + 300
    def wait_for(condition):
        while not condition() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert condition(), "timed out"
    def save(name):
        np.save(os.path.join(%(out)r, name), cloud_from_pointcloud2(clouds[-1]))
    def after(count, more):
        wait_for(lambda: len(clouds) >= count + more)
    wait_for(lambda: clouds and clouds[-1].header.stamp.to_sec() > 0.15)
    save("start.npy")
    joints = rospy.Publisher(JOINT_STATES, JointState, queue_size=10)
    wait_for(lambda: joints.get_num_connections() > 0)
    q0, swung = %(q0)r, %(swung)r
    names = ["head_pan"] + arm_joint_names("right") + arm_joint_names("left")
    good = [0.0] + q0 + q0
    nan = list(good); nan[1] = float("nan")
    repeated = list(names); repeated[-1] = repeated[1]
    garbage = [JointState(name=names[:8], position=good[:8]), JointState(name=names, position=nan),
               JointState(name=names, position=good[:-1]), JointState(name=repeated, position=good)]
    for message in garbage:
        joints.publish(message)
        time.sleep(0.3)
    after(len(clouds), 3)
    save("after_garbage.npy")
    joints.publish(JointState(name=names, position=[0.0] + swung + q0))
    after(len(clouds), 3)
    save("swung.npy")
    print(json.dumps({"clouds": len(clouds)}), flush=True)
    rospy.signal_shutdown("done")
    os._exit(0)
""")


@pytest.mark.slow
def test_fake_kinect_follows_the_joint_states_and_counts_garbage(tmp_path):
    """On a private roscore, fake-kinect renders the arm where /robot/joint_states puts it: after the right
    arm is sent to SWUNG_RIGHT its cloud has points around the links' new origins (Drake's forward kinematics)
    and none around their start ones; four malformed joint states before it move nothing and are counted by
    reason in its summary line."""
    _ros()
    scenario = load_scenario(None, overlay="{kinect: {enabled: true}}")
    q0 = [float(value) for value in scenario.arms[0].q0]
    with node_on_private_roscore(tmp_path, ["fake-kinect", "--duration", "600"]) as (env, log, _):
        _run_client(FOLLOW_CLIENT % {"out": str(tmp_path), "q0": q0, "swung": SWUNG_RIGHT}, env, log)
    summary = log.read_text().strip().splitlines()[-1]
    assert summary.endswith("/robot/joint_states: 1 taken, 4 refused (bad_names 2, non_finite 1, wrong_count 1)"), (
        summary
    )
    from drake_baxter.ros.kinect import cloud_in_world
    from drake_baxter.stations.kinect import kinect_pose

    X_WK = kinect_pose(scenario.kinect).GetAsMatrix4()
    at_start, swung = _link_origins_W(q0), _link_origins_W(SWUNG_RIGHT)
    for name, near_start, near_swung in (
        ("start", True, False),
        ("after_garbage", True, False),
        ("swung", False, True),
    ):
        cloud = cloud_in_world(np.load(tmp_path / f"{name}.npy"), X_WK)
        assert (_points_near(cloud, at_start) > 1000) == near_start, name
        assert (_points_near(cloud, at_start) == 0) == (not near_start), name
        assert (_points_near(cloud, swung) > 1000) == near_swung, name
        assert (_points_near(cloud, swung) == 0) == (not near_swung), name
