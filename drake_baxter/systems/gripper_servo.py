"""The robot-side gripper servo: the operator's gripper command (0 open .. 1 closed) as the finger PD's
desired state, moved at the electric gripper's published speed (a full stroke in 1 s).

The fingers' PD actuators are force-limited in the model (20 N each), so a close on an object
squeezes it with that force: like the real gripper, whose position command is executed up to its
moving/holding force. With the fingers' measured state connected, the commanded closure runs at
most 1.5 x the PD's saturation error past the fingers (anti-windup): the grip stays at the force
limit, and an open command releases at once instead of first unwinding a closure the object blocked.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_baxter.errors import ConfigurationError
from drake_baxter.robot import baxter_spec as spec

__all__ = ["GripperServo", "finger_desired_state", "step_closure", "WINDUP_CLOSURE"]

#: How far the commanded closure may run past the fingers' measured one [-] (1.5 x saturation error).
WINDUP_CLOSURE = 1.5 * spec.FINGER_SATURATION_ERROR / spec.FINGER_STROKE


def step_closure(closure: float, command: float, max_step: float, measured: float = np.inf) -> float:
    """The next closure (0 open .. 1 closed) towards ``command``, moving at most ``max_step`` and, closing,
    at most WINDUP_CLOSURE past the ``measured`` closure; a non-finite command holds, one outside
    [0, 1] is clipped."""
    if not np.isfinite(command):
        return closure
    target = min(float(np.clip(command, 0.0, 1.0)), max(closure, measured + WINDUP_CLOSURE))
    return closure + float(np.clip(target - closure, -max_step, max_step))


def finger_desired_state(closure: float, closure_rate: float) -> np.ndarray:
    """[q_l, q_r, v_l, v_r] of the fingers [m, m/s] at a closure (0 open .. 1 closed) and its rate [1/s]:
    the l finger opens towards +stroke, the r finger towards -stroke (the official joint ranges)."""
    q = (1.0 - closure) * spec.FINGER_STROKE
    v = -closure_rate * spec.FINGER_STROKE
    return np.array([q, -q, v, -v])


class GripperServo(LeafSystem):
    """One gripper's command at the robot's command rate.

    .. pydrake_system::

        name: GripperServo
        input_ports:
        - gripper
        - finger_state
        output_ports:
        - desired_state

    ``gripper`` (1) is the delivered command, 0 open .. 1 closed (unconnected, or not finite:
    the fingers hold their target). ``finger_state`` (4, optional) is the gripper instance's
    measured [q_l, q_r, v_l, v_r], for the anti-windup. ``desired_state`` (4) goes to the gripper instance's PD
    ([q_l, q_r, v_l, v_r], :func:`finger_desired_state`); the closure moves by at most
    period / ``GRIPPER_STROKE_TIME_S`` per tick.

    Args:
        rate_hz: the robot's command rate [Hz].
        initial_closure: 0 (open, the default) .. 1 (closed).
        offset_s: phase of the ticks [s], in [0, 1/rate_hz) (as SafetySaturation's).
    """

    def __init__(self, *, rate_hz: float, initial_closure: float = 0.0, offset_s: float = 0.0):
        super().__init__()
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ConfigurationError(f"GripperServo rate_hz must be finite and > 0, got {rate_hz!r}")
        if not (np.isfinite(initial_closure) and 0.0 <= initial_closure <= 1.0):
            raise ConfigurationError(f"GripperServo initial_closure must be in [0, 1], got {initial_closure!r}")
        if not (np.isfinite(offset_s) and 0.0 <= offset_s < 1.0 / rate_hz):
            raise ConfigurationError(f"GripperServo offset_s must be in [0, 1/rate_hz), got {offset_s!r}")
        self._period = 1.0 / rate_hz
        self._max_step = self._period / spec.GRIPPER_STROKE_TIME_S
        self._command = self.DeclareVectorInputPort("gripper", 1)
        self._measured = self.DeclareVectorInputPort("finger_state", 4)
        self._desired = self.DeclareDiscreteState(finger_desired_state(initial_closure, 0.0))
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, offset_s, self._update)
        self.DeclareStateOutputPort("desired_state", self._desired)

    def _update(self, context, discrete_state):
        closure = 1.0 - context.get_discrete_state(self._desired).GetAtIndex(0) / spec.FINGER_STROKE
        command = self._command.Eval(context)[0] if self._command.HasValue(context) else np.nan
        measured = np.inf
        if self._measured.HasValue(context):
            q = self._measured.Eval(context)
            measured = 1.0 - 0.5 * (q[0] - q[1]) / spec.FINGER_STROKE
        closure_next = step_closure(closure, command, self._max_step, measured)
        discrete_state.get_mutable_vector(self._desired).SetFromVector(
            finger_desired_state(closure_next, (closure_next - closure) / self._period)
        )
