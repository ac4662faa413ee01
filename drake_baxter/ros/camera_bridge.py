"""Baxter's camera topics as Drake systems: a fake Baxter publishes its rendered cameras, a ROS robot
station takes a (real or fake) Baxter's (issue 22, item 4).

A Baxter publishes each open camera on ``/cameras/{name}/image`` (sensor_msgs/Image, ``bgra8``: the
brief's reading; the SDK's files in /work/shared/reference do not name it) and
``/cameras/{name}/camera_info`` (sensor_msgs/CameraInfo), ``name`` one of right_hand_camera,
left_hand_camera, head_camera.

- :class:`CameraImagePublisher`: ``camera.{name}.rgb`` (ImageRgba8U, the station's held frame) ->
  one Image and one CameraInfo per camera frame period (from t = 0), stamped with the wall clock,
  ``frame_id`` the camera's name. Nothing is converted while the image topic has no subscriber
  (``has_subscribers(name)``): the render itself is the station's.
- :class:`CameraImageInbox`: one camera's image callback: the message decoded by
  :func:`~drake_baxter.perception.ros_image.rgb_from_image` (encoding, size, step, data length
  checked) and kept in ``latest``, or refused and counted by reason, as the joint states are.
- :class:`CameraImageReceiver`: the newest accepted image of each camera as ``camera.{name}.rgb``
  (ImageRgba8U, blank until the first), taken at the camera's rate, with ``camera.{name}.frames``
  (taken) and ``camera.{name}.rejected`` counts: the simulated station's camera ports, so the console
  shows a real Baxter's cameras as it shows ours.
"""

from __future__ import annotations

import threading
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem
from pydrake.systems.sensors import CameraInfo, ImageRgba8U

from drake_baxter.perception.ros_image import BAXTER_ENCODING, ImageMessageError, image_fields, rgb_from_image
from drake_baxter.ros.joint_bridge import Latest
from drake_baxter.ros.messages import RejectCounter, RosMessageError, message_class
from drake_baxter.scenario import CAMERA_NAMES, CameraConfig, validate
from drake_baxter.stations.cameras import camera_info
from drake_baxter.validation import positive_finite

__all__ = [
    "CameraImageInbox",
    "CameraImagePublisher",
    "CameraImageReceiver",
    "add_camera_publisher",
    "add_camera_receiver",
    "camera_info_fields",
    "camera_info_topic",
    "camera_topic",
    "with_baxter_cameras",
]


def camera_topic(name: str) -> str:
    return f"/cameras/{name}/image"


def camera_info_topic(name: str) -> str:
    return f"/cameras/{name}/camera_info"


def camera_info_fields(info: CameraInfo) -> dict:
    """The CameraInfo message's fields of Drake's pinhole ``info``: no distortion (plumb_bob, D zero),
    K and P from its focal lengths and principal point, R the identity."""
    fx, fy, cx, cy = info.focal_x(), info.focal_y(), info.center_x(), info.center_y()
    return {
        "height": info.height(),
        "width": info.width(),
        "distortion_model": "plumb_bob",
        "D": [0.0] * 5,
        "K": [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
        "R": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        "P": [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
    }


class CameraImagePublisher(LeafSystem):
    """Inputs ``camera.{name}.rgb`` for each of ``cameras`` ({name: (CameraInfo, rate_hz)}); each
    frame period, ``publish(name, image, info)`` with ``make_image(name, fields, stamp)`` and
    ``make_info(name, fields, stamp)`` building the messages (rospy classes in the fake Baxter)."""

    def __init__(
        self, cameras: dict, publish, make_image, make_info, *, has_subscribers=lambda name: True, clock=time.time
    ):
        super().__init__()
        self._publish, self._make_image, self._make_info = publish, make_image, make_info
        self._has_subscribers, self._clock = has_subscribers, clock
        self._ports, self._info = {}, {}
        for name, (info, rate_hz) in cameras.items():
            self._ports[name] = self.DeclareAbstractInputPort(
                f"camera.{name}.rgb", AbstractValue.Make(ImageRgba8U(info.width(), info.height()))
            )
            self._info[name] = camera_info_fields(info)
            self.DeclarePeriodicPublishEvent(
                1.0 / positive_finite(rate_hz, f"{name} rate_hz"),
                0.0,
                lambda context, name=name: self._send(context, name),
            )

    def _send(self, context, name: str):
        if self._has_subscribers(name):
            stamp = self._clock()
            fields = image_fields(self._ports[name].Eval(context).data, BAXTER_ENCODING, frame_id=name)
            self._publish(name, self._make_image(name, fields, stamp), self._make_info(name, self._info[name], stamp))
        return EventStatus.Succeeded()


class CameraImageInbox(RejectCounter):
    """One camera's image callback: accepted images (RGB, height x width x 3) in ``latest``; refused
    ones counted in ``rejects`` by reason (wrong_encoding, bad_size, wrong_size, bad_step, bad_length,
    bad_value)."""

    def __init__(self, name: str, width: int, height: int):
        super().__init__()
        self.name, self.size = name, (int(width), int(height))
        self.latest = Latest()
        self._lock = threading.Lock()

    def _check(self, message) -> np.ndarray:
        try:
            return rgb_from_image(message, camera_topic(self.name), self.size)
        except ImageMessageError as error:
            raise RosMessageError(error.reason, str(error)) from None

    def __call__(self, message) -> None:
        with self._lock:
            rgb = self._guard(self._check, message)
            if rgb is not None:
                self.latest.put(rgb)


class CameraImageReceiver(LeafSystem):
    """For each inbox of ``inboxes`` ({name: (CameraImageInbox, rate_hz)}), the newest accepted image
    as ``camera.{name}.rgb`` (ImageRgba8U, alpha 255), taken into the state at ``rate_hz`` from t = 0;
    ``camera.{name}.frames`` (images taken) and ``camera.{name}.rejected`` (refused so far)."""

    def __init__(self, inboxes: dict):
        super().__init__()
        self._inboxes = {}
        for name, (inbox, rate_hz) in inboxes.items():
            width, height = inbox.size
            image = self.DeclareAbstractState(AbstractValue.Make(ImageRgba8U(width, height)))
            counts = self.DeclareDiscreteState(np.zeros(3))  # taken count, frames, rejected
            self._inboxes[name] = (inbox, image, counts)
            self.DeclarePeriodicUnrestrictedUpdateEvent(
                1.0 / positive_finite(rate_hz, f"{name} rate_hz"),
                0.0,
                lambda context, state, name=name: self._take(context, state, name),
            )
            self.DeclareStateOutputPort(f"camera.{name}.rgb", image)
            for port, index in (("frames", 1), ("rejected", 2)):
                self.DeclareVectorOutputPort(
                    f"camera.{name}.{port}",
                    1,
                    lambda context, output, g=counts, i=index: output.SetAtIndex(
                        0, context.get_discrete_state(g).GetAtIndex(i)
                    ),
                    prerequisites_of_calc={self.discrete_state_ticket(counts)},
                )

    def _take(self, context, state, name: str):
        inbox, image, counts = self._inboxes[name]
        x = context.get_discrete_state(counts).get_value().copy()
        count, rgb = inbox.latest.take()
        if count != x[0] and rgb is not None:
            frame = state.get_mutable_abstract_state(image).get_mutable_value()
            frame.mutable_data[:, :, :3] = rgb
            frame.mutable_data[:, :, 3] = 255
            x[0], x[1] = count, x[1] + 1
        x[2] = inbox.rejected
        state.get_mutable_discrete_state(counts).SetFromVector(x)


def add_camera_publisher(builder, robot, cameras, rospy, queue_size: int = 1):
    """A fake Baxter's camera topics: a CameraImagePublisher (named ``camera_images``) of the robot
    station's ``camera.{name}.rgb`` for each of ``cameras`` (CameraConfigs); None without cameras."""
    if not cameras:
        return None
    Image, Info = message_class("sensor_msgs/Image"), message_class("sensor_msgs/CameraInfo")
    images = {c.name: rospy.Publisher(camera_topic(c.name), Image, queue_size=queue_size) for c in cameras}
    infos = {c.name: rospy.Publisher(camera_info_topic(c.name), Info, queue_size=queue_size) for c in cameras}

    def make_image(name, fields, stamp):
        message = Image(
            height=fields.height,
            width=fields.width,
            encoding=fields.encoding,
            is_bigendian=fields.is_bigendian,
            step=fields.step,
            data=fields.data,
        )
        message.header.stamp, message.header.frame_id = rospy.Time.from_sec(stamp), fields.header.frame_id
        return message

    def make_info(name, fields, stamp):
        message = Info(**fields)
        message.header.stamp, message.header.frame_id = rospy.Time.from_sec(stamp), name
        return message

    def publish(name, image, info):
        images[name].publish(image)
        infos[name].publish(info)

    publisher = builder.AddNamedSystem(
        "camera_images",
        CameraImagePublisher(
            {c.name: (camera_info(c), c.rate_hz) for c in cameras},
            publish,
            make_image,
            make_info,
            has_subscribers=lambda name: images[name].get_num_connections() + infos[name].get_num_connections() > 0,
        ),
    )
    for c in cameras:
        builder.Connect(robot.GetOutputPort(f"camera.{c.name}.rgb"), publisher.GetInputPort(f"camera.{c.name}.rgb"))
    return publisher


def with_baxter_cameras(scenario, on: bool = True):
    """A copy of ``scenario`` whose cameras are a real Baxter's: its own, or the three at their
    defaults when it names none; with ``on`` false, none (``fake-baxter --no-cameras``)."""
    import dataclasses

    cameras = (list(scenario.cameras) or [CameraConfig(name=name) for name in CAMERA_NAMES]) if on else []
    return validate(dataclasses.replace(scenario, cameras=cameras))


def add_camera_receiver(builder, cameras, rospy, queue_size: int = 1) -> dict:
    """A ROS robot's cameras in a station being built: a subscription to each of ``cameras``'
    (CameraConfigs) image topic, a CameraImageReceiver (named ``camera_images``) and its ports exported
    as ``camera.{name}.rgb``, ``.frames`` and ``.rejected`` (the simulated station's camera port, and the
    counts). Returns {name: CameraImageInbox}; nothing is added without cameras."""
    if not cameras:
        return {}

    Image = message_class("sensor_msgs/Image")
    inboxes = {c.name: CameraImageInbox(c.name, c.width, c.height) for c in cameras}
    for name, inbox in inboxes.items():
        # queue 1: only the newest image matters; a large buffer keeps one whole frame in flight.
        rospy.Subscriber(camera_topic(name), Image, inbox, queue_size=queue_size, buff_size=2**24)
    receiver = builder.AddNamedSystem(
        "camera_images", CameraImageReceiver({c.name: (inboxes[c.name], c.rate_hz) for c in cameras})
    )
    for c in cameras:
        for port in ("rgb", "frames", "rejected"):
            builder.ExportOutput(receiver.GetOutputPort(f"camera.{c.name}.{port}"), f"camera.{c.name}.{port}")
    return inboxes
