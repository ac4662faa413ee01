"""The robot-side guard on the joint-command stream: the safety conditions of thesis 3.8.

It runs at the robot's command rate, between the link and the PD-controlled
plant, and is the last thing a command passes: whatever arrives, what leaves
is finite, inside the position limits (if the stream started inside them) and
changes by at most ``velocity limit x period`` per tick. A command older than
the robot's command timeout (Baxter: 0.2 s) makes the arm hold position.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_baxter.errors import ConfigurationError
from drake_baxter.robot.baxter_spec import ArmLimits

__all__ = ["SafetySaturation", "saturate_command"]


def saturate_command(
    q_request: np.ndarray, q_current: np.ndarray, lower: np.ndarray, upper: np.ndarray, max_step: np.ndarray
) -> np.ndarray:
    """The next safe command from the current one towards a requested one [rad].

    Eq. 3.40 on the command stream: no motion further past a limit (a joint
    already past one may only move back towards the range); eq. 3.41: the step
    is clamped to ``max_step`` = velocity limit x command period, per joint.
    """
    target = np.clip(q_request, np.minimum(lower, q_current), np.maximum(upper, q_current))
    return q_current + np.clip(target - q_current, -max_step, max_step)


class SafetySaturation(LeafSystem):
    """Saturates one arm's joint-position command stream at the robot's command rate.

    .. pydrake_system::

        name: SafetySaturation
        input_ports:
        - q_command
        - command_age
        output_ports:
        - desired_state
        - q_safe
        - rejected_commands
        - timed_out

    ``q_command`` (7) [rad] is the command delivered by the link;
    ``command_age`` (1) [s] how old it is (unconnected: always fresh).
    ``desired_state`` (14) is [q_safe; v_ff] for the plant's PD controller,
    v_ff the command's own rate over the last tick [rad/s]. ``rejected_commands``
    counts non-finite commands (each one holds the arm); ``timed_out`` is 1 while
    the command is older than ``command_timeout_s`` (the arm holds).

    When the commands arrive slower than the robot ticks (``sender_rate_hz``
    below ``rate_hz``), each tick moves the fraction sender_rate / rate of the
    way to the delivered command (a first-order interpolation over about one
    sender period), so a staircase of commands does not become a train of
    velocity spikes; a faster sender is followed tick by tick.

    Args:
        q0: initial (and held) command [rad], 7 angles.
        limits: the arm's position and velocity limits.
        rate_hz: the robot's command rate [Hz].
        command_timeout_s: hold when the delivered command is older than this [s].
        sender_rate_hz: the rate new commands are produced at [Hz] (None: at least ``rate_hz``).
        offset_s: phase of the ticks [s], in [0, 1/rate_hz): the diagram ticks one plant step
            after the link delivers, so a command reaches the servo without waiting a whole period.
    """

    def __init__(
        self,
        q0,
        limits: ArmLimits,
        *,
        rate_hz: float,
        command_timeout_s: float = 0.2,
        sender_rate_hz: float | None = None,
        offset_s: float = 0.0,
    ):
        super().__init__()
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ConfigurationError(f"SafetySaturation rate_hz must be finite and > 0, got {rate_hz!r}")
        if not (np.isfinite(command_timeout_s) and command_timeout_s > 0):
            raise ConfigurationError(
                f"SafetySaturation command_timeout_s must be finite and > 0, got {command_timeout_s!r}"
            )
        if sender_rate_hz is not None and not (np.isfinite(sender_rate_hz) and sender_rate_hz > 0):
            raise ConfigurationError(f"SafetySaturation sender_rate_hz must be finite and > 0, got {sender_rate_hz!r}")
        if not (np.isfinite(offset_s) and 0.0 <= offset_s < 1.0 / rate_hz):
            raise ConfigurationError(f"SafetySaturation offset_s must be in [0, 1/rate_hz), got {offset_s!r}")
        q0 = np.asarray(q0, dtype=float)
        limits.check_within(q0, what="SafetySaturation q0")
        self._period = 1.0 / rate_hz
        self._follow = 1.0 if sender_rate_hz is None else min(1.0, sender_rate_hz / rate_hz)
        self._lower, self._upper = limits.lower.copy(), limits.upper.copy()
        self._max_step = limits.velocity * self._period
        self._timeout = command_timeout_s
        self._q_port = self.DeclareVectorInputPort("q_command", 7)
        self._age_port = self.DeclareVectorInputPort("command_age", 1)
        # One discrete state group per output, so that outputs (and logging them) cost no Python.
        self._desired = self.DeclareDiscreteState(np.concatenate([q0, np.zeros(7)]))
        self._rejected = self.DeclareDiscreteState(1)
        self._timed_out = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, offset_s, self._update)
        self.DeclareStateOutputPort("desired_state", self._desired)
        self.DeclareVectorOutputPort(
            "q_safe", 7, self._calc_q_safe, prerequisites_of_calc={self.discrete_state_ticket(self._desired)}
        )
        self.DeclareStateOutputPort("rejected_commands", self._rejected)
        self.DeclareStateOutputPort("timed_out", self._timed_out)

    @property
    def period(self) -> float:
        """Command period [s]."""
        return self._period

    def _update(self, context, discrete_state):
        q_safe = context.get_discrete_state(self._desired).get_value()[:7]
        q_request = self._q_port.Eval(context)
        age = self._age_port.Eval(context)[0] if self._age_port.HasValue(context) else 0.0
        timed_out = not (age <= self._timeout)  # a NaN age counts as stale
        if not np.all(np.isfinite(q_request)):
            rejected = discrete_state.get_mutable_vector(self._rejected)
            rejected.SetAtIndex(0, rejected.GetAtIndex(0) + 1.0)
            q_next = q_safe
        elif timed_out:
            q_next = q_safe
        else:
            q_next = saturate_command(
                q_safe + self._follow * (q_request - q_safe), q_safe, self._lower, self._upper, self._max_step
            )
        discrete_state.get_mutable_vector(self._desired).SetFromVector(
            np.concatenate([q_next, (q_next - q_safe) / self._period])
        )
        discrete_state.get_mutable_vector(self._timed_out).SetAtIndex(0, float(timed_out))

    def _calc_q_safe(self, context, output: BasicVector):
        output.SetFromVector(context.get_discrete_state(self._desired).get_value()[:7])
