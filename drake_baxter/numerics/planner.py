"""One tick of the teleoperation motion planner (thesis 4.2 flowchart and 5.2.5), as plain numerics.

Each tick: the operator's target pose advances by the commanded twist; the
pose error from the reference angles' pose to the target, divided by the
tick, is the end-effector twist handed to the redundancy resolution
(:func:`drake_baxter.numerics.redundancy.resolve_rates`); the resulting joint rates
times the tick are the step added to the previous joint command.

Which angles are the reference is the wiring (``joint_feedback``):

* ``"measured"``: the latest measured angles that came back over the link,
  as the thesis's teleoperation did (5.2.5). The step computed from a lagged
  measurement is added to the previous *command*, so between two measurement
  updates the same remaining error is added again at every tick: integral
  action whose gain grows with the planner rate (the vibration of 5.5).
* ``"own_command"``: the planner's own last command (Drake's
  DifferentialInverseKinematicsIntegrator default), plus a slow, bounded
  correction towards the measured angles so that command and robot cannot
  drift apart for good.
* ``"measured_step"``: the literal reading of 4.2 and 5.2.5: the step computed
  from the measured angles is added to the *measured angles*, command =
  measured + step. Between two measurement updates every tick sends the same
  command (no integration); an arm that is held back does not make the
  command drift (docs/rate_mismatch.md §1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drake_baxter.numerics.kinematics import BaxterArm, orientation_error, pose_from_vector, pose_to_vector
from drake_baxter.numerics.redundancy import RateResolver, RateSolution, RedundancyParams, resolve_rates
from drake_baxter.robot.baxter_spec import ArmLimits

__all__ = [
    "PlannerSettings",
    "PlannerTick",
    "PlannerState",
    "planner_tick",
    "planner_update",
    "ik_step",
    "follow_operator",
    "reference_angles",
    "pose_error",
    "rotation_exp",
    "advance_target",
    "clamp_target_lead",
]

JOINT_FEEDBACK = ("measured", "own_command", "measured_step")
#: The wirings whose step starts from the measured angles.
FROM_MEASURED = ("measured", "measured_step")


def rotation_exp(omega_dt: np.ndarray) -> np.ndarray:
    """Rodrigues: the rotation by the rotation vector ``omega_dt`` [rad]."""
    x, y, z = float(omega_dt[0]), float(omega_dt[1]), float(omega_dt[2])
    angle = math.sqrt(x * x + y * y + z * z)
    if angle < 1e-12:
        return np.eye(3)
    x, y, z = x / angle, y / angle, z / angle
    s, c = math.sin(angle), math.cos(angle)
    v = 1.0 - c
    return np.array(
        [
            [c + x * x * v, x * y * v - z * s, x * z * v + y * s],
            [x * y * v + z * s, c + y * y * v, y * z * v - x * s],
            [x * z * v - y * s, y * z * v + x * s, c + z * z * v],
        ]
    )


def pose_error(X: np.ndarray, X_target: np.ndarray) -> np.ndarray:
    """[p_target - p; e_o(R, R_target)] (eq. 3.7), both poses in the same frame [m, rad]."""
    return np.concatenate([X_target[:3, 3] - X[:3, 3], orientation_error(X[:3, :3], X_target[:3, :3])])


def advance_target(X_target: np.ndarray, twist: np.ndarray, dt: float, control_frame: str) -> np.ndarray:
    """The target pose after ``dt`` at ``twist`` = [v; w], in base or in the target's own axes."""
    v, w = twist[:3], twist[3:]
    R = X_target[:3, :3]
    if control_frame == "end_effector":  # eq. 3.39's frame: the twist is in the end effector's axes
        v, w = R @ v, R @ w
    X = np.eye(4)
    X[:3, :3] = rotation_exp(w * dt) @ R
    X[:3, 3] = X_target[:3, 3] + v * dt
    return X


def clamp_target_lead(X_target: np.ndarray, X_ref: np.ndarray, max_lead_m: float, max_lead_rad: float) -> np.ndarray:
    """Anti-windup: pulls the target back to within ``max_lead`` of the reference pose."""
    X = X_target.copy()
    dp = X[:3, 3] - X_ref[:3, 3]
    distance = float(np.linalg.norm(dp))
    if distance > max_lead_m:
        X[:3, 3] = X_ref[:3, 3] + dp * (max_lead_m / distance)
    R_rel = X_ref[:3, :3].T @ X[:3, :3]
    angle = float(np.arccos(np.clip((np.trace(R_rel) - 1.0) / 2.0, -1.0, 1.0)))
    if angle > max_lead_rad:
        axis = np.array([R_rel[2, 1] - R_rel[1, 2], R_rel[0, 2] - R_rel[2, 0], R_rel[1, 0] - R_rel[0, 1]])
        norm = float(np.linalg.norm(axis))
        if norm > 1e-9:  # near pi the axis is ill-defined; leave such a target alone
            X[:3, :3] = X_ref[:3, :3] @ rotation_exp(axis / norm * max_lead_rad)
    return X


@dataclass(frozen=True)
class PlannerSettings:
    """Everything a planner tick needs besides its state.

    Attributes:
        method: redundancy-resolution method, one of the registry's compiled ones
            (:data:`drake_baxter.numerics.methods.COMPILED_METHODS`).
        params: SR damping and limit band.
        joint_feedback: one of JOINT_FEEDBACK (module docstring).
        control_frame: "base" or "end_effector": the frame of the twist command.
        correction_rate: own_command: pull towards the measured angles [1/s].
        max_correction_speed: own_command: bound of that pull [rad/s].
        max_lead_m, max_lead_rad: anti-windup bounds of the target's lead [m, rad].
    """

    method: str = "forecast_new_safety"
    params: RedundancyParams = RedundancyParams()
    joint_feedback: str = "own_command"
    control_frame: str = "base"
    correction_rate: float = 0.5
    max_correction_speed: float = 0.05
    max_lead_m: float = 0.05
    max_lead_rad: float = 0.25


@dataclass(frozen=True)
class PlannerTick:
    """The outcome of one tick: the next joint command, the new target and the solver's diagnostics."""

    q_command: np.ndarray
    X_target: np.ndarray
    solution: RateSolution


def planner_tick(
    arm: BaxterArm,
    limits: ArmLimits,
    settings: PlannerSettings,
    *,
    q_command: np.ndarray,
    q_measured: np.ndarray,
    q_prev_reference: np.ndarray,
    X_target: np.ndarray,
    twist: np.ndarray,
    dt: float,
    resolver: RateResolver | None = None,
) -> PlannerTick:
    """One tick of the planner at period ``dt`` [s], for a valid (finite, fresh) twist [m/s, rad/s]:
    the target follows the operator (:func:`follow_operator`), then one IK step towards it.

    Args:
        q_command: the previous joint command [rad].
        q_measured: the latest measured joint angles delivered by the link [rad].
        q_prev_reference: the reference angles of the previous tick (Alqasemi's conditions) [rad].
        X_target: the operator's target pose in base before this tick.
        twist: the commanded twist [v; w] in ``settings.control_frame``; zeros to hold.
        resolver: a RateResolver for ``limits`` and ``settings`` (skips per-call checks),
            or None to call resolve_rates.
    """
    X_ref, J = arm.fk_and_jacobian(reference_angles(settings, q_command, q_measured))
    X_target = follow_operator(X_target, twist, dt, X_ref, settings)
    return _ik_step(X_ref, J, limits, settings, q_command, q_measured, q_prev_reference, X_target, dt, resolver)


@dataclass
class PlannerState:
    """What a planner carries from tick to tick (the planner system's discrete state), as arrays
    that :func:`planner_update` updates in place.

    Attributes:
        q_command: the last joint command (7) [rad].
        q_prev: the reference angles of the previous tick (7) [rad].
        target: the operator's target pose in base, [p; quaternion wxyz] (7).
        diagnostics: [w, k, W^-1 diagonal (0 = frozen), condition codes] (16) of the last IK step.
        rejected: non-finite twists rejected so far (1).
    """

    q_command: np.ndarray
    q_prev: np.ndarray
    target: np.ndarray
    diagnostics: np.ndarray
    rejected: np.ndarray

    @classmethod
    def initial(cls, arm: BaxterArm, q0: np.ndarray) -> PlannerState:
        """At rest at q0, the target on q0's tool pose."""
        diagnostics = np.zeros(16)
        diagnostics[2:9] = 1.0
        q0 = np.array(q0, dtype=float)
        return cls(q0.copy(), q0.copy(), pose_to_vector(arm.fk(q0)), diagnostics, np.zeros(1))


def planner_update(
    arm: BaxterArm,
    limits: ArmLimits,
    settings: PlannerSettings,
    state: PlannerState,
    *,
    twist: np.ndarray,
    stamp: float,
    q_measured: np.ndarray,
    t: float,
    dt: float,
    timeout: float,
    resolver: RateResolver | None = None,
) -> None:
    """The planner system's tick at time ``t`` [s], on ``state`` in place.

    A non-finite twist is rejected (counted; the arm holds). A non-finite measurement is
    replaced by the last command. A twist sampled (``stamp``) more than ``timeout`` [s]
    before ``t`` is stale: the command holds and the target is re-anchored on the
    reference pose, so nothing is made up when commands resume. Otherwise one
    :func:`planner_tick`.
    """
    if not np.all(np.isfinite(twist)):
        state.rejected[0] += 1.0
        return
    if not np.all(np.isfinite(q_measured)):
        q_measured = state.q_command  # never let a broken measurement into the solve
    q_command = state.q_command.copy()
    reference = reference_angles(settings, q_command, q_measured).copy()
    q_prev = state.q_prev.copy()
    state.q_prev[:] = reference
    if not t - stamp <= timeout:
        state.target[:] = pose_to_vector(arm.fk(reference))
        return
    tick = planner_tick(
        arm,
        limits,
        settings,
        q_command=q_command,
        q_measured=np.array(q_measured, dtype=float),
        q_prev_reference=q_prev,
        X_target=pose_from_vector(state.target),
        twist=twist,
        dt=dt,
        resolver=resolver,
    )
    state.q_command[:] = tick.q_command
    state.target[:] = pose_to_vector(tick.X_target)
    weights = tick.solution.weights
    state.diagnostics[:] = np.concatenate(
        [[tick.solution.w, tick.solution.k], np.where(np.isinf(weights), 0.0, 1.0 / weights), tick.solution.conditions]
    )


def reference_angles(settings: PlannerSettings, q_command: np.ndarray, q_measured: np.ndarray) -> np.ndarray:
    """The angles a step starts from: the measured ones or the planner's own command (the wiring)."""
    return q_measured if settings.joint_feedback in FROM_MEASURED else q_command


def follow_operator(
    X_target: np.ndarray, twist: np.ndarray, dt: float, X_ref: np.ndarray, settings: PlannerSettings
) -> np.ndarray:
    """The target after ``dt`` at ``twist``, kept within the anti-windup lead of the reference pose."""
    return clamp_target_lead(
        advance_target(X_target, twist, dt, settings.control_frame), X_ref, settings.max_lead_m, settings.max_lead_rad
    )


def ik_step(
    arm: BaxterArm,
    limits: ArmLimits,
    settings: PlannerSettings,
    *,
    q_command: np.ndarray,
    q_measured: np.ndarray,
    q_prev_reference: np.ndarray,
    X_target: np.ndarray,
    dt: float,
    resolver: RateResolver | None = None,
) -> PlannerTick:
    """One IK step of period ``dt`` [s] towards a given target (the target is not advanced)."""
    X_ref, J = arm.fk_and_jacobian(reference_angles(settings, q_command, q_measured))
    return _ik_step(X_ref, J, limits, settings, q_command, q_measured, q_prev_reference, X_target, dt, resolver)


def _ik_step(
    X_ref, J, limits, settings, q_command, q_measured, q_prev_reference, X_target, dt, resolver
) -> PlannerTick:
    q_reference = reference_angles(settings, q_command, q_measured)
    twist_step = pose_error(X_ref, X_target) / dt
    if resolver is None:
        solution = resolve_rates(
            J, twist_step, q_reference, q_prev_reference, dt, limits, settings.method, settings.params
        )
    else:
        solution = resolver(J, twist_step, q_reference, q_prev_reference, dt)
    # The step is added to the previous command, or (measured_step) to the measured angles.
    q_next = (q_measured if settings.joint_feedback == "measured_step" else q_command) + solution.qdot * dt
    if settings.joint_feedback == "own_command" and settings.correction_rate > 0:
        bound = settings.max_correction_speed * dt
        q_next = q_next + np.clip(settings.correction_rate * dt * (q_measured - q_command), -bound, bound)
    return PlannerTick(q_command=q_next, X_target=X_target, solution=solution)
