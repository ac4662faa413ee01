"""A fake Baxter's wrist IR range sensors on the topics a Baxter publishes them on.

``/robot/range/{side}_hand_range/state`` (sensor_msgs/Range, our ``msg/sensor_msgs/Range.msg``):
the RobotStation's ``{side}.ir_range`` (WristRangeSensor: a ray along the gripper's approach axis)
at the sensor's rate, IR_RATE_HZ (the official description's 100 Hz), radiation_type INFRARED,
min_range / max_range the sensor's (numerics/ir_range.py, with their source), frame_id
``{side}_hand_range``, stamped with this machine's clock. The reading follows REP 117: +inf with
no return, -inf nearer than min_range. field_of_view is 0 (ours: the model is one ray; the real
sensor's cone is not in the description).
"""

from __future__ import annotations

import time

from pydrake.systems.framework import EventStatus, LeafSystem

from drake_baxter.numerics.ir_range import IR_MAX_RANGE_M, IR_MIN_RANGE_M, IR_RATE_HZ
from drake_baxter.robot.baxter_spec import check_side
from drake_baxter.ros.messages import message_class
from drake_baxter.validation import positive_finite

__all__ = ["RangePublisher", "add_range_publishers", "range_frame", "range_topic"]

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
        message = self._Range(radiation_type=self._Range.INFRARED, field_of_view=FIELD_OF_VIEW_RAD,
                              min_range=IR_MIN_RANGE_M, max_range=IR_MAX_RANGE_M, range=float(reading_m))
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
    publishers = {side: rospy.Publisher(range_topic(side), message_class("sensor_msgs/Range"), queue_size=queue_size)
                  for side in sides}
    system = builder.AddNamedSystem("range_states", RangePublisher(
        sides, lambda side, message: publishers[side].publish(message)))
    for side in sides:
        builder.Connect(robot.GetOutputPort(f"{side}.ir_range"), system.GetInputPort(f"{side}.ir_range"))
    return system
