"""Baxter's joint controller reference: the servo's position reference moves at most at the speed limit.

The command stream arrives at the command rate (100 Hz) as a staircase: each tick's step, sent
straight to the PD servo, is followed faster than the step's average rate (measured 1.32 times a
joint's limit on a step command). Baxter's own joint controller interpolates at its 1 kHz motor
loop; this governor does that at every plant step: the reference r moves towards the desired
position by at most ``velocity limit x plant step`` and its rate never changes by more than
``acceleration x plant step`` per step, and r's own rate is the PD's velocity reference.
:func:`govern_reference` is the maths.

The acceleration bound is ours: the PD (bandwidth w, critically damped) lags a ramp by about
v / w; a reference whose rate changes at most by a per step keeps the measured speed from
overshooting the ramp's speed (checked in tests/test_joint_speed.py).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_baxter.errors import ConfigurationError
from drake_baxter.robot.baxter_spec import ArmLimits, arm_joint_names

__all__ = [
    "JointSpeedBarrier",
    "JointSpeedGovernor",
    "coupled_barrier_torque",
    "govern_reference",
    "speed_barrier_torque",
]


def govern_reference(
    r: np.ndarray, r_dot: np.ndarray, q_target: np.ndarray, v_max: np.ndarray, a_max: np.ndarray, h: float
) -> tuple[np.ndarray, np.ndarray]:
    """One plant step of the reference (r, r_dot) towards ``q_target`` [rad, rad/s].

    The rate is the one that would stop exactly on the target under the acceleration bound
    (sqrt(2 a |e|), the usual time-optimal profile), clamped to +-v_max and to r_dot +- a_max h."""
    error = q_target - r
    stopping = np.sign(error) * np.minimum(np.sqrt(2.0 * a_max * np.abs(error)), np.abs(error) / h)
    rate = np.clip(np.clip(stopping, -v_max, v_max), r_dot - a_max * h, r_dot + a_max * h)
    rate = np.clip(rate, -v_max, v_max)
    return r + rate * h, rate


class JointSpeedGovernor(LeafSystem):
    """Rate-limits one arm's servo reference at every plant step.

    .. pydrake_system::

        name: JointSpeedGovernor
        input_ports:
        - desired_state_in
        output_ports:
        - desired_state

    ``desired_state_in`` (14) the command-rate [q; v] (only q is used); ``desired_state`` (14) the
    reference [r; r_dot] for the plant's PD.

    Args:
        q0: the initial reference [rad].
        limits: the arm's limits (velocity, the bound on r_dot).
        time_step: the plant step [s].
        acceleration: the bound on r_ddot [rad/s^2], per joint or one for all.
        speed_fraction: the reference's speed bound as a fraction of each joint's limit (headroom
            for the servo's tracking overshoot).
    """

    def __init__(self, q0, limits: ArmLimits, *, time_step: float, acceleration, speed_fraction: float = 1.0):
        super().__init__()
        if not (np.isfinite(time_step) and time_step > 0):
            raise ConfigurationError(f"JointSpeedGovernor time_step must be finite and > 0, got {time_step!r}")
        self._h = float(time_step)
        if not 0.0 < speed_fraction <= 1.0:
            raise ConfigurationError(f"JointSpeedGovernor speed_fraction must be in (0, 1], got {speed_fraction!r}")
        self._v_max = speed_fraction * limits.velocity
        self._a_max = np.broadcast_to(np.asarray(acceleration, dtype=float), (7,)).copy()
        if not np.all(np.isfinite(self._a_max) & (self._a_max > 0)):
            raise ConfigurationError(f"JointSpeedGovernor acceleration must be finite and > 0, got {acceleration!r}")
        self._in = self.DeclareVectorInputPort("desired_state_in", 14)
        self._state = self.DeclareDiscreteState(np.concatenate([np.asarray(q0, dtype=float), np.zeros(7)]))
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.0, self._update)
        self.DeclareStateOutputPort("desired_state", self._state)

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value()
        r, r_dot = govern_reference(x[:7], x[7:], self._in.Eval(context)[:7], self._v_max, self._a_max, self._h)
        discrete_state.get_mutable_vector(self._state).SetFromVector(np.concatenate([r, r_dot]))


def speed_barrier_torque(v: np.ndarray, v_max: np.ndarray, onset: float, gain: np.ndarray) -> np.ndarray:
    """The braking torque of a joint above ``onset`` x its speed limit [N m]: -gain (v - clip(v, +-onset v_max))."""
    return -gain * (v - np.clip(v, -onset * v_max, onset * v_max))


def coupled_barrier_torque(
    v: np.ndarray, v_max: np.ndarray, onset: float, M: np.ndarray, fraction: float, h: float
) -> np.ndarray:
    """The braking torque that removes ``fraction`` of every joint's excess over ``onset`` x its limit in one
    step ``h`` of the arm's mass matrix ``M`` [N m]: fraction / h x M (clip(v) - v). An explicit brake
    sized by each joint's own inertia (M_ii) is unstable where the chain couples the joints (the inertia
    a joint's torque meets is 1 / (M^-1)_ii, up to 25 times smaller in the random-command test); through
    M the brake's step is the same contraction of the excess, (1 - fraction), at every configuration."""
    return (fraction / h) * (M @ speed_barrier_torque(v, v_max, onset, np.ones_like(v)))


class JointSpeedBarrier(LeafSystem):
    """Baxter's joint speed limit in the actuators: joints moving faster than ``onset`` x their limit
    (pushed by the others, or catching up with the reference) are braked in proportion to the excess,
    through the arm's mass matrix at the measured configuration (:func:`coupled_barrier_torque`).

    .. pydrake_system::

        name: JointSpeedBarrier
        input_ports:
        - state
        output_ports:
        - actuation

    ``state`` (14) the arm's measured [q; v]; ``actuation`` (7) [N m] the feedforward torque added to
    the PD's (the plant's actuation input). Each step removes ``gain_fraction`` of the excess (an
    explicit brake: stable below 2). The mass matrix is the arm's block with the rest of the plant at
    its default positions (the fingers' 2 cm of travel are left out).
    """

    def __init__(self, limits: ArmLimits, *, plant, side: str, time_step: float, onset: float, gain_fraction: float):
        super().__init__()
        if not (0.0 < onset <= 1.0 and 0.0 < gain_fraction < 2.0):
            raise ConfigurationError(
                f"JointSpeedBarrier onset must be in (0, 1] and gain_fraction in (0, 2), got "
                f"{onset!r}, {gain_fraction!r}"
            )
        self._v_max, self._onset = limits.velocity.copy(), float(onset)
        self._v_onset = self._onset * self._v_max
        self._fraction, self._h = float(gain_fraction), float(time_step)
        self._plant, self._plant_context = plant, plant.CreateDefaultContext()
        joints = [plant.GetJointByName(name) for name in arm_joint_names(side)]
        self._q_index = np.array([joint.position_start() for joint in joints])
        self._v_index = np.array([joint.velocity_start() for joint in joints])
        self._state = self.DeclareVectorInputPort("state", 14)
        self.DeclareVectorOutputPort("actuation", 7, self._calc)

    def _calc(self, context, output):
        x = self._state.Eval(context)
        v = x[7:]
        if (np.abs(v) <= self._v_onset).all():
            output.SetFromVector(np.zeros(7))
            return
        q = self._plant.GetPositions(self._plant_context)
        q[self._q_index] = x[:7]
        self._plant.SetPositions(self._plant_context, q)
        M = self._plant.CalcMassMatrix(self._plant_context)[np.ix_(self._v_index, self._v_index)]
        output.SetFromVector(coupled_barrier_torque(v, self._v_max, self._onset, M, self._fraction, self._h))
