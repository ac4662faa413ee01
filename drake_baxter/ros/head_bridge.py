"""A fake Baxter's head topics as the Baxter SDK's ``Head`` (baxter_interface/head.py) uses them.

- ``/robot/head/command_head_pan`` (baxter_core_msgs/HeadPanCommand): target [rad] within the
  head_pan joint's limits, speed_ratio in [0, 1] (the message's MIN/MAX_SPEED_RATIO), and
  enable_pan_request (0 disable: later targets are not followed; 1 enable; 2 leave as is). A
  non-finite value, a target past the limits, a ratio outside [0, 1] or another request is refused
  and counted. The RobotStation's HeadPanServo turns the head (``head.pan_command``).
- ``/robot/head/command_head_nod`` (std_msgs/Bool): true starts a nod: ``isNodding`` is true for
  NOD_DURATION_S (ours), no joint moves (our model's head_nod is fixed, as in the official description).
- ``/robot/head/head_state`` (baxter_core_msgs/HeadState): pan [rad], isTurning, isNodding,
  isPanEnabled, at the robot's state rate (:class:`HeadStatePublisher`).

The robot-server's side of the same topics (``--backend ros``, the console's head keys):
:class:`HeadPanPublisher` sends ``head.pan_command`` as HeadPanCommand, :class:`HeadStateReceiver`
reads HeadState back as ``head.pan_state``.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem

from drake_baxter.ros.joint_bridge import Latest
from drake_baxter.ros.messages import RejectCounter, RosMessageError, message_class
from drake_baxter.validation import positive_finite

__all__ = [
    "HEAD_NOD_TOPIC",
    "HEAD_PAN_TOPIC",
    "HEAD_STATE_TOPIC",
    "NOD_DURATION_S",
    "HeadCommandReceiver",
    "HeadInbox",
    "HeadPanPublisher",
    "HeadStatePublisher",
    "HeadStateReceiver",
]

HEAD_PAN_TOPIC = "/robot/head/command_head_pan"
HEAD_NOD_TOPIC = "/robot/head/command_head_nod"
HEAD_STATE_TOPIC = "/robot/head/head_state"
#: How long a nod shows in isNodding (ours) [s].
NOD_DURATION_S = 1.0


class HeadInbox(RejectCounter):
    """The head's command callbacks: the newest accepted (target, speed_ratio) in ``latest``,
    ``pan_enabled``, and the wall time a nod ends; refusals counted by reason."""

    def __init__(self, lower: float, upper: float, clock=time.monotonic):
        super().__init__()
        self._lower, self._upper, self._clock = float(lower), float(upper), clock
        self.latest = Latest()
        self.pan_enabled = True
        self._nod_until = -math.inf
        self._lock = threading.Lock()

    def _check_pan(self, message) -> tuple[float, float, int]:
        target, ratio, request = message.target, message.speed_ratio, message.enable_pan_request
        if not (math.isfinite(target) and math.isfinite(ratio)):
            raise RosMessageError("non_finite", f"head pan target and speed must be finite, got {target!r}, {ratio!r}")
        if not self._lower <= target <= self._upper:
            raise RosMessageError(
                "out_of_range",
                f"head pan target {target:.4f} rad is past the joint limits [{self._lower:.4f}, {self._upper:.4f}]",
            )
        if not 0.0 <= ratio <= 1.0:
            raise RosMessageError("out_of_range", f"speed_ratio must be in [0, 1], got {ratio!r}")
        if request not in (0, 1, 2):
            raise RosMessageError("bad_value", f"enable_pan_request must be 0, 1 or 2, got {request!r}")
        return float(target), float(ratio), int(request)

    def pan(self, message) -> None:
        with self._lock:
            checked = self._guard(self._check_pan, message)
            if checked is None:
                return
            target, ratio, request = checked
            if request != 2:
                self.pan_enabled = request == 1
            if self.pan_enabled:
                self.latest.put((target, ratio))

    def nod(self, message) -> None:
        with self._lock:
            self.accepted += 1
            if message.data and not self.nodding():
                self._nod_until = self._clock() + NOD_DURATION_S

    def nodding(self) -> bool:
        return self._clock() < self._nod_until


class HeadCommandReceiver(LeafSystem):
    """The newest accepted head pan command as ``head.pan_command`` (2: target [rad], speed_ratio),
    taken at ``rate_hz`` (phase ``offset_s``); before the first, ``pan0`` at speed 0 (hold)."""

    def __init__(self, inbox: HeadInbox, *, rate_hz: float, offset_s: float = 0.0, pan0: float = 0.0):
        super().__init__()
        self._inbox = inbox
        # target, speed ratio, taken count, delivered
        self._state = self.DeclareDiscreteState(np.array([pan0, 0.0, 0.0, 0.0]))
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / positive_finite(rate_hz, "rate_hz"), offset_s, self._take)
        ticket = {self.discrete_state_ticket(self._state)}
        self.DeclareVectorOutputPort(
            "head.pan_command",
            2,
            lambda context, output: output.SetFromVector(context.get_discrete_state(self._state).get_value()[:2]),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "head.pan_delivered",
            1,
            lambda context, output: output.SetAtIndex(0, context.get_discrete_state(self._state).GetAtIndex(3)),
            prerequisites_of_calc=ticket,
        )

    def _take(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value().copy()
        count, value = self._inbox.latest.take()
        if count != x[2] and value is not None:
            x[0], x[1], x[2], x[3] = value[0], value[1], count, x[3] + 1
        discrete_state.get_mutable_vector(self._state).SetFromVector(x)


class HeadStatePublisher(LeafSystem):
    """``/robot/head/head_state`` at ``rate_hz`` from ``head.pan_state`` (2: pan, is_turning) and the
    inbox's nod and pan enable. ``publish(message)`` sends."""

    def __init__(self, inbox: HeadInbox, publish, *, rate_hz: float):
        super().__init__()
        self._inbox, self._publish = inbox, publish
        self._pan_state = self.DeclareVectorInputPort("head.pan_state", 2)
        self.DeclarePeriodicPublishEvent(1.0 / positive_finite(rate_hz, "rate_hz"), 0.0, self._send)

    def _send(self, context):
        pan, turning = self._pan_state.Eval(context)
        self._publish(
            message_class("baxter_core_msgs/HeadState")(
                pan=float(pan),
                isTurning=bool(turning > 0.5),
                isNodding=self._inbox.nodding(),
                isPanEnabled=self._inbox.pan_enabled,
            )
        )
        return EventStatus.Succeeded()


class HeadPanPublisher(LeafSystem):
    """The robot-server's side (``--backend ros`` with the console's views): ``head.pan_command`` (2:
    target [rad], speed_ratio) published as a ``baxter_core_msgs/HeadPanCommand`` (enable_pan_request 1)
    with ``publish(message)`` at ``rate_hz``, each time it changes; nothing while the ratio is 0 (the
    hold before the operator's first command). ``published`` counts the messages sent."""

    def __init__(self, publish, *, rate_hz: float):
        super().__init__()
        self._publish = publish
        self._command = self.DeclareVectorInputPort("head.pan_command", 2)
        self.DeclarePeriodicPublishEvent(1.0 / positive_finite(rate_hz, "rate_hz"), 0.0, self._send)
        self._last = None
        self.published = 0

    def _send(self, context):
        target, ratio = (float(x) for x in self._command.Eval(context))
        if ratio > 0.0 and (target, ratio) != self._last and math.isfinite(target) and math.isfinite(ratio):
            self._publish(
                message_class("baxter_core_msgs/HeadPanCommand")(target=target, speed_ratio=ratio, enable_pan_request=1)
            )
            self._last = (target, ratio)
            self.published += 1
        return EventStatus.Succeeded()


class HeadStateReceiver(LeafSystem):
    """``/robot/head/head_state`` as ``head.pan_state`` (2: pan [rad], is_turning), taken at ``rate_hz``
    from ``latest`` (a Latest the subscription's callback puts (pan, isTurning) in); NaN before the
    first, and for a non-finite pan."""

    def __init__(self, latest: Latest, *, rate_hz: float):
        super().__init__()
        self._latest = latest
        self._state = self.DeclareDiscreteState(np.array([np.nan, 0.0]))
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / positive_finite(rate_hz, "rate_hz"), 0.0, self._take)
        self.DeclareStateOutputPort("head.pan_state", self._state)

    def _take(self, context, discrete_state):
        _, value = self._latest.take()
        if value is not None:
            pan, turning = value
            discrete_state.get_mutable_vector(self._state).SetFromVector(
                [pan if math.isfinite(pan) else np.nan, 1.0 if turning else 0.0]
            )
