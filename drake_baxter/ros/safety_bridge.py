"""A fake Baxter's safety topics, as the Baxter SDK documents them (docs/safety.md).

Per arm:

- ``/robot/limb/{side}/collision_avoidance_state`` (baxter_core_msgs/CollisionAvoidanceState:
  ``other_arm``, ``collision_object[]``): the self-collision avoidance's state (the RobotStation's
  ``{side}.avoidance_state`` and ``{side}.collision_objects``), at SAFETY_STATE_RATE_HZ;
- ``/robot/limb/{side}/collision_detection_state`` (baxter_core_msgs/CollisionDetectionState:
  ``collision_state``): true while contact safety holds the arm after an impact
  (``{side}.collision_detection_state``);
- ``/robot/limb/{side}/suppress_collision_avoidance`` and ``.../suppress_contact_safety``
  (std_msgs/Empty): each message suppresses that arm's avoidance or contact safety for
  SUPPRESS_LAPSE_S; as in the SDK, a program keeps it suppressed by publishing faster than 5 Hz, and
  the suppression lapses when the messages stop. They drive the station's
  ``{side}.suppress_collision_avoidance`` / ``{side}.suppress_contact_safety`` inputs (present when the
  scenario turns that safety on; otherwise there is nothing to suppress and the topic is not heard).

fake-baxter turns both on by default, as a real Baxter has them (jobs/fake_baxter.py); with one
turned off in its scenario, that state says nothing is held.
"""

from __future__ import annotations

import threading
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import EventStatus, LeafSystem

from drake_baxter.robot import baxter_spec as spec
from drake_baxter.ros.messages import message_class
from drake_baxter.validation import positive_finite

__all__ = [
    "SAFETY_STATE_RATE_HZ",
    "SUPPRESS_KINDS",
    "SUPPRESS_LAPSE_S",
    "SafetyStatePublisher",
    "SuppressInbox",
    "SuppressReceiver",
    "add_safety_topics",
    "safety_topic",
]

#: The suppress topics; each drives the station input of its name.
SUPPRESS_KINDS = ("suppress_collision_avoidance", "suppress_contact_safety")
#: The rate of the two state topics on fake-baxter [Hz] (ours: as its /robot/state; four messages per
#: tick in the real-time loop).
SAFETY_STATE_RATE_HZ = 20.0
#: A suppression lasts this long after its last message [s]: the SDK asks for more than 5 Hz.
SUPPRESS_LAPSE_S = 0.2


def safety_topic(side: str, name: str) -> str:
    return f"/robot/limb/{spec.check_side(side)}/{name}"


class SuppressInbox:
    """One suppress topic's callback: the arrival time of its newest message (``clock``: seconds)."""

    def __init__(self, clock=time.monotonic):
        self._clock, self._lock = clock, threading.Lock()
        self._last = -np.inf
        self.received = 0

    def __call__(self, _message=None) -> None:
        with self._lock:
            self._last = self._clock()
            self.received += 1

    def active(self) -> bool:
        """Whether a message arrived in the last SUPPRESS_LAPSE_S."""
        with self._lock:
            return self._clock() - self._last <= SUPPRESS_LAPSE_S


class SuppressReceiver(LeafSystem):
    """Each inbox's suppression as a station input (1: 1.0 suppressed, 0.0 not), sampled at ``rate_hz``
    (phase ``offset_s``). ``inboxes``: {(side, kind): SuppressInbox}; outputs ``{side}.{kind}``."""

    def __init__(self, inboxes: dict, *, rate_hz: float, offset_s: float = 0.0):
        super().__init__()
        self._keys = list(inboxes)
        self._inboxes = inboxes
        self._state = self.DeclareDiscreteState(len(self._keys))
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / positive_finite(rate_hz, "rate_hz"), offset_s, self._take)
        for i, (side, kind) in enumerate(self._keys):
            self.DeclareVectorOutputPort(
                f"{side}.{kind}",
                1,
                lambda context, output, i=i: output.SetAtIndex(
                    0, context.get_discrete_state(self._state).GetAtIndex(i)
                ),
                prerequisites_of_calc={self.discrete_state_ticket(self._state)},
            )

    def _take(self, context, discrete_state):
        discrete_state.get_mutable_vector(self._state).SetFromVector(
            [float(self._inboxes[key].active()) for key in self._keys]
        )


class SafetyStatePublisher(LeafSystem):
    """Each arm's CollisionAvoidanceState and CollisionDetectionState at ``rate_hz``, from the station's
    ``{side}.avoidance_state`` (5), ``{side}.collision_objects`` (tuple of names; unconnected: none) and
    ``{side}.collision_detection_state`` (4). ``publish(side, topic name, message)`` sends;
    ``stamp(seconds)`` makes a header stamp (rospy.Time.from_sec) of ``clock()``."""

    def __init__(self, sides, publish, stamp, *, rate_hz: float, clock=time.time):
        super().__init__()
        self._publish, self._stamp, self._clock = publish, stamp, clock
        self._inputs = {
            side: (
                self.DeclareVectorInputPort(f"{side}.avoidance_state", 5),
                self.DeclareAbstractInputPort(f"{side}.collision_objects", AbstractValue.Make(())),
                self.DeclareVectorInputPort(f"{side}.collision_detection_state", 4),
            )
            for side in sides
        }
        self.DeclarePeriodicPublishEvent(1.0 / positive_finite(rate_hz, "rate_hz"), 0.0, self._send)

    def _send(self, context):
        stamp = self._stamp(self._clock())
        for side, (avoidance, objects, detection) in self._inputs.items():
            held_by = tuple(objects.Eval(context)) if objects.HasValue(context) else ()
            state = message_class("baxter_core_msgs/CollisionAvoidanceState")(
                other_arm=bool(avoidance.Eval(context)[1] > 0.5),
                collision_object=[str(name) for name in held_by if name],
            )
            state.header.stamp = stamp
            self._publish(side, "collision_avoidance_state", state)
            detected = message_class("baxter_core_msgs/CollisionDetectionState")(
                collision_state=bool(detection.Eval(context)[0] > 0.5)
            )
            detected.header.stamp = stamp
            self._publish(side, "collision_detection_state", detected)
        return EventStatus.Succeeded()


def add_safety_topics(
    builder,
    robot,
    sides,
    rospy,
    *,
    rate_hz: float,
    command_rate_hz: float,
    command_offset_s: float = 0.0,
    queue_size: int = 10,
) -> dict:
    """Publishes the safety states of the RobotStation ``robot`` and subscribes the suppress topics
    (module docstring), in ``builder``. Returns the inboxes {(side, kind): SuppressInbox}."""
    from std_msgs.msg import Empty

    publishers = {
        (side, name): rospy.Publisher(
            safety_topic(side, name), message_class(f"baxter_core_msgs/{kind}"), queue_size=queue_size
        )
        for side in sides
        for name, kind in (
            ("collision_avoidance_state", "CollisionAvoidanceState"),
            ("collision_detection_state", "CollisionDetectionState"),
        )
    }
    states = builder.AddNamedSystem(
        "safety_states",
        SafetyStatePublisher(
            sides,
            lambda side, name, message: publishers[side, name].publish(message),
            rospy.Time.from_sec,
            rate_hz=rate_hz,
        ),
    )
    for side in sides:
        for name in ("avoidance_state", "collision_detection_state"):
            builder.Connect(robot.GetOutputPort(f"{side}.{name}"), states.GetInputPort(f"{side}.{name}"))
        if robot.HasOutputPort(f"{side}.collision_objects"):
            builder.Connect(
                robot.GetOutputPort(f"{side}.collision_objects"), states.GetInputPort(f"{side}.collision_objects")
            )
    inboxes = {
        (side, kind): SuppressInbox()
        for side in sides
        for kind in SUPPRESS_KINDS
        if robot.HasInputPort(f"{side}.{kind}")
    }
    for (side, kind), inbox in inboxes.items():
        rospy.Subscriber(safety_topic(side, kind), Empty, inbox, queue_size=queue_size)
    if inboxes:
        receiver = builder.AddNamedSystem(
            "suppress_topics", SuppressReceiver(inboxes, rate_hz=command_rate_hz, offset_s=command_offset_s)
        )
        for side, kind in inboxes:
            builder.Connect(receiver.GetOutputPort(f"{side}.{kind}"), robot.GetInputPort(f"{side}.{kind}"))
    return inboxes
