"""A fake Baxter's limb topics as the Baxter SDK's ``Limb`` (baxter_interface/limb.py) uses them.

- ``/robot/limb/{side}/joint_command`` (JointCommand): POSITION_MODE (1) moves each named joint to
  its set point at the speed ratio times the joint's speed limit, RAW_POSITION_MODE (4) sets it
  directly, VELOCITY_MODE (2) integrates the named joints' rates [rad/s] (the others stand still);
  TORQUE_MODE (3) is refused by name ("torque_mode"): our plant's arms are position servos. A
  command may name any subset of the arm's joints (the SDK's joint_position_keyboard sends one);
  the others keep their set points. Position targets are clipped to the joint limits, as Baxter
  does; a velocity-mode set point stops at them.
- ``/robot/limb/{side}/joint_command_timeout`` (std_msgs/Float64, s): once the newest command is that
  old, the arm leaves velocity mode and holds where it is (0.2 s until set, Baxter's default);
  accepted in (0, 10] s (our bound).
- ``/robot/limb/{side}/set_speed_ratio`` (std_msgs/Float64): the position mode's speed, a ratio of the
  joint speed limits, clipped to [0, 1] as the SDK documents (0.3 until set, the SDK's default).
- ``/robot/limb/{side}/endpoint_state`` (EndpointState): the ``{side}_gripper`` frame's pose in
  ``base`` (our DH kinematics), its twist J(q) v and the wrench the plant's contacts put on the arm,
  referred to the gripper's origin: the least-squares W with J^T W = tau_contact (our estimate;
  Baxter estimates its endpoint wrench from its joint torque sensors).

A disabled or stopped robot (:class:`~drake_baxter.ros.robot_state.RobotSwitches`) refuses joint
commands ("disabled") and holds where it is.

Systems: :class:`LimbCommandReceiver` (each arm's inbox -> ``{side}.q_command`` (7), ``{side}.command_age``,
``{side}.command_delivered``, ``{side}.command_rejected``) and :class:`EndpointStatePublisher`
(``{side}.state`` (14), ``{side}.contact_torque`` (7) -> an EndpointState per tick).
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem

from drake_baxter.numerics.kinematics import BaxterArm, quaternion_from_rotation
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.ros.joint_bridge import Latest
from drake_baxter.ros.messages import (
    POSITION_MODE,
    RAW_POSITION_MODE,
    TORQUE_MODE,
    VELOCITY_MODE,
    RejectCounter,
    RosMessageError,
)
from drake_baxter.validation import positive_finite

__all__ = [
    "DEFAULT_SPEED_RATIO",
    "DEFAULT_TIMEOUT_S",
    "EndpointStatePublisher",
    "LimbCommandReceiver",
    "LimbInbox",
    "endpoint_state",
    "limb_topic",
]

#: The SDK's default position-mode speed ratio (limb.py, set_joint_position_speed) [-].
DEFAULT_SPEED_RATIO = 0.3
#: Baxter's default joint command timeout (limb.py, exit_control_mode) [s].
DEFAULT_TIMEOUT_S = 0.2
#: The longest joint_command_timeout taken (ours) [s].
MAX_TIMEOUT_S = 10.0


def limb_topic(side: str, name: str) -> str:
    return f"/robot/limb/{spec.check_side(side)}/{name}"


class LimbInbox(RejectCounter):
    """One arm's joint_command, joint_command_timeout and set_speed_ratio callbacks; refused messages
    counted in ``rejects`` by reason. ``latest`` holds (mode, {joint index: value}); ``timeout_s`` and
    ``speed_ratio`` the newest accepted settings. ``enabled()`` says whether the robot takes commands."""

    def __init__(self, side: str, enabled=lambda: True):
        super().__init__()
        self.side = spec.check_side(side)
        self._names = spec.arm_joint_names(self.side)
        self._enabled = enabled
        self.latest = Latest()
        self.timeout_s = DEFAULT_TIMEOUT_S
        self.speed_ratio = DEFAULT_SPEED_RATIO
        self._lock = threading.Lock()

    def _check_command(self, message) -> tuple[int, dict]:
        if message.mode == TORQUE_MODE:
            raise RosMessageError("torque_mode", "torque mode is not modelled (our arms are position servos)")
        if message.mode not in (POSITION_MODE, RAW_POSITION_MODE, VELOCITY_MODE):
            raise RosMessageError("bad_mode", f"mode must be 1, 2 or 4, got {message.mode}")
        if not self._enabled():
            raise RosMessageError("disabled", "the robot is disabled or stopped")
        names, values = list(message.names), list(message.command)
        if len(names) != len(values) or not names:
            raise RosMessageError("wrong_count", f"{len(values)} values for {len(names)} names")
        if len(set(names)) != len(names) or any(name not in self._names for name in names):
            raise RosMessageError("bad_names", f"names must be distinct joints of the {self.side} arm, got {names}")
        if not all(math.isfinite(value) for value in values):
            raise RosMessageError("non_finite", f"command values must be finite, got {values}")
        return message.mode, {self._names.index(name): float(value) for name, value in zip(names, values)}

    def command(self, message) -> None:
        with self._lock:
            checked = self._guard(self._check_command, message)
            if checked is not None:
                self.latest.put(checked)

    def _setting(self, message, what: str, low: float, high: float, clip: bool) -> float:
        value = message.data
        if not math.isfinite(value):
            raise RosMessageError("non_finite", f"{what} must be finite, got {value!r}")
        if clip:
            return float(np.clip(value, low, high))
        if not low < value <= high:
            raise RosMessageError("out_of_range", f"{what} must be in ({low:g}, {high:g}], got {value!r}")
        return float(value)

    def set_timeout(self, message) -> None:
        with self._lock:
            value = self._guard(lambda m: self._setting(m, "joint_command_timeout", 0.0, MAX_TIMEOUT_S, False), message)
            if value is not None:
                self.timeout_s = value

    def set_speed_ratio(self, message) -> None:
        with self._lock:
            value = self._guard(lambda m: self._setting(m, "speed ratio", 0.0, 1.0, True), message)
            if value is not None:
                self.speed_ratio = value


def step_set_point(
    set_point, target, velocity, mode: int, speed_ratio: float, dt: float, limits: spec.ArmLimits
) -> np.ndarray:
    """The next joint set point [rad] of a mode: towards ``target`` at ``speed_ratio`` x the speed
    limits (position), at ``target`` (raw), or ``velocity`` (clipped to the speed limits) integrated
    over ``dt`` (velocity); always inside the position limits."""
    if mode == RAW_POSITION_MODE:
        after = target
    elif mode == VELOCITY_MODE:
        after = set_point + np.clip(velocity, -limits.velocity, limits.velocity) * dt
    else:
        step = speed_ratio * limits.velocity * dt
        after = set_point + np.clip(target - set_point, -step, step)
    return np.clip(after, limits.lower, limits.upper)


class LimbCommandReceiver(LeafSystem):
    """Each arm's SDK joint commands as the RobotStation's ``{side}.q_command`` at ``rate_hz`` (phase
    ``offset_s``), starting at ``q0``; ``{side}.q_measured`` (7) is where a velocity mode that times
    out holds. This receiver holds once the newest command is older than the arm's
    joint_command_timeout; ``{side}.command_age`` is the age scaled so that the station's guard
    (``guard_timeout_s``) holds two ticks later, what this receiver held: the age times
    guard_timeout_s / (joint_command_timeout + 2 periods)."""

    def __init__(
        self,
        inboxes: dict,
        q0: dict,
        *,
        rate_hz: float,
        guard_timeout_s: float,
        offset_s: float = 0.0,
        enabled=lambda: True,
    ):
        super().__init__()
        self._inboxes, self._enabled = inboxes, enabled
        self._limits = spec.arm_limits()
        self._period = 1.0 / positive_finite(rate_hz, "rate_hz")
        self._guard_timeout = positive_finite(guard_timeout_s, "guard_timeout_s")
        # per arm: set point (7), target (7), velocity (7), then mode, taken count, time taken, delivered,
        # rejected, age scale
        self._measured = {side: self.DeclareVectorInputPort(f"{side}.q_measured", 7) for side in inboxes}
        self._groups = {
            side: self.DeclareDiscreteState(
                np.concatenate(
                    [
                        np.asarray(q0[side], float),
                        np.asarray(q0[side], float),
                        np.zeros(7),
                        [POSITION_MODE, 0.0, 0.0, 0.0, 0.0, 1.0],
                    ]
                )
            )
            for side in inboxes
        }
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, offset_s, self._take)
        for side, group in self._groups.items():
            ticket = {self.discrete_state_ticket(group)}
            self.DeclareVectorOutputPort(
                f"{side}.q_command",
                7,
                lambda context, output, g=group: output.SetFromVector(context.get_discrete_state(g).get_value()[:7]),
                prerequisites_of_calc=ticket,
            )
            self.DeclareVectorOutputPort(
                f"{side}.command_age",
                1,
                lambda context, output, g=group: output.SetAtIndex(
                    0, self._age(context, g) * context.get_discrete_state(g).GetAtIndex(26)
                ),
                prerequisites_of_calc=ticket | {self.time_ticket()},
            )
            for name, index in (("command_delivered", 24), ("command_rejected", 25)):
                self.DeclareVectorOutputPort(
                    f"{side}.{name}",
                    1,
                    lambda context, output, g=group, i=index: output.SetAtIndex(
                        0, context.get_discrete_state(g).GetAtIndex(i)
                    ),
                    prerequisites_of_calc=ticket,
                )

    @staticmethod
    def _age(context, group) -> float:
        return context.get_time() - context.get_discrete_state(group).GetAtIndex(23)

    def _take(self, context, discrete_state):
        for side, inbox in self._inboxes.items():
            x = context.get_discrete_state(self._groups[side]).get_value().copy()
            set_point, target, velocity = x[:7], x[7:14], x[14:21]
            count, value = inbox.latest.take()
            if count != x[22] and value is not None:
                mode, values = value
                if mode == VELOCITY_MODE:
                    velocity[:] = 0.0
                    velocity[list(values)] = list(values.values())
                else:
                    if x[21] == VELOCITY_MODE:  # leaving velocity mode: unnamed joints stay where they are
                        target[:] = set_point
                    target[list(values)] = np.clip(
                        list(values.values()), self._limits.lower[list(values)], self._limits.upper[list(values)]
                    )
                x[21], x[22], x[23], x[24] = mode, count, context.get_time(), x[24] + 1
            timed_out = context.get_time() - x[23] > inbox.timeout_s
            if timed_out or not self._enabled():  # hold where it is, in position mode
                if x[21] == VELOCITY_MODE:  # where the arm is, not where the integrated rates were heading
                    set_point[:] = np.clip(self._measured[side].Eval(context), self._limits.lower, self._limits.upper)
                target[:], velocity[:], x[21] = set_point, 0.0, POSITION_MODE
            x[:7] = step_set_point(
                set_point, target, velocity, int(x[21]), inbox.speed_ratio, self._period, self._limits
            )
            # The guard holds two ticks after this receiver did, so that it holds what this receiver held.
            x[25], x[26] = inbox.rejected, self._guard_timeout / (inbox.timeout_s + 2.0 * self._period)
            discrete_state.get_mutable_vector(self._groups[side]).SetFromVector(x)


def endpoint_state(arm: BaxterArm, q, v, contact_torque) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pose [x y z, qx qy qz qw] of the arm's tool frame in base, twist [v; w] (6) in base, wrench
    [f; tau] (6) at the tool origin in base with J^T W = contact_torque in the least-squares sense)."""
    X, J = arm.fk_and_jacobian(np.asarray(q, float))
    w, qx, qy, qz = quaternion_from_rotation(X[:3, :3])
    twist = J @ np.asarray(v, float)
    tau = np.asarray(contact_torque, float)
    try:  # J has full row rank away from singularities: W = (J J^T)^-1 J tau, the least-squares solution
        wrench = np.linalg.solve(J @ J.T, J @ tau)
    except np.linalg.LinAlgError:
        wrench = np.linalg.lstsq(J.T, tau, rcond=None)[0]
    return np.concatenate([X[:3, 3], [qx, qy, qz, w]]), twist, wrench


class EndpointStatePublisher(LeafSystem):
    """Each arm's ``/robot/limb/{side}/endpoint_state`` at ``rate_hz``, of the ``{side}_gripper`` frame
    (module docstring). ``publish(side, message)`` sends; ``make_message(pose, twist, wrench, stamp)``
    builds the EndpointState."""

    def __init__(self, sides, publish, make_message, *, rate_hz: float, clock=time.time):
        super().__init__()
        self._publish, self._make, self._clock = publish, make_message, clock
        self._arms = {side: BaxterArm(side, tool="gripper") for side in sides}
        self._inputs = {
            side: (
                self.DeclareVectorInputPort(f"{side}.state", 14),
                self.DeclareVectorInputPort(f"{side}.contact_torque", 7),
            )
            for side in self._arms
        }
        self.DeclarePeriodicPublishEvent(1.0 / positive_finite(rate_hz, "rate_hz"), 0.0, self._send)

    def _send(self, context):
        for side, (state, torque) in self._inputs.items():
            x, tau = state.Eval(context), torque.Eval(context)
            if np.all(np.isfinite(x)) and np.all(np.isfinite(tau)):
                self._publish(side, self._make(*endpoint_state(self._arms[side], x[:7], x[7:], tau), self._clock()))
        return EventStatus.Succeeded()
