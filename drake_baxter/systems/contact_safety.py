"""Baxter's contact safety: an impact on an arm stops it for 2 s, then it moves again.

The Baxter SDK wiki (Collision Avoidance and Detection) describes it: "Impact is detected when a
sudden change in torque is sensed across any of the joint ... the robot comes to a stop for 2
seconds before attempting to move again". A real Baxter has joint torque sensing (series elastic
actuators) and no force sensor on its links, so the external torque is estimated as it can be
there: a generalized-momentum observer (numerics.momentum_observer) on the measured joint state
and the applied joint torques, with the plant's mass matrix, Coriolis and gravity terms. Reading
Drake's contact results instead would see what no Baxter can (and which body touched what); the
observer sees a grasped object's weight, a push and a collision alike, as the real robot's
estimator must (tests/test_contact_safety.py checks it against Drake's contact forces and an
applied generalized force).

Between the arm's self-collision avoidance and its speed governor, at every plant step (Baxter's
motor loop rather than its 100 Hz command rate: an impact stops the arm within one step). On a
trip (any joint's residual |r_i| above its threshold) the arm's servo reference is held at the
measured position for ``hold_s``; it then moves back to the command within the joint speed limits and
an acceleration bound (the speed governor's time-optimal profile) and passes it on once there. Suppressed (scenario
``safety.suppress_contact_{side}`` or the input
``suppress_contact_safety`` above 0.5, as the SDK's ``suppress_contact_safety`` topic), the
observer runs and nothing trips.
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.momentum_observer import impact_ratio, observer_step
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.baxter_spec import ArmLimits
from drake_baxter.systems.joint_speed_governor import govern_reference

__all__ = ["DETECTION_STATE_FIELDS", "ArmsMomentumTerms", "ContactSafety", "arm_momentum_terms"]

#: The entries of ``collision_detection_state``: the arm stopped by an impact (Baxter's
#: CollisionDetectionState.collision_state), impacts so far, this step's largest |r_i| /
#: threshold_i, and its peak so far.
DETECTION_STATE_FIELDS = ("collision_state", "impacts", "ratio", "peak_ratio")

#: The central difference's step along the motion for M_dot v [s] (its error is about (step x speed)^2
#: relative: below 1e-8 at Baxter's speeds).
_MDOT_STEP_S = 1e-5

#: The return after a hold hands over to the command once this close on every joint [rad].
_CAUGHT_UP_RAD = 1e-6

# Modes of the servo reference.
_PASS, _HOLD, _RETURN = 0.0, 1.0, 2.0


def arm_momentum_terms(
    plant, context, velocity_index: np.ndarray, moving_q: np.ndarray, moving_v: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(p, C^T v + tau_g) of one arm's joints in the plant's ``context`` (which is left as it was).

    ``velocity_index`` the arm's joints' velocity indices; ``moving_q``/``moving_v`` the position and
    velocity indices of the one-dof joints whose motion changes the arm's rows of M (the arm's and its
    gripper's: q_dot = v there). C^T v is M_dot v - C v, M_dot v by a central difference along v.
    The one-arm reference that :class:`ArmsMomentumTerms` (what ContactSafety runs) is tested against."""
    q, v = plant.GetPositions(context), plant.GetVelocities(context)
    M = plant.CalcMassMatrix(context)
    bias = plant.CalcBiasTerm(context)  # C(q, v) v
    gravity = plant.CalcGravityGeneralizedForces(context)
    rows = M[velocity_index]
    delta = np.zeros_like(q)
    delta[moving_q] = _MDOT_STEP_S * v[moving_v]
    plant.SetPositions(context, q + delta)
    M_plus = plant.CalcMassMatrix(context)[velocity_index]
    plant.SetPositions(context, q - delta)
    M_minus = plant.CalcMassMatrix(context)[velocity_index]
    plant.SetPositions(context, q)
    M_dot_v = (M_plus - M_minus) @ v / (2.0 * _MDOT_STEP_S)
    return rows @ v, M_dot_v - bias[velocity_index] + gravity[velocity_index]


class ArmsMomentumTerms:
    """:func:`arm_momentum_terms` of several arms of one plant at once, remembered for the last state.

    The arms' ContactSafety systems sample the same plant state at the same step; computed together,
    M, the bias and gravity are computed once, and M(q +- delta) once with every arm's joints moved:
    the arms are separate chains from the fixed torso, so an arm's rows of M do not depend on another
    arm's joints at all (the composite-body algorithm's entries of its rows involve only its own
    bodies), and each arm's result is bit-identical to its own call (tests/test_contact_safety.py)."""

    def __init__(self, plant):
        self._plant, self._context = plant, plant.CreateDefaultContext()
        self._nq = plant.num_positions()
        self._arms: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        self._moving_q, self._moving_v = np.zeros(0, int), np.zeros(0, int)
        self._key: bytes | None = None  # the bits of the state the terms are of
        self._terms: dict = {}

    @property
    def plant(self):
        """The plant whose terms these are."""
        return self._plant

    def add_arm(self, side: str, velocity_index: np.ndarray, moving_q: np.ndarray, moving_v: np.ndarray) -> None:
        """Registers an arm (its indices as :func:`arm_momentum_terms` takes them); their moving
        joints must not overlap another arm's."""
        if side in self._arms or np.intersect1d(moving_q, self._moving_q).size:
            raise ConfigurationError(f"ArmsMomentumTerms: arm {side!r} is already registered or shares joints")
        self._arms[side] = (np.asarray(velocity_index), np.asarray(moving_q), np.asarray(moving_v))
        self._moving_q = np.concatenate([self._moving_q, moving_q]).astype(int)
        self._moving_v = np.concatenate([self._moving_v, moving_v]).astype(int)
        self._key = None

    def terms(self, plant_state: np.ndarray, side: str) -> tuple[np.ndarray, np.ndarray]:
        """(p, C^T v + tau_g) of ``side``'s joints at the plant's ``plant_state`` [q; v]."""
        plant_state = np.asarray(plant_state, dtype=float)
        key = plant_state.tobytes()
        if key != self._key:
            self._compute(plant_state.copy())
            self._key = key
        return self._terms[side]

    def _compute(self, plant_state: np.ndarray) -> None:
        plant, context = self._plant, self._context
        plant.SetPositionsAndVelocities(context, plant_state)
        q, v = plant_state[: self._nq], plant_state[self._nq :]
        M = plant.CalcMassMatrix(context)
        bias = plant.CalcBiasTerm(context)
        gravity = plant.CalcGravityGeneralizedForces(context)
        delta = np.zeros_like(q)
        delta[self._moving_q] = _MDOT_STEP_S * v[self._moving_v]
        plant.SetPositions(context, q + delta)
        M_plus = plant.CalcMassMatrix(context)
        plant.SetPositions(context, q - delta)
        M_minus = plant.CalcMassMatrix(context)
        self._terms = {}
        for side, (index, _, _) in self._arms.items():
            M_dot_v = (M_plus[index] - M_minus[index]) @ v / (2.0 * _MDOT_STEP_S)
            self._terms[side] = (M[index] @ v, M_dot_v - bias[index] + gravity[index])


class ContactSafety(LeafSystem):
    """One arm's impact detection (a momentum observer) and stop.

    .. pydrake_system::

        name: ContactSafety
        input_ports:
        - plant_state
        - actuation
        - desired_state_in
        - suppress_contact_safety
        output_ports:
        - desired_state
        - collision_detection_state
        - external_torque

    ``plant_state`` the plant's full state; ``actuation`` (7) the arm's net actuation [N m] (the
    plant's, as applied over the last step); ``desired_state_in`` (14) the upstream [q; v];
    ``suppress_contact_safety`` (1, unconnected: the scenario's setting) suppresses above 0.5.
    ``desired_state`` (14) [q; v] for the servo; ``collision_detection_state`` the
    DETECTION_STATE_FIELDS; ``external_torque`` (7) the observer's residual r [N m].

    Args:
        plant: the finalized plant (its own context is made here).
        instances: the plant's BaxterInstances (the arm's and its gripper's joints).
        side: "right" or "left".
        q0: the arm's initial command [rad].
        limits: the arm's limits (the held position's range, the speed of the return after a hold).
        time_step: the plant step [s] (the observer's sample).
        gain: the observer's K [1/s], in (0, 2 / time_step).
        threshold: the trip level per joint (7, or one for all) [N m].
        hold_s: how long a trip holds the arm [s].
        return_acceleration: the bound on the reference's acceleration on its way back to the command
            [rad/s^2] (7, or one for all; the speed governor's).
        suppressed: the scenario's suppression of this arm.
        momentum: the ArmsMomentumTerms this arm shares with the plant's other arms (None: its own).
    """

    def __init__(
        self,
        plant,
        instances,
        side: str,
        q0,
        limits: ArmLimits,
        *,
        time_step: float,
        gain: float,
        threshold,
        hold_s: float,
        return_acceleration,
        suppressed: bool = False,
        momentum: ArmsMomentumTerms | None = None,
    ):
        super().__init__()
        if side not in spec.SIDES:
            raise ConfigurationError(f"ContactSafety side must be one of {', '.join(spec.SIDES)}, got {side!r}")
        if not (np.isfinite(time_step) and time_step > 0.0):
            raise ConfigurationError(f"ContactSafety time_step must be finite and > 0, got {time_step!r}")
        if not (np.isfinite(gain) and 0.0 < gain * time_step < 2.0):
            raise ConfigurationError(
                f"ContactSafety gain must be in (0, 2 / time_step = {2.0 / time_step:g}) 1/s, got {gain!r}"
            )
        self._threshold = np.broadcast_to(np.asarray(threshold, dtype=float), (7,)).copy()
        if not np.all(np.isfinite(self._threshold) & (self._threshold > 0.0)):
            raise ConfigurationError(f"ContactSafety threshold must be finite and > 0 [N m], got {threshold!r}")
        if not (np.isfinite(hold_s) and hold_s >= 0.0):
            raise ConfigurationError(f"ContactSafety hold_s must be finite and >= 0, got {hold_s!r}")
        self._side = side
        self._h, self._gain, self._hold_s, self._suppressed = float(time_step), float(gain), float(hold_s), suppressed
        self._v_max, self._lower, self._upper = limits.velocity.copy(), limits.lower.copy(), limits.upper.copy()
        self._a_max = np.broadcast_to(np.asarray(return_acceleration, dtype=float), (7,)).copy()
        if not np.all(np.isfinite(self._a_max) & (self._a_max > 0.0)):
            raise ConfigurationError(
                f"ContactSafety return_acceleration must be finite and > 0, got {return_acceleration!r}"
            )
        joints = [plant.GetJointByName(name) for name in spec.arm_joint_names(side)]
        self._v_index = np.array([joint.velocity_start() for joint in joints])
        self._v_rows = plant.num_positions() + self._v_index  # the arm's velocities in the plant state
        self._damping = np.array([joint.default_damping_vector()[0] for joint in joints])
        self._q_index = np.array([joint.position_start() for joint in joints])
        # The net actuation's entries are the arm's actuators, in actuator order: which joint each drives.
        order = [
            plant.get_joint_actuator(index).joint().velocity_start()
            for index in plant.GetJointActuatorIndices(instances.arms[side])
        ]
        self._actuation_rows = np.array([order.index(v) for v in self._v_index])
        # The one-dof joints whose motion changes the arm's rows of M: the arm's and its gripper's.
        moving = [
            plant.get_joint(index)
            for instance in (instances.arms[side], instances.grippers[side])
            for index in plant.GetJointIndices(instance)
        ]
        moving = [joint for joint in moving if joint.num_positions() == 1 and joint.num_velocities() == 1]
        self._momentum = ArmsMomentumTerms(plant) if momentum is None else momentum
        if self._momentum.plant is not plant:
            raise ConfigurationError("ContactSafety momentum terms must be of the same plant")
        self._momentum.add_arm(
            side,
            self._v_index,
            np.array([joint.position_start() for joint in moving], dtype=int),
            np.array([joint.velocity_start() for joint in moving], dtype=int),
        )
        self._state_port = self.DeclareVectorInputPort("plant_state", plant.num_multibody_states())
        self._actuation_port = self.DeclareVectorInputPort("actuation", 7)
        self._in = self.DeclareVectorInputPort("desired_state_in", 14)
        self._suppress = self.DeclareVectorInputPort("suppress_contact_safety", 1)
        # The observer: p_hat, r, beta of the last sample, and whether it has started.
        self._observer = self.DeclareDiscreteState(22)
        self._mode = self.DeclareDiscreteState(np.array([_PASS, -np.inf]))  # mode, the hold's end time [s]
        self._reference = self.DeclareDiscreteState(np.concatenate([np.asarray(q0, dtype=float), np.zeros(7)]))
        self._report = self.DeclareDiscreteState(len(DETECTION_STATE_FIELDS))
        self.DeclarePeriodicDiscreteUpdateEvent(self._h, 0.0, self._update)
        self.DeclareVectorOutputPort(
            "desired_state",
            14,
            self._calc_desired,
            prerequisites_of_calc={
                self._in.ticket(),
                self.discrete_state_ticket(self._mode),
                self.discrete_state_ticket(self._reference),
            },
        )
        self.DeclareStateOutputPort("collision_detection_state", self._report)
        self.DeclareVectorOutputPort(
            "external_torque",
            7,
            lambda context, output: output.SetFromVector(context.get_discrete_state(self._observer).get_value()[7:14]),
            prerequisites_of_calc={self.discrete_state_ticket(self._observer)},
        )

    def suppressed(self, context) -> bool:
        """Whether the arm's contact safety is suppressed now."""
        return bool(self._suppress.Eval(context)[0] > 0.5) if self._suppress.HasValue(context) else self._suppressed

    def _calc_desired(self, context, output):
        if context.get_discrete_state(self._mode).GetAtIndex(0) == _PASS:
            output.SetFromVector(self._in.Eval(context))
        else:
            output.SetFromVector(context.get_discrete_state(self._reference).get_value())

    def residual_step(self, observer: np.ndarray, plant_state: np.ndarray, actuation: np.ndarray) -> np.ndarray:
        """The observer's state [p_hat; r; beta; started] after one sample of ``plant_state`` and the
        arm's ``actuation`` applied over the sample (no Drake context of this system)."""
        p, beta = self._momentum.terms(plant_state, self._side)
        if observer[21] < 0.5:  # the first sample: the integral starts at the measured momentum
            return np.concatenate([p, np.zeros(7), beta, [1.0]])
        tau = actuation[self._actuation_rows] - self._damping * plant_state[self._v_rows]
        p_hat, r = observer_step(observer[:7], observer[7:14], observer[14:21], p, tau, beta, self._gain, self._h)
        return np.concatenate([p_hat, r, beta, [1.0]])

    def _update(self, context, discrete_state):
        plant_state = self._state_port.Eval(context)
        observer = self.residual_step(
            context.get_discrete_state(self._observer).get_value(), plant_state, self._actuation_port.Eval(context)
        )
        discrete_state.get_mutable_vector(self._observer).SetFromVector(observer)
        ratio = impact_ratio(observer[7:14], self._threshold)
        mode, hold_end = context.get_discrete_state(self._mode).get_value()
        reference = context.get_discrete_state(self._reference).get_value().copy()
        report = context.get_discrete_state(self._report).get_value().copy()
        t, q_in = context.get_time(), self._in.Eval(context)
        if mode != _HOLD and ratio > 1.0 and not self.suppressed(context):  # a trip: hold where the arm is
            mode, hold_end = _HOLD, t + self._hold_s
            # (within the joint limits: a measured angle may stand a hair past one)
            reference = np.concatenate([np.clip(plant_state[self._q_index], self._lower, self._upper), np.zeros(7)])
            report[1] += 1.0
        elif mode == _HOLD and t >= hold_end:
            mode = _RETURN
        if mode == _RETURN:  # back to the command within the speed and acceleration limits, then pass it on
            r, r_dot = govern_reference(reference[:7], reference[7:], q_in[:7], self._v_max, self._a_max, self._h)
            reference = np.concatenate([r, r_dot])
            if np.max(np.abs(r - q_in[:7])) <= _CAUGHT_UP_RAD:
                mode = _PASS
        elif mode == _PASS:
            reference = q_in.copy()
        discrete_state.get_mutable_vector(self._mode).SetFromVector([mode, hold_end])
        discrete_state.get_mutable_vector(self._reference).SetFromVector(reference)
        report[0], report[2], report[3] = float(mode == _HOLD), ratio, max(report[3], ratio)
        discrete_state.get_mutable_vector(self._report).SetFromVector(report)
