"""Baxter's wrist IR range sensors over ROS: a fake Baxter publishes them, the robot-server's ROS station reads them.

``/robot/range/{side}_hand_range/state`` (sensor_msgs/Range, our ``msg/sensor_msgs/Range.msg``):
the RobotStation's ``{side}.ir_range`` (WristRangeSensor: a ray along the gripper's approach axis)
at the sensor's rate, IR_RATE_HZ (the official description's 100 Hz), radiation_type INFRARED,
min_range / max_range the sensor's (numerics/ir_range.py, with their source), frame_id
``{side}_hand_range``, stamped with this machine's clock. The reading follows REP 117: +inf with
no return, -inf nearer than min_range. field_of_view is 0 (ours: the model is one ray; the real
sensor's cone is not in the description).

On the other end (``robot-server --backend ros``), :class:`RangeInbox` checks each message (NaN,
a wrong frame or a reading inside (0, min_range) or past max_range that is not REP 117's +-inf is
refused and counted) and :class:`RangeReceiver` offers the newest reading as ``{side}.ir_range``,
+inf until the first one (no return known).
"""

from __future__ import annotations

import math
import time

import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem

from drake_baxter.numerics.ir_range import IR_MAX_RANGE_M, IR_MIN_RANGE_M, IR_RATE_HZ
from drake_baxter.robot.baxter_spec import check_side
from drake_baxter.ros.joint_bridge import Latest
from drake_baxter.ros.messages import RejectCounter, RosMessageError, message_class
from drake_baxter.validation import positive_finite

__all__ = ["RangeInbox", "RangePublisher", "RangeReceiver", "add_range_publishers", "range_frame", "range_topic"]

#: The ranger's field of view in the message [rad] (ours: one ray).
FIELD_OF_VIEW_RAD = 0.0


def range_topic(side: str) -> str:
    """Baxter's topic of one wrist range sensor."""
    return f"/robot/range/{check_side(side)}_hand_range/state"


def range_frame(side: str) -> str:
    """The frame the reading is in: the official description's range sensor frame."""
    return f"{check_side(side)}_hand_range"


class RangePublisher(LeafSystem):
    """Publishes each side's ``{side}.ir_range`` input (1) [m] at ``rate_hz`` as sensor_msgs/Range:
    ``publish(side, message)`` sends."""

    def __init__(self, sides, publish, *, rate_hz: float = IR_RATE_HZ, clock=time.time):
        super().__init__()
        self._publish, self._clock = publish, clock
        self._ports = {check_side(side): self.DeclareVectorInputPort(f"{side}.ir_range", 1) for side in sides}
        self._Range = message_class("sensor_msgs/Range")
        self.DeclarePeriodicPublishEvent(1.0 / positive_finite(rate_hz, "rate_hz"), 0.0, self._send)

    def message(self, side: str, reading_m: float, stamp_s: float):
        """The sensor_msgs/Range of one reading [m] at ``stamp_s`` (epoch seconds)."""
        message = self._Range(
            radiation_type=self._Range.INFRARED,
            field_of_view=FIELD_OF_VIEW_RAD,
            min_range=IR_MIN_RANGE_M,
            max_range=IR_MAX_RANGE_M,
            range=float(reading_m),
        )
        message.header.frame_id = range_frame(side)
        message.header.stamp.secs = int(stamp_s)
        message.header.stamp.nsecs = int(round((stamp_s - int(stamp_s)) * 1e9)) % 1_000_000_000
        return message

    def _send(self, context):
        now = self._clock()
        for side, port in self._ports.items():
            self._publish(side, self.message(side, port.Eval(context)[0], now))
        return EventStatus.Succeeded()


def add_range_publishers(builder, robot, sides, rospy, *, queue_size: int = 10) -> RangePublisher:
    """The RangePublisher of the RobotStation ``robot``'s ``{side}.ir_range`` outputs, one topic per side."""
    publishers = {
        side: rospy.Publisher(range_topic(side), message_class("sensor_msgs/Range"), queue_size=queue_size)
        for side in sides
    }
    system = builder.AddNamedSystem(
        "range_states", RangePublisher(sides, lambda side, message: publishers[side].publish(message))
    )
    for side in sides:
        builder.Connect(robot.GetOutputPort(f"{side}.ir_range"), system.GetInputPort(f"{side}.ir_range"))
    return system


class RangeInbox(RejectCounter):
    """One side's range topic callback: the newest accepted reading [m] in ``latest``; refusals counted."""

    def __init__(self, side: str):
        super().__init__()
        self._frame = range_frame(side)
        self.latest = Latest()

    def _check(self, message) -> float:
        reading = float(message.range)
        if math.isnan(reading):
            raise RosMessageError("non_finite", "range is NaN")
        if message.header.frame_id not in ("", self._frame):
            raise RosMessageError("bad_value", f"frame_id must be {self._frame!r}, got {message.header.frame_id!r}")
        if math.isfinite(reading) and not (0.0 <= reading <= float(message.max_range) + 1e-6):
            raise RosMessageError(
                "out_of_range", f"range {reading!r} m is outside [0, max_range = {message.max_range!r}] and not +-inf"
            )
        return reading

    def __call__(self, message) -> None:
        reading = self._guard(self._check, message)
        if reading is not None:
            self.latest.put(reading)


class RangeReceiver(LeafSystem):
    """The newest accepted reading of each side's RangeInbox as ``{side}.ir_range`` (1) [m], taken at
    ``rate_hz``; +inf before the first."""

    def __init__(self, inboxes: dict, *, rate_hz: float = IR_RATE_HZ, offset_s: float = 0.0):
        super().__init__()
        self._inboxes = dict(inboxes)
        self._sides = list(self._inboxes)
        self._state = self.DeclareDiscreteState(np.full(len(self._sides), np.inf))
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / positive_finite(rate_hz, "rate_hz"), offset_s, self._take)
        ticket = {self.discrete_state_ticket(self._state)}
        for i, side in enumerate(self._sides):
            self.DeclareVectorOutputPort(
                f"{side}.ir_range",
                1,
                lambda context, output, i=i: output.SetAtIndex(
                    0, context.get_discrete_state(self._state).GetAtIndex(i)
                ),
                prerequisites_of_calc=ticket,
            )

    def _take(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value().copy()
        for i, side in enumerate(self._sides):
            _, value = self._inboxes[side].latest.take()
            if value is not None:
                x[i] = value
        discrete_state.get_mutable_vector(self._state).SetFromVector(x)
