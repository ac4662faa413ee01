"""Baxter's joint topics as Drake systems: the commands we publish or take, the joint states we take or publish.

The Baxter SDK's contract (topics and types of the SDK, checked by md5 in tests/test_ros_messages.py):

- ``/robot/limb/{side}/joint_command`` (baxter_core_msgs/JointCommand): one arm's set points by
  joint name; in POSITION_MODE, radians. Commands must keep coming: after 0.2 s without one the
  arm leaves position mode and holds.
- ``/robot/joint_states`` (sensor_msgs/JointState): every joint of the robot (both arms, the head,
  the grippers' fingers ``{r,l}_gripper_{l,r}_finger_joint``, m) in one message, in the robot's own
  order, so each arm's seven (and its two fingers, when listed) are picked by name.

rospy calls its callbacks on its own threads; a callback here only checks the message and puts it
in a :class:`Latest` box; the simulator's periodic updates take the newest value from the box into
the Context (like SocketLink, the ROS connection lives outside the Context: one simulation at a
time, paced at real time). A message that fails a check is counted by reason and never reaches an
output port.

Systems (``sides``: the arms driven; every port name is ``{side}.{signal}``):

- :class:`JointStateReceiver`: /robot/joint_states -> ``state`` (14: q [rad], v [rad/s]),
  ``q_measured`` (7), ``gripper_state`` (4: the fingers' q_l, q_r [m], v_l, v_r [m/s]; open until a
  message lists them), ``state_age`` [s], ``state_delivered``, ``state_rejected`` (1 each);
- :class:`JointCommandPublisher`: ``desired_state`` (14), ``timed_out`` (1), ``command_delivered``
  (1), ``state_age`` (1) -> a JointCommand per tick while the command and the robot's state are
  fresh; ``commands_published`` (1);
- :class:`JointStatePublisher`: ``q_measured`` (7), ``state`` (14), ``gripper_state`` (4), ``effort`` (7)
  and ``head.pan_state`` -> one JointState of the whole robot (positions, velocities, efforts) per tick.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
from pydrake.systems.framework import BasicVector, EventStatus, LeafSystem

from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import READY_POSE
from drake_baxter.ros.messages import (
    POSITION_MODE,
    RejectCounter,
    RosMessageError,
    joint_command,
    pick_joints,
)
from drake_baxter.validation import positive_finite

__all__ = [
    "JOINT_STATES_TOPIC",
    "JointCommandPublisher",
    "JointStateFilter",
    "JointStatePublisher",
    "JointStateReceiver",
    "Latest",
    "command_topic",
    "max_difference",
    "robot_joint_names",
]

JOINT_STATES_TOPIC = "/robot/joint_states"
#: Joints a Baxter lists beyond the arms (gripper fingers are absent without grippers).
_HEAD_JOINTS = ("head_nod", "head_pan")
#: The fingers of an open gripper: [q_l, q_r, v_l, v_r] [m, m/s].
_OPEN_FINGERS = np.array([spec.FINGER_STROKE, -spec.FINGER_STROKE, 0.0, 0.0])


def command_topic(side: str) -> str:
    return f"/robot/limb/{spec.check_side(side)}/joint_command"


def robot_joint_names() -> list[str]:
    """What a fake Baxter lists in its joint states: the head, each arm's joints sorted by name
    (Baxter's own order is by name too; a subscriber must match names, never positions), then the
    fingers of the left and the right gripper."""
    return [
        *_HEAD_JOINTS,
        *sorted(spec.arm_joint_names("left")),
        *sorted(spec.arm_joint_names("right")),
        *spec.finger_joint_names("left"),
        *spec.finger_joint_names("right"),
    ]


def _pick_fingers(names: list, position: list, velocity: list, side: str) -> np.ndarray | None:
    """[q_l, q_r, v_l, v_r] of the side's fingers, or None when the message does not list both with
    finite values (a Baxter without that gripper)."""
    wanted = spec.finger_joint_names(side)
    if not all(name in names for name in wanted):
        return None
    q = [position[names.index(name)] for name in wanted]
    v = [velocity[names.index(name)] for name in wanted] if velocity else [0.0, 0.0]
    fingers = np.array(q + v, dtype=float)
    return fingers if np.all(np.isfinite(fingers)) else None


class Latest:
    """The newest value put by ROS callbacks, with how many were put; thread safe."""

    def __init__(self):
        self._lock = threading.Lock()
        self._value = None
        self.count = 0

    def put(self, value) -> None:
        with self._lock:
            self._value = value
            self.count += 1

    def take(self) -> tuple[int, object]:
        with self._lock:
            return self.count, self._value


class JointStateFilter(RejectCounter):
    """The /robot/joint_states callback: checks each message and keeps the newest good one.

    Refused, counted in ``rejects`` by reason: a wrong count of positions (or velocities) for the
    names, a repeated or missing arm joint, a non-finite value of a driven arm, a stamp more than
    ``max_age_s`` away from this machine's clock ("stale": ROS needs the two clocks synchronised, as
    the Baxter SDK's setup does with NTP), or a stamp not after the last accepted one
    ("out_of_order"). An unstamped message (stamp 0) is judged by arrival only. The value kept is
    ``{side: (q, v)}``; v is the message's velocity, or, when the message has none, the difference
    of the last two accepted positions over their stamps (0 for the first).
    """

    def __init__(self, sides, max_age_s: float, clock=time.time):
        super().__init__()
        self.sides = [spec.check_side(side) for side in sides]
        self.max_age_s = positive_finite(max_age_s, "max_age_s")
        self._clock = clock
        self._lock = threading.Lock()
        self.latest = Latest()
        #: {side: [q_l, q_r, v_l, v_r]} of the fingers listed in the newest accepted message.
        self.latest_fingers = Latest()
        self._last: tuple[float, dict] | None = None  # (stamp, {side: q}) of the last accepted message

    def __call__(self, message) -> None:
        with self._lock:
            value = self._guard(self._check, message)
            if value is None:
                return
            self.latest.put(value)
            names, position, velocity = list(message.name), list(message.position), list(message.velocity)
            fingers = {side: _pick_fingers(names, position, velocity, side) for side in self.sides}
            fingers = {side: value for side, value in fingers.items() if value is not None}
            if fingers:
                self.latest_fingers.put(fingers)

    def _check(self, message) -> dict:
        stamp = message.header.stamp.to_sec()
        if stamp > 0.0:
            lag = self._clock() - stamp
            if not abs(lag) <= self.max_age_s:
                raise RosMessageError("stale", f"joint state stamped {lag:.3f} s before now")
            if self._last is not None and stamp <= self._last[0]:
                raise RosMessageError("out_of_order", f"joint state stamp {stamp} is not after {self._last[0]}")
        else:
            stamp = self._clock()
        names, velocity = list(message.name), list(message.velocity)
        if velocity and len(velocity) != len(names):
            raise RosMessageError("wrong_count", f"joint state has {len(velocity)} velocities for {len(names)} names")
        value = {}
        for side in self.sides:
            q = pick_joints(names, list(message.position), side, "joint state")
            if velocity:
                v = pick_joints(names, velocity, side, "joint state velocity")
            elif self._last is not None:
                v = (q - self._last[1][side]) / (stamp - self._last[0])
            else:
                v = np.zeros(7)
            value[side] = (q, v)
        self._last = (stamp, {side: q for side, (q, _) in value.items()})
        return value


def _shared_group_outputs(system: LeafSystem, sides, group, names: dict[str, int]) -> None:
    """Per side, one 1-wide output per entry of a shared discrete group (same value for each arm)."""
    for side in sides:
        for name, index in names.items():

            def calc(context, output, index=index):
                output.SetAtIndex(0, context.get_discrete_state(group).GetAtIndex(index))

            system.DeclareVectorOutputPort(
                f"{side}.{name}", 1, calc, prerequisites_of_calc={system.discrete_state_ticket(group)}
            )


class JointStateReceiver(LeafSystem):
    """Takes the newest accepted /robot/joint_states into the Context at ``rate_hz`` (phase
    ``offset_s``); before the first one, each arm reads its ``q0`` at rest. ``state_age`` is the time
    since the newest one was taken, on this simulator's clock."""

    def __init__(self, joint_filter: JointStateFilter, q0: dict, *, rate_hz: float, offset_s: float = 0.0):
        super().__init__()
        self._filter = joint_filter
        self._sides = list(joint_filter.sides)
        self._states = {
            side: self.DeclareDiscreteState(np.concatenate([np.asarray(q0[side], float), np.zeros(7)]))
            for side in self._sides
        }
        self._fingers = {side: self.DeclareDiscreteState(_OPEN_FINGERS) for side in self._sides}
        # taken count, time taken, delivered, rejected
        self._counts = self.DeclareDiscreteState(np.array([0.0, 0.0, 0.0, 0.0]))
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / positive_finite(rate_hz, "rate_hz"), offset_s, self._take)
        for side in self._sides:
            group = self._states[side]
            self.DeclareStateOutputPort(f"{side}.state", group)
            self.DeclareStateOutputPort(f"{side}.gripper_state", self._fingers[side])
            self.DeclareVectorOutputPort(
                f"{side}.q_measured",
                7,
                lambda context, output, g=group: output.SetFromVector(context.get_discrete_state(g).get_value()[:7]),
                prerequisites_of_calc={self.discrete_state_ticket(group)},
            )
            self.DeclareVectorOutputPort(
                f"{side}.state_age",
                1,
                self._calc_age,
                prerequisites_of_calc={self.time_ticket(), self.discrete_state_ticket(self._counts)},
            )
        _shared_group_outputs(self, self._sides, self._counts, {"state_delivered": 2, "state_rejected": 3})

    def _take(self, context, discrete_state):
        counts = context.get_discrete_state(self._counts).get_value().copy()
        count, value = self._filter.latest.take()
        if count != counts[0] and value is not None:
            for side, (q, v) in value.items():
                discrete_state.get_mutable_vector(self._states[side]).SetFromVector(np.concatenate([q, v]))
            counts[:3] = count, context.get_time(), counts[2] + 1
            _, fingers = self._filter.latest_fingers.take()
            for side, value in (fingers or {}).items():
                discrete_state.get_mutable_vector(self._fingers[side]).SetFromVector(value)
        counts[3] = self._filter.rejected
        discrete_state.get_mutable_vector(self._counts).SetFromVector(counts)

    def _calc_age(self, context, output: BasicVector):
        output.SetAtIndex(0, context.get_time() - context.get_discrete_state(self._counts).GetAtIndex(1))


class JointCommandPublisher(LeafSystem):
    """Publishes each arm's guarded command (``desired_state``'s q) as a POSITION_MODE JointCommand
    at ``rate_hz`` (phase ``offset_s``), once the first operator command has been delivered, only
    while the guard has not timed out (when the operator's commands stop, so do ours, and Baxter
    holds after its own 0.2 s) and only while the robot's newest joint state is at most
    ``max_state_age_s`` old (a robot that stopped answering is not driven blind).
    ``publish(side, message)`` sends (rospy publishers in the bridge)."""

    def __init__(self, sides, publish, *, rate_hz: float, max_state_age_s: float, offset_s: float = 0.0):
        super().__init__()
        self._sides = [spec.check_side(side) for side in sides]
        self._publish = publish
        self._max_state_age = positive_finite(max_state_age_s, "max_state_age_s")
        self._inputs = {
            side: (
                self.DeclareVectorInputPort(f"{side}.desired_state", 14),
                self.DeclareVectorInputPort(f"{side}.timed_out", 1),
                self.DeclareVectorInputPort(f"{side}.command_delivered", 1),
                self.DeclareVectorInputPort(f"{side}.state_age", 1),
            )
            for side in self._sides
        }
        self._published = {side: self.DeclareDiscreteState(1) for side in self._sides}
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / positive_finite(rate_hz, "rate_hz"), offset_s, self._send)
        for side in self._sides:
            self.DeclareStateOutputPort(f"{side}.commands_published", self._published[side])

    def _send(self, context, discrete_state):
        for side, (desired, timed_out, delivered, state_age) in self._inputs.items():
            q = desired.Eval(context)[:7]
            if (
                delivered.Eval(context)[0] < 1
                or timed_out.Eval(context)[0] > 0.5
                or not np.all(np.isfinite(q))
                or not state_age.Eval(context)[0] <= self._max_state_age
            ):
                continue
            self._publish(side, joint_command(side, q, POSITION_MODE))
            count = discrete_state.get_mutable_vector(self._published[side])
            count.SetAtIndex(0, count.GetAtIndex(0) + 1.0)


class JointStatePublisher(LeafSystem):
    """A fake Baxter's /robot/joint_states: at ``rate_hz`` one JointState of every joint of
    :func:`robot_joint_names`, stamped with this machine's clock: the driven arms' positions from their
    ``q_measured`` inputs (7: what the robot's encoders measure, the RobotStation's ``{side}.q_measured``,
    so with ``robot.joint_sensing: rethink_spec`` the sensed angles, not the plant's), their velocities
    from ``state`` (14, the plant's) and their ``effort`` (7, the plant's joint torques [N m]), the others
    at the ready pose they are held at (effort 0), the head_pan from ``head.pan_state`` (2: pan [rad],
    is_turning; unconnected 0), head_nod at 0. ``publish(message)`` sends; ``make_message(names,
    position, velocity, effort, stamp)`` builds a sensor_msgs/JointState."""

    def __init__(self, sides, publish, make_message, *, rate_hz: float, clock=time.time):
        super().__init__()
        self._publish, self._make, self._clock = publish, make_message, clock
        self._names = robot_joint_names()
        self._inputs = {
            spec.check_side(side): (
                self.DeclareVectorInputPort(f"{side}.q_measured", 7),
                self.DeclareVectorInputPort(f"{side}.state", 14),
                self.DeclareVectorInputPort(f"{side}.gripper_state", 4),
                self.DeclareVectorInputPort(f"{side}.effort", 7),
            )
            for side in sides
        }
        self._head = self.DeclareVectorInputPort("head.pan_state", 2)
        # An arm not driven holds its ready pose and its gripper open (the RobotStation's).
        self._held = {
            side: {
                **dict(zip(spec.arm_joint_names(side), READY_POSE[side])),
                **dict(zip(spec.finger_joint_names(side), _OPEN_FINGERS[:2])),
            }
            for side in spec.SIDES
        }
        self.DeclarePeriodicPublishEvent(1.0 / positive_finite(rate_hz, "rate_hz"), 0.0, self._send)

    def _send(self, context):
        q = {name: 0.0 for name in _HEAD_JOINTS}
        if self._head.HasValue(context):
            q["head_pan"] = float(self._head.Eval(context)[0])
        v = dict.fromkeys(self._names, 0.0)
        effort = dict.fromkeys(self._names, 0.0)
        for side in spec.SIDES:
            q.update(self._held[side])
        for side, (measured, state, fingers, torque) in self._inputs.items():
            x, f = state.Eval(context), fingers.Eval(context)
            names, finger_names = spec.arm_joint_names(side), spec.finger_joint_names(side)
            q.update(zip(names, measured.Eval(context)))
            v.update(zip(names, x[7:]))
            effort.update(zip(names, torque.Eval(context)))
            q.update(zip(finger_names, f[:2]))
            v.update(zip(finger_names, f[2:]))
        self._publish(
            self._make(
                self._names,
                [float(q[n]) for n in self._names],
                [float(v[n]) for n in self._names],
                [float(effort[n]) for n in self._names],
                self._clock(),
            )
        )
        return EventStatus.Succeeded()


def max_difference(q, q0) -> float:
    """Largest |q - q0| [rad] (``math.inf`` when q is not finite)."""
    difference = np.abs(np.asarray(q, float) - np.asarray(q0, float))
    return float(difference.max()) if np.all(np.isfinite(difference)) else math.inf
