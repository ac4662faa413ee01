"""Baxter's head-pan servo: a HeadPanCommand (target [rad], speed_ratio) as the head_pan joint's desired state.

The Baxter SDK's ``baxter_core_msgs/HeadPanCommand`` carries a target angle [rad] and a speed ratio
in [MIN_SPEED_RATIO, MAX_SPEED_RATIO] = [0, 1] of the head's maximum speed (the SDK's
``Head.set_pan(angle, speed)``). Here the set point moves towards the target, clamped to the
head_pan joint's limits, at ``speed_ratio`` times the joint's velocity limit, and the plant's PD on
head_pan follows it. The head turns while the set point has not reached the target or the joint
still moves (``is_turning``), as the SDK's ``HeadState.isTurning`` says.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_baxter.errors import ConfigurationError
from drake_baxter.validation import positive_finite

__all__ = ["TURNING_SPEED_RAD_S", "HeadPanScript", "HeadPanServo", "scripted_pan_command", "step_pan"]

#: The head counts as turning while it moves faster than this [rad/s] (our threshold).
TURNING_SPEED_RAD_S = 0.01
#: ... or while it is farther than this from its set point [rad] (our threshold).
TURNING_ERROR_RAD = 0.005


def step_pan(
    set_point: float, target: float, speed_ratio: float, max_speed: float, dt: float, lower: float, upper: float
) -> float:
    """The next set point [rad]: towards ``target`` clamped to [lower, upper], moving at most
    ``speed_ratio`` (clipped to [0, 1]) x ``max_speed`` x ``dt``; a non-finite target or ratio holds."""
    if not (math.isfinite(target) and math.isfinite(speed_ratio)):
        return set_point
    goal = min(max(float(target), lower), upper)
    step = min(max(float(speed_ratio), 0.0), 1.0) * max_speed * dt
    return set_point + min(max(goal - set_point, -step), step)


class HeadPanServo(LeafSystem):
    """The head_pan set point at ``rate_hz`` (phase ``offset_s``).

    .. pydrake_system::

        name: HeadPanServo
        input_ports:
        - pan_command
        - head_state
        output_ports:
        - desired_state
        - pan_state

    ``pan_command`` (2: target [rad], speed_ratio [0, 1]; unconnected: the head holds where it is)
    and ``head_state`` (2: the plant's head_pan q [rad], v [rad/s]) in; ``desired_state`` (2: the
    set point and its rate, for the plant's PD) and ``pan_state`` (2: pan [rad], is_turning 0 or 1)
    out. The set point starts at ``pan0``.
    """

    def __init__(
        self, lower: float, upper: float, max_speed: float, *, rate_hz: float, offset_s: float = 0.0, pan0: float = 0.0
    ):
        super().__init__()
        if not (np.isfinite(lower) and np.isfinite(upper) and lower < upper and lower <= pan0 <= upper):
            raise ConfigurationError(
                f"head pan limits must be finite with lower < pan0 < upper, got {lower!r}, {pan0!r}, {upper!r}"
            )
        self._lower, self._upper = float(lower), float(upper)
        self._max_speed = positive_finite(max_speed, "head max_speed")
        self._period = 1.0 / positive_finite(rate_hz, "rate_hz")
        self._command = self.DeclareVectorInputPort("pan_command", 2)
        self._head = self.DeclareVectorInputPort("head_state", 2)
        # set point [rad], its rate [rad/s], the target it moves to [rad]
        self._state = self.DeclareDiscreteState(np.array([pan0, 0.0, pan0]))
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, offset_s, self._step)
        ticket = {self.discrete_state_ticket(self._state)}
        self.DeclareVectorOutputPort("desired_state", 2, self._calc_desired, prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort(
            "pan_state", 2, self._calc_pan_state, prerequisites_of_calc=ticket | {self._head.ticket()}
        )

    def _step(self, context, discrete_state):
        set_point, _, target = context.get_discrete_state(self._state).get_value()
        ratio = 0.0
        if self._command.HasValue(context):
            command_target, command_ratio = self._command.Eval(context)
            if np.isfinite(command_target) and np.isfinite(command_ratio):
                target, ratio = float(np.clip(command_target, self._lower, self._upper)), command_ratio
        after = step_pan(set_point, target, ratio, self._max_speed, self._period, self._lower, self._upper)
        discrete_state.get_mutable_vector(self._state).SetFromVector(
            [after, (after - set_point) / self._period, target]
        )

    def _calc_desired(self, context, output: BasicVector):
        output.SetFromVector(context.get_discrete_state(self._state).get_value()[:2])

    def _calc_pan_state(self, context, output: BasicVector):
        set_point, _, target = context.get_discrete_state(self._state).get_value()
        pan, rate = self._head.Eval(context)
        turning = (
            abs(rate) > TURNING_SPEED_RAD_S
            or abs(set_point - target) > TURNING_ERROR_RAD
            or abs(pan - set_point) > TURNING_ERROR_RAD
        )
        output.SetFromVector([pan, 1.0 if turning else 0.0])


def scripted_pan_command(commands, t: float) -> np.ndarray:
    """The HeadPanCommand [target rad, speed ratio] of ``commands`` ([t_s, target, ratio] rows, times
    increasing) at time ``t``: the last row at or before ``t``; before the first, [0, 0] (the head
    holds at its start, 0 rad, as with no command)."""
    times = [row[0] for row in commands]
    i = int(np.searchsorted(times, t, side="right")) - 1
    return np.array([0.0, 0.0]) if i < 0 else np.array(commands[i][1:3], dtype=float)


class HeadPanScript(LeafSystem):
    """Output ``pan_command`` (2): ``scripted_pan_command(commands, t)``, a replay's head pan (the
    scenario's ``head_pan_commands``, which ``teleop --console --record`` writes into replay.yaml)."""

    def __init__(self, commands):
        super().__init__()
        self._commands = [list(map(float, row)) for row in commands]
        self.DeclareVectorOutputPort("pan_command", 2, self._calc, prerequisites_of_calc={self.time_ticket()})

    def _calc(self, context, output: BasicVector):
        output.SetFromVector(scripted_pan_command(self._commands, context.get_time()))
