"""Baxter's electric gripper topics as Drake systems, as the Baxter SDK (baxter_interface/gripper.py) drives them.

The SDK's contract (message field lists in ``msg/baxter_core_msgs/``, md5-tested):

- ``/robot/end_effector/{side}_gripper/command`` (baxter_core_msgs/EndEffectorCommand): the SDK's
  ``Gripper.command_position(p)`` publishes ``command = "go"`` with ``args`` the JSON
  ``{"position": p}``, p in percent of the full opening clipped to [0, 100] (0 closed, 100 open), once
  per call; the gripper moves there and holds (a position command does not time out).
  ``Gripper.stop()`` publishes ``"stop"``: stop where it is and keep the holding force. ``id`` is the
  gripper's hardware id, read from its state (:data:`GRIPPER_ID` here).
- ``/robot/end_effector/{side}_gripper/state`` (baxter_core_msgs/EndEffectorState): enabled,
  calibrated, ready, moving, ..., ``position`` in the same percent.
- ``/robot/joint_states`` lists each finger as a joint, ``r_gripper_l_finger_joint``,
  ``r_gripper_r_finger_joint`` (``l_...`` for the left arm: the official description's names,
  :func:`~drake_baxter.robot.baxter_spec.finger_joint_names`), in metres.

Our gripper command is 0 open .. 1 closed, so position = 100 (1 - closure) (:func:`position_percent`).

Systems (every port ``{side}.{signal}``):

- :class:`GripperCommandPublisher` (robot-server): ``gripper`` (1), ``timed_out`` (1),
  ``command_delivered`` (1) -> a "go" whenever the commanded position changes (and the first), a
  "stop" when the guard holds (a stale command keeps the gripper where it is), a "go" again when
  commands resume; ``gripper_commands_published`` (1), ``gripper_desired_state`` (4, the fingers'
  [q_l, q_r, v_l, v_r] of the last "go", m).
- :class:`GripperCommandReceiver` (fake-baxter): each arm's command topic, checked by
  :class:`EndEffectorInbox` -> ``gripper`` (1, closure of the newest "go"; open before the first),
  ``gripper_hold`` (1 after a "stop"), ``gripper_delivered``, ``gripper_rejected`` (1 each).
- :class:`GripperStatePublisher` (fake-baxter): ``gripper_state`` (4, the fingers) -> an
  EndEffectorState per tick.
"""

from __future__ import annotations

import json
import math
import threading
import time

import numpy as np
from pydrake.systems.framework import EventStatus, LeafSystem

from drake_baxter.robot import baxter_spec as spec
from drake_baxter.ros import messages
from drake_baxter.ros.joint_bridge import Latest
from drake_baxter.ros.messages import RejectCounter, RosMessageError
from drake_baxter.systems.gripper_servo import finger_desired_state
from drake_baxter.validation import positive_finite

__all__ = [
    "GRIPPER_ID",
    "GRIPPER_PARAMETERS",
    "GRIPPER_PROPERTIES",
    "EndEffectorInbox",
    "GripperCommandPublisher",
    "GripperCommandReceiver",
    "GripperStatePublisher",
    "check_parameters",
    "closure_of_position",
    "end_effector_command",
    "gripper_command_topic",
    "gripper_properties",
    "gripper_properties_topic",
    "gripper_state_topic",
    "position_percent",
]

#: The hardware id our fake gripper reports and our commands carry (the SDK copies the state's id
#: into its commands; a fake Baxter does not check it).
GRIPPER_ID = 65538
_SENDER = "drake_baxter"
#: Commands a Baxter gripper knows (EndEffectorCommand's constants) that drive nothing here: taken
#: and acknowledged (the state echoes their sender and sequence), as a real electric gripper's
#: reset after an error (ours has none) or a suction gripper's grip and release.
_IGNORED = ("no_op", "set", "reboot", "reset", "prepare_to_grip", "grip", "release")
#: The electric gripper's parameters (the SDK's Gripper.valid_parameters, each 0..100 %) and their
#: defaults. dead_zone decides "gripping" and "missed"; velocity, moving_force and holding_force are
#: checked and kept but not modelled (our fingers move a stroke in 1 s and squeeze at their PD's
#: 20 N limit).
GRIPPER_PARAMETERS = {"velocity": 50.0, "moving_force": 40.0, "holding_force": 30.0, "dead_zone": 5.0}
#: What our fake electric gripper says it is (EndEffectorProperties). The firmware date is ours,
#: later than the SDK's 'warn' date (settings.VERSIONS_SDK2GRIPPER), so its version check passes.
GRIPPER_PROPERTIES = dict(
    ui_type=2,
    manufacturer="drake_baxter",
    product="fake electric gripper",
    serial_number="",
    hardware_rev="",
    firmware_rev="1.2.0",
    firmware_date="2014/12/01 00:00:00",
    has_calibration=True,
    controls_grip=True,
    senses_grip=True,
    reverses_grip=False,
    controls_force=True,
    senses_force=False,
    controls_position=True,
    senses_position=True,
    properties="",
)
#: A finger moving faster than this is "moving" in the state [m/s].
_MOVING_SPEED = 1e-3


def gripper_command_topic(side: str) -> str:
    return f"/robot/end_effector/{spec.check_side(side)}_gripper/command"


def gripper_state_topic(side: str) -> str:
    return f"/robot/end_effector/{spec.check_side(side)}_gripper/state"


def position_percent(closure: float) -> float:
    """The SDK's position [%] (0 closed, 100 open) of a closure (0 open .. 1 closed)."""
    return 100.0 * (1.0 - float(np.clip(closure, 0.0, 1.0)))


def closure_of_position(position: float) -> float:
    """The closure (0 open .. 1 closed) of an SDK position [%]."""
    return 1.0 - float(position) / 100.0


def end_effector_command(command: str, sequence: int, position: float | None = None):
    """A baxter_core_msgs/EndEffectorCommand as the SDK sends it: "go" with ``{"position": p}`` [%], or
    "stop" (no args)."""
    args = "" if position is None else json.dumps({"position": float(position)})
    return messages.message_class("baxter_core_msgs/EndEffectorCommand")(
        id=GRIPPER_ID, command=command, args=args, sender=_SENDER, sequence=int(sequence) & 0xFFFFFFFF
    )


def check_parameters(text: str) -> dict:
    """The parameters of a "configure" command's JSON args (known names, finite, 0..100 %)."""
    try:
        args = json.loads(text) if text else {}
    except (TypeError, ValueError):
        raise RosMessageError("bad_args", f"args must be JSON, got {text!r}") from None
    if not isinstance(args, dict):
        raise RosMessageError("bad_args", f"configure takes a JSON object, got {text!r}")
    unknown = sorted(set(args) - set(GRIPPER_PARAMETERS))
    if unknown:
        raise RosMessageError("bad_args", f"unknown gripper parameters {unknown}; known: {sorted(GRIPPER_PARAMETERS)}")
    for name, value in args.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
            raise RosMessageError("non_finite", f"{name} must be a finite number, got {value!r}")
        if not 0.0 <= value <= 100.0:
            raise RosMessageError("out_of_range", f"{name} must be in [0, 100] %, got {value!r}")
    return {name: float(value) for name, value in args.items()}


def check_end_effector_command(message) -> tuple[str, float | dict | None]:
    """("go", position [%]), ("stop", None), ("configure", parameters), ("calibrate" or
    "clear_calibration", None) or ("ignored", None) of an EndEffectorCommand; RosMessageError
    ("bad_command", "bad_args", "non_finite", "out_of_range") otherwise."""
    command = message.command
    if command in ("stop", "calibrate", "clear_calibration"):
        return command, None
    if command == "configure":
        return "configure", check_parameters(message.args)
    if command in _IGNORED:
        return "ignored", None
    if command != "go":
        raise RosMessageError("bad_command", f"unknown end effector command {command!r}")
    try:
        args = json.loads(message.args)
    except (TypeError, ValueError):
        raise RosMessageError("bad_args", f"args must be JSON, got {message.args!r}") from None
    position = args.get("position") if isinstance(args, dict) else None
    if isinstance(position, bool) or not isinstance(position, (int, float)):
        raise RosMessageError("bad_args", f'"go" needs args {{"position": 0..100}}, got {message.args!r}')
    if not math.isfinite(position):
        raise RosMessageError("non_finite", f"position must be finite, got {position!r}")
    if not 0.0 <= position <= 100.0:  # the SDK clips before sending: anything else is not the SDK's
        raise RosMessageError("out_of_range", f"position must be in [0, 100] %, got {position!r}")
    return "go", float(position)


class EndEffectorInbox(RejectCounter):
    """One arm's gripper command callback (a fake Baxter's): the newest accepted ("go", position) or
    ("stop", None) kept in ``latest``; refused ones counted in ``rejects`` by reason. It keeps what
    the state reports: ``calibrated`` (true from the start: ours; "calibrate" sets it, as the real
    gripper does after its calibration stroke, "clear_calibration" clears it, and a "go" while it is
    clear is refused as "uncalibrated", as Baxter ignores it), the ``parameters`` of "configure", the
    newest "go" position, and the sender and sequence of the newest accepted command."""

    def __init__(self, side: str):
        super().__init__()
        self.side = spec.check_side(side)
        self.latest = Latest()
        self.calibrated = True
        self.parameters = dict(GRIPPER_PARAMETERS)
        self.target: float | None = None  # the newest "go" position [%]
        self.acknowledged = ("", 0)  # (sender, sequence) of the newest accepted command
        self._lock = threading.Lock()

    def _check(self, message):
        command, value = check_end_effector_command(message)
        if command == "go" and not self.calibrated:
            raise RosMessageError("uncalibrated", 'the gripper must be calibrated before a "go"')
        return command, value

    def __call__(self, message) -> None:
        with self._lock:
            checked = self._guard(self._check, message)
            if checked is None:
                return
            command, value = checked
            self.acknowledged = (message.sender, message.sequence)
            if command == "calibrate":
                self.calibrated = True
            elif command == "clear_calibration":
                self.calibrated = False
            elif command == "configure":
                self.parameters.update(value)
            elif command in ("go", "stop"):
                if command == "go":
                    self.target = value
                self.latest.put(checked)

    def report(self) -> tuple[bool, float, float | None, tuple[str, int]]:
        """(calibrated, dead_zone [%], the newest "go" position [%] or None, (sender, sequence))."""
        with self._lock:
            return self.calibrated, self.parameters["dead_zone"], self.target, self.acknowledged


class GripperCommandPublisher(LeafSystem):
    """Publishes each arm's gripper command as the SDK does, at ``rate_hz`` (phase ``offset_s``), once
    the first operator command has been delivered; see the module docstring. ``publish(side,
    message)`` sends."""

    def __init__(self, sides, publish, *, rate_hz: float, offset_s: float = 0.0):
        super().__init__()
        self._publish = publish
        self._inputs = {
            spec.check_side(side): (
                self.DeclareVectorInputPort(f"{side}.gripper", 1),
                self.DeclareVectorInputPort(f"{side}.timed_out", 1),
                self.DeclareVectorInputPort(f"{side}.command_delivered", 1),
            )
            for side in sides
        }
        # per arm: the last "go" position [%] (-1: none yet), stopped, published count
        self._groups = {side: self.DeclareDiscreteState(np.array([-1.0, 0.0, 0.0])) for side in self._inputs}
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / positive_finite(rate_hz, "rate_hz"), offset_s, self._send)
        for side, group in self._groups.items():
            ticket = {self.discrete_state_ticket(group)}
            self.DeclareVectorOutputPort(
                f"{side}.gripper_commands_published",
                1,
                lambda context, output, g=group: output.SetAtIndex(0, context.get_discrete_state(g).GetAtIndex(2)),
                prerequisites_of_calc=ticket,
            )
            self.DeclareVectorOutputPort(
                f"{side}.gripper_desired_state", 4, self._desired(group), prerequisites_of_calc=ticket
            )

    @staticmethod
    def _desired(group):
        def calc(context, output):
            position = context.get_discrete_state(group).GetAtIndex(0)
            closure = 0.0 if position < 0.0 else closure_of_position(position)
            output.SetFromVector(finger_desired_state(closure, 0.0))

        return calc

    def _send(self, context, discrete_state):
        for side, (gripper, timed_out, delivered) in self._inputs.items():
            if delivered.Eval(context)[0] < 1:
                continue
            state = discrete_state.get_mutable_vector(self._groups[side])
            last, stopped, count = state.get_value()
            if timed_out.Eval(context)[0] > 0.5:
                if not stopped:
                    self._publish(side, end_effector_command("stop", count))
                    state.SetFromVector([last, 1.0, count + 1.0])
                continue
            closure = gripper.Eval(context)[0]
            if not np.isfinite(closure):
                continue
            position = position_percent(closure)
            if stopped or position != last:
                self._publish(side, end_effector_command("go", count, position))
                state.SetFromVector([position, 0.0, count + 1.0])


class GripperCommandReceiver(LeafSystem):
    """A fake Baxter's gripper input: each arm's newest accepted command taken at ``rate_hz`` (phase
    ``offset_s``); ports in the module docstring."""

    def __init__(self, inboxes: dict, *, rate_hz: float, offset_s: float = 0.0):
        super().__init__()
        self._inboxes = inboxes
        # per arm: closure, hold, taken count, delivered, rejected
        self._groups = {side: self.DeclareDiscreteState(np.zeros(5)) for side in inboxes}
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / positive_finite(rate_hz, "rate_hz"), offset_s, self._take)
        for side, group in self._groups.items():
            for name, index in (("gripper", 0), ("gripper_hold", 1), ("gripper_delivered", 3), ("gripper_rejected", 4)):
                self.DeclareVectorOutputPort(
                    f"{side}.{name}",
                    1,
                    lambda context, output, g=group, i=index: output.SetAtIndex(
                        0, context.get_discrete_state(g).GetAtIndex(i)
                    ),
                    prerequisites_of_calc={self.discrete_state_ticket(group)},
                )

    def _take(self, context, discrete_state):
        for side, inbox in self._inboxes.items():
            x = context.get_discrete_state(self._groups[side]).get_value().copy()
            count, value = inbox.latest.take()
            if count != x[2] and value is not None:
                command, position = value
                if command == "go":
                    x[0], x[1] = closure_of_position(position), 0.0
                else:
                    x[1] = 1.0
                x[2], x[3] = count, x[3] + 1
            x[4] = inbox.rejected
            discrete_state.get_mutable_vector(self._groups[side]).SetFromVector(x)


class GripperStatePublisher(LeafSystem):
    """A fake Baxter's ``/robot/end_effector/{side}_gripper/state`` at ``rate_hz``: enabled, the
    inbox's calibration, ``ready`` when calibrated and not moving, ``moving`` while a finger moves,
    ``position`` [%] of the fingers' opening; once the newest "go" is taken (``gripper_command``, the
    receiver's closure, equals it), the servo's set point has stopped (``gripper_desired_state``'s
    rates under the moving speed: blocked by an object, its anti-windup creeps) and the fingers have too:
    ``gripping`` when they stopped farther than dead_zone
    short of a closing target (an object between them), ``missed`` when they reached it; until then
    the gripper counts as moving. The newest command's sender and sequence, as the SDK waits for.
    ``force`` is 0 (not modelled). ``publish(side, message)`` sends."""

    def __init__(self, inboxes: dict, publish, *, rate_hz: float, clock=time.time):
        super().__init__()
        self._inboxes, self._publish, self._clock = inboxes, publish, clock
        self._inputs = {
            spec.check_side(side): (
                self.DeclareVectorInputPort(f"{side}.gripper_state", 4),
                self.DeclareVectorInputPort(f"{side}.gripper_command", 1),
                self.DeclareVectorInputPort(f"{side}.gripper_desired_state", 4),
            )
            for side in inboxes
        }
        self.DeclarePeriodicPublishEvent(1.0 / positive_finite(rate_hz, "rate_hz"), 0.0, self._send)

    def _send(self, context):
        State = messages.message_class("baxter_core_msgs/EndEffectorState")
        import genpy  # importable once message_class has loaded the classes

        stamp = genpy.Time.from_sec(self._clock())
        flag = {True: State.STATE_TRUE, False: State.STATE_FALSE}
        for side, (port, command, desired) in self._inputs.items():
            q_l, q_r, v_l, v_r = port.Eval(context)
            opening = float(np.clip(0.5 * (q_l - q_r) / spec.FINGER_STROKE, 0.0, 1.0))
            calibrated, dead_zone, target, (sender, sequence) = self._inboxes[side].report()
            taken = target is None or abs(position_percent(command.Eval(context)[0]) - target) < 1e-9
            moving = (
                max(abs(v_l), abs(v_r)) > _MOVING_SPEED
                or not taken
                or np.abs(desired.Eval(context)[2:]).max() > _MOVING_SPEED
            )
            position = 100.0 * opening
            settled = target is not None and not moving
            short = settled and position - target > dead_zone
            self._publish(
                side,
                State(
                    timestamp=stamp,
                    id=GRIPPER_ID,
                    enabled=State.STATE_TRUE,
                    calibrated=flag[calibrated],
                    ready=flag[calibrated and not moving],
                    moving=flag[moving],
                    gripping=flag[bool(short and target < 100.0)],
                    missed=flag[bool(settled and not short and target < 100.0)],
                    error=State.STATE_FALSE,
                    reverse=State.STATE_FALSE,
                    position=position,
                    force=0.0,
                    state="",
                    command="",
                    command_sender=sender,
                    command_sequence=sequence,
                ),
            )
        return EventStatus.Succeeded()


def gripper_properties():
    """The EndEffectorProperties our fake electric gripper publishes (latched)."""
    return messages.message_class("baxter_core_msgs/EndEffectorProperties")(id=GRIPPER_ID, **GRIPPER_PROPERTIES)


def gripper_properties_topic(side: str) -> str:
    return f"/robot/end_effector/{spec.check_side(side)}_gripper/properties"
