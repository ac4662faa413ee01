"""The Kinect over ROS 1 (issue 23, item 4): its cloud as the drivers publish it, and the estimator on it.

The ROS Kinect drivers (openni_launch, freenect_launch) publish ``/camera/depth_registered/points``: a
``sensor_msgs/PointCloud2`` organised as the 640 x 480 image, in the camera's optical frame
(``camera_rgb_optical_frame``: z along the optical axis, x to the right, y down: our K), with fields x,
y, z and rgb (FLOAT32 at offsets 0, 4, 8 and 16 of a 32-byte point, PCL's PointXYZRGB), ``is_dense``
false and NaN in x, y, z where a pixel has no depth.

- :func:`pointcloud2_message` makes that message from a Kinect depth image (and its colour image): what
  ``drake-baxter fake-kinect`` publishes.
- :class:`KinectTopicEstimator` subscribes to it, refuses and counts garbage (by
  :class:`~drake_baxter.perception.pointcloud2.CloudRefused`'s reason, plus ``wrong_frame`` and
  ``no_points``), takes the cloud to the world frame with the mount X_WK (the drivers' frame is the
  camera's; a real mount's X_WK comes from calibration) and runs the very estimator step of the
  in-process ObjectPoseEstimator (:func:`~drake_baxter.perception.object_pose.estimate_frame`), with the
  robot's own points removed at the angles of ``/robot/joint_states`` (the arms' q0 until it speaks).
- :class:`JointStateReader` holds the arms' latest angles from ``/robot/joint_states`` (refusing and
  counting malformed messages): what the estimator removes the robot at, and what ``fake-kinect`` renders.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from drake_baxter.perception.object_pose import EstimatorSettings, estimate_frame, initial_state, one_blas_thread
from drake_baxter.perception.pointcloud2 import FLOAT32, CloudRefused, cloud_from_pointcloud2
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.ros.messages import RejectCounter, RosMessageError, ensure_ros_python, pick_joints
from drake_baxter.systems.object_pose_estimator import RobotShapes, frame_boxes

__all__ = [
    "CAMERA_FRAME",
    "JOINT_STATES",
    "POINT_STEP",
    "TOPIC",
    "JointStateReader",
    "KinectTopicEstimator",
    "cloud_in_world",
    "organized_points_K",
    "pointcloud2_message",
]

#: The drivers' topic and frame.
TOPIC = "/camera/depth_registered/points"
CAMERA_FRAME = "camera_rgb_optical_frame"
#: The robot's measured joint angles (Baxter's, and fake-baxter's).
JOINT_STATES = "/robot/joint_states"
#: PCL's PointXYZRGB: x, y, z, a pad, rgb, 12 bytes of pad.
POINT_STEP = 32
#: rospy's socket read size for the clouds: each read allocates this much, so 16 MB (a message's size rounded
#: up) cost the receiving 0.25 to 0.33 CPU-seconds per second at 30 Hz, 256 kB 0.12 to 0.13 (docs/kinect.md).
_RECEIVE_BYTES = 2**18


def organized_points_K(depth_m: np.ndarray, f_px: float, cx: float, cy: float) -> np.ndarray:
    """The H x W x 3 float32 points in the camera frame K of a depth image [m] (H x W, 0: no depth, NaN
    there), by the pinhole model with focal length ``f_px`` and principal point (cx, cy) [px], as
    DepthImageToPointCloud computes them."""
    depth = np.asarray(depth_m, dtype=np.float32)
    if depth.ndim == 3:
        depth = depth[:, :, 0]
    height, width = depth.shape
    u = np.arange(width, dtype=np.float32)[None, :]
    v = np.arange(height, dtype=np.float32)[:, None]
    z = np.where(depth > 0, depth, np.float32(np.nan))
    return np.stack(
        [(u - np.float32(cx)) * z / np.float32(f_px), (v - np.float32(cy)) * z / np.float32(f_px), z], axis=2
    ).astype(np.float32)


def pointcloud2_message(
    depth_m: np.ndarray,
    f_px: float,
    cx: float,
    cy: float,
    *,
    rgba: np.ndarray | None = None,
    stamp_s: float = 0.0,
    seq: int = 0,
    frame_id: str = CAMERA_FRAME,
):
    """A sensor_msgs/PointCloud2 of the Kinect frame ``depth_m`` [m] (H x W) in the drivers' layout (see the
    module docstring), the colour of ``rgba`` (H x W x 4 uint8; grey without) packed into rgb."""
    ensure_ros_python(("genpy", "sensor_msgs", "std_msgs"))
    import genpy
    from sensor_msgs.msg import PointCloud2, PointField
    from std_msgs.msg import Header

    points = organized_points_K(depth_m, f_px, cx, cy)
    height, width = points.shape[:2]
    packed = np.zeros((height, width, POINT_STEP // 4), dtype="<f4")
    packed[:, :, :3] = points
    if rgba is None:
        colour = np.full((height, width), 0x808080, dtype=np.uint32)
    else:
        rgb = np.asarray(rgba)[:, :, :3].astype(np.uint32)
        colour = (rgb[:, :, 0] << 16) | (rgb[:, :, 1] << 8) | rgb[:, :, 2]
    packed[:, :, 4] = colour.view("<f4")
    fields = [
        PointField(name=name, offset=offset, datatype=FLOAT32, count=1)
        for name, offset in (("x", 0), ("y", 4), ("z", 8), ("rgb", 16))
    ]
    header = Header(seq=seq, stamp=genpy.Time.from_sec(stamp_s), frame_id=frame_id)
    return PointCloud2(
        header=header,
        height=height,
        width=width,
        fields=fields,
        is_bigendian=False,
        point_step=POINT_STEP,
        row_step=POINT_STEP * width,
        data=packed.tobytes(),
        is_dense=False,
    )


def cloud_in_world(points_K: np.ndarray, X_WK: np.ndarray) -> np.ndarray:
    """The N x 3 points of K (NaN rows kept) in W, by the 4 x 4 pose X_WK."""
    X = np.asarray(X_WK, dtype=float)
    return np.asarray(points_K, dtype=float) @ X[:3, :3].T + X[:3, 3]


class JointStateReader(RejectCounter):
    """The arms' latest angles from sensor_msgs/JointState messages (``/robot/joint_states``).

    A message is taken whole or refused whole: each arm of ``q0`` must have its seven joints, by name, with
    finite positions (:func:`~drake_baxter.ros.messages.pick_joints`); refused ones are counted in
    ``rejects`` by reason and leave the angles as they were.

    Args:
        q0: side -> the arm's 7 angles [rad] until a message is taken.
    """

    def __init__(self, q0: dict):
        super().__init__()
        self._q = {side: np.asarray(q, dtype=float).copy() for side, q in q0.items()}
        self._lock = threading.Lock()

    def take(self, message) -> bool:
        """Takes one JointState message (a rospy callback); False (and its reason counted) if refused."""
        angles = self._guard(
            lambda msg: {side: pick_joints(msg.name, list(msg.position), side, "joint state") for side in self._q},
            message,
        )
        if angles is None:
            return False
        with self._lock:
            self._q = angles
        return True

    def angles(self) -> dict:
        """side -> the latest taken 7 angles [rad] (q0 before any), a copy."""
        with self._lock:
            return {side: q.copy() for side, q in self._q.items()}

    def latest(self) -> dict | None:
        """The latest taken angles (as :meth:`angles`), None before any message is taken."""
        return self.angles() if self.accepted else None

    def subscribe(self, rospy, topic: str = JOINT_STATES):
        """A rospy Subscriber feeding ``topic`` to :meth:`take` (the caller unregisters it)."""
        ensure_ros_python(("sensor_msgs",))
        from sensor_msgs.msg import JointState

        return rospy.Subscriber(topic, JointState, self.take, queue_size=1)


class KinectTopicEstimator:
    """The object pose estimator on ``/camera/depth_registered/points`` (see the module docstring).

    Each accepted cloud is one estimator frame, taken in rospy's callback thread; while one is being
    estimated, newer clouds wait in a queue of one (older ones are dropped, as a live sensor's should be).

    Args:
        rospy: the started rospy module (:func:`drake_baxter.ros.node.start_node`).
        X_WK: the camera's pose in the world (4 x 4).
        q0: side -> the arms' 7 angles [rad] to remove the robot at until /robot/joint_states speaks.
        settings, seed: the estimator's (the scenario's random_seed, as in-process).
        robot: False: no robot removal.
        expected_frame: clouds in another frame are refused (``wrong_frame``).
    """

    def __init__(
        self,
        rospy,
        X_WK: np.ndarray,
        q0: dict,
        *,
        settings: EstimatorSettings | None = None,
        seed: int = 0,
        robot: bool = True,
        expected_frame: str = CAMERA_FRAME,
        topic: str = TOPIC,
    ):
        ensure_ros_python(("sensor_msgs",))
        from sensor_msgs.msg import PointCloud2

        self._X_WK = np.asarray(X_WK, dtype=float)
        self._settings = EstimatorSettings() if settings is None else settings
        self._seed, self._frame = seed, expected_frame
        self._robot = RobotShapes() if robot else None
        self.joints = JointStateReader({side: q for side, q in q0.items() if side in spec.SIDES})
        self.counter = RejectCounter()  #: clouds taken and refused (by reason)
        self._lock = threading.Lock()
        self._state = initial_state()
        self.last = None  #: (stamp [s], frame number, plane, EstimatedBoxes) of the last frame estimated
        #: CPU time of each frame's estimate [s], of the callback's thread only: a process clock would add
        #: whatever else runs meanwhile in the process (rospy's transport, a publisher beside it).
        self.frame_seconds: list[float] = []
        self._subscribers = [
            rospy.Subscriber(topic, PointCloud2, self._on_cloud, queue_size=1, buff_size=_RECEIVE_BYTES),
            self.joints.subscribe(rospy),
        ]

    def check(self, message) -> np.ndarray:
        """The message's points with a depth, in W (N x 3); CloudRefused naming the reason."""
        cloud = cloud_from_pointcloud2(message, TOPIC)
        frame = getattr(getattr(message, "header", None), "frame_id", None)
        if frame != self._frame:
            raise CloudRefused("wrong_frame", f"{TOPIC}: frame {frame!r}, expected {self._frame!r}")
        finite = np.isfinite(cloud).all(axis=1)
        if not finite.any():
            raise CloudRefused("no_points", f"{TOPIC}: no point has a depth ({len(cloud)} NaN points)")
        return cloud_in_world(cloud[finite], self._X_WK)  # the NaN rows dropped first: crop would drop them

    def _on_cloud(self, message) -> None:
        try:
            with one_blas_thread():  # the transform to W's product too
                cloud = self.check(message)
        except CloudRefused as error:
            self.counter.rejects[error.reason] += 1
            return
        except RosMessageError as error:
            self.counter.rejects[error.reason] += 1
            return
        self.counter.accepted += 1
        self.estimate(cloud, message.header.stamp.to_sec())

    def estimate(self, cloud_W: np.ndarray, stamp_s: float) -> None:
        """One estimator frame on a checked cloud in W (what the callback does with an accepted message)."""
        with self._lock:
            start = time.thread_time()
            robot = []
            if self._robot is not None:
                self._robot.set_arms(self.joints.angles())
                robot = self._robot.primitives()
            count = self._state[1]
            self._state, plane, boxes = estimate_frame(self._state, cloud_W, self._settings, self._seed, robot)
            self.last = (stamp_s, count, plane, boxes)
            self.frame_seconds.append(time.thread_time() - start)

    def boxes(self) -> tuple:
        """The planes' and the tracked boxes (OrientedBox: ``kinect_plane``, ``kinect_plane_<identity>`` and
        ``kinect_<identity>``), as the in-process estimator's ``boxes`` port offers them."""
        with self._lock:
            return frame_boxes(self._state)

    def close(self) -> None:
        for subscriber in self._subscribers:
            subscriber.unregister()
