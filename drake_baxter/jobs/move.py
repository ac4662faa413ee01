"""One arm from a start to a goal along a straight Cartesian path: the loop of thesis section 4.2.

The loop, as plain numerics (no Drake context except for the ``drake_qp`` baseline):

1. Waypoints. The tool origin moves on the straight segment from the start to
   the goal at the end-effector ``speed`` [m/s]; the orientation is
   interpolated along the same parameter by slerp (``R_start exp(s log(R_start^T
   R_goal))``). The duration is ``distance / speed`` as in the thesis; an
   orientation change that would need more than ``angular_speed`` [rad/s]
   stretches it to ``angle / angular_speed`` (so an orientation-only move lasts
   ``angle / angular_speed``). One waypoint per time increment ``dt``.
2. One IK step per increment: the twist is ``pose_error(current, waypoint) /
   dt`` (eq. 3.7 for the orientation), the joint rates come from
   :func:`drake_baxter.numerics.redundancy.resolve_rates` with the chosen method, and
   ``q += qdot dt``.
3. A final convergence phase at the goal: up to ``settle_s`` more steps with
   the goal itself as the waypoint, stopping early once the pose error is at
   the rounding floor. The thesis's loop ends on the last waypoint, which is
   the goal; each step is a Gauss-Newton step towards its waypoint, so the
   last few steps of the thesis already are such a phase. Ours makes it
   explicit, bounded and reported (``settle_steps``).

Methods: the registry's ``move`` methods (:mod:`drake_baxter.numerics.methods`): the
thesis's eight, our ``forecast_new_safety_resolve`` (recommended: the safety conditions
applied by re-solving, so no joint leaves its limits) and ``drake_qp``, Drake's
``DoDifferentialInverseKinematics`` QP with the arm's position and velocity limits, on
the same waypoints.

Units are SI inside (m, rad, s); poses given on the command line may be in cm
and in the arm's DH frame {0} (the thesis's convention) and are converted at
the edge (:func:`parse_pose`, :func:`format_pose`).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsParameters,
    DifferentialInverseKinematicsStatus,
    DoDifferentialInverseKinematics,
)
from pydrake.multibody.plant import MultibodyPlant

from drake_baxter.errors import CommandError, ConfigurationError
from drake_baxter.jobs.move_on_robot import play_on_robot, playback_to_json, write_playback_plots
from drake_baxter.jobs.plots import plot_joint_series
from drake_baxter.numerics.kinematics import BaxterArm
from drake_baxter.numerics.methods import MOVE_METHODS, RECOMMENDED_MOVE_METHOD, describe, planner_method
from drake_baxter.numerics.planner import pose_error, rotation_exp
from drake_baxter.numerics.redundancy import RedundancyParams, resolve_rates
from drake_baxter.outputs import RunFolder, check_output_file, check_outside_folder, write_text
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.baxter_spec import ArmLimits
from drake_baxter.robot.model import READY_POSE, add_baxter, arm_position_indices
from drake_baxter.validation import nonnegative_finite, positive_finite, whole_number

__all__ = [
    "DEFAULT_SPEED",
    "DEFAULT_ANGULAR_SPEED",
    "DEFAULT_DT",
    "ROTATION_TOLERANCE",
    "LIMIT_TOLERANCE",
    "LOCK_RATE_EPS",
    "LOCK_HEAVY_WEIGHT",
    "MoveResult",
    "StartIK",
    "parse_pose",
    "format_pose",
    "parse_joint_values",
    "parse_fixed_joints",
    "linear_waypoints",
    "solve_start_ik",
    "plan_linear_move",
    "move_to_json",
    "write_move_plots",
    "add_arguments",
    "run",
]

DEFAULT_SPEED = 0.05  # [m/s] a slow, teleoperation-like end-effector speed
DEFAULT_ANGULAR_SPEED = 0.5  # [rad/s] only binds for mostly-rotational moves
DEFAULT_DT = 0.01  # [s] Baxter's usual 100 Hz joint command rate
DEFAULT_SETTLE_S = 1.0  # [s] bound of the final convergence phase

#: Accepted |R^T R - I| (max entry) of a pose read from text. A rotation printed
#: to 4 decimals is off by at most 5e-5 per entry, so R^T R by at most about
#: 3e-4 per entry; the thesis's eqs. 4.1 and 4.2 are at 8.3e-5 and 8.1e-5.
ROTATION_TOLERANCE = 1e-3

#: A joint "should move" when its unweighted forecast rate exceeds this [rad/s]
#: (0.06 deg/s: far below the 0.01-0.05 rad/s of the thesis's path, far above
#: the 1e-7 rad/s of a "forecast equals current" joint at dt = 0.01 s).
LOCK_RATE_EPS = 1e-3
#: A weight at or above this (or infinite) "holds" a joint: against unit-weight
#: joints its share of the motion drops about a hundredfold.
LOCK_HEAVY_WEIGHT = 100.0
#: drake_qp has no weights: there a joint is held when its rate is below this fraction of the forecast's.
LOCK_RATE_FRACTION = 0.01

#: "Past a limit" means by more than this [rad]: QP solver tolerance, not motion (Baxter's accuracy is 4e-3).
LIMIT_TOLERANCE = 1e-9

#: Physical ranges of a move, checked before anything is allocated. Baxter's reach is about 1.2 m, so
#: no straight path between two poses it can hold is longer than about 2.5 m; goals out of reach
#: are allowed (the 4.3 study drives 1 m past it) up to MAX_PATH_M from the start.
MAX_PATH_M = 3.0
#: speed [m/s]: Baxter's end effector is not faster than about 2 m/s.
SPEED_RANGE = (1e-4, 2.0)
#: angular speed cap [rad/s]: its wrist joints turn at most 4 rad/s, so a cap of two turns a
#: second already never binds.
ANGULAR_SPEED_RANGE = (1e-4, 4.0 * math.pi)
#: time increment [s]: no controller steps faster than 10 kHz; a step over 1 s is not differential.
DT_RANGE = (1e-4, 1.0)
#: Most IK steps a move may take, path and settle phase together (about 100 MB of time series).
MAX_MOVE_STEPS = 200_000
#: Longest settle phase [s].
MAX_SETTLE_S = 60.0

_REACH_TOL_M = 1e-6  # "reached": the targets
_REACH_TOL_RAD = 1e-5
_SETTLE_FLOOR = 1e-12  # pose error at the rounding floor [m, rad]: the settle phase stops


# --------------------------------------------------------------------------- parsing and formatting


def _rotation_checked(R: np.ndarray, what: str) -> np.ndarray:
    """Raises CommandError unless R is a rotation within ROTATION_TOLERANCE; returns the nearest rotation."""
    orthonormality = float(np.max(np.abs(R.T @ R - np.eye(3))))
    det = float(np.linalg.det(R))
    if det < 0.0:
        raise CommandError(
            f"{what}: the rotation part has determinant {det:.4f}, a reflection, not a rotation; a row or "
            "column has the wrong sign (the thesis's eq. 5.8 prints the row (1, 0, 0) for (-1, 0, 0))"
        )
    if orthonormality > ROTATION_TOLERANCE:
        raise CommandError(
            f"{what}: the rotation part is not orthonormal: max |R^T R - I| = {orthonormality:.2e} "
            f"> {ROTATION_TOLERANCE:g} (more than 4-digit rounding explains)"
        )
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt


def parse_pose(text: str, *, arm: BaxterArm, frame: str = "base", units: str = "m", what: str = "pose") -> np.ndarray:
    """A 4x4 pose in base [m] from 12 comma-separated numbers (top 3 rows of the 4x4, row-major).

    Args:
        text: "r11,r12,r13,x,r21,r22,r23,y,r31,r32,r33,z".
        arm: the arm whose frame {0} ``frame="arm0"`` refers to.
        frame: "base" (the robot's base frame) or "arm0" (the arm's DH frame {0}).
        units: "m" or "cm" for the translation.
        what: name of the field in error messages.

    The rotation must be orthonormal within :data:`ROTATION_TOLERANCE` with
    determinant +1; it is then replaced by the nearest rotation (SVD).
    """
    if frame not in ("base", "arm0"):
        raise ConfigurationError(f"frame must be 'base' or 'arm0', got {frame!r}")
    scale = _unit_scale(units)
    try:
        values = [float(v) for v in str(text).split(",")]
    except ValueError:
        raise CommandError(f"{what}: expected 12 comma-separated numbers, got {text!r}") from None
    if len(values) != 12:
        raise CommandError(f"{what}: expected 12 comma-separated numbers (3 rows of the 4x4), got {len(values)}")
    if not all(math.isfinite(v) for v in values):
        raise CommandError(f"{what}: every number must be finite, got {text!r}")
    X = np.eye(4)
    X[:3, :] = np.reshape(values, (3, 4))
    X[:3, :3] = _rotation_checked(X[:3, :3], what)
    X[:3, 3] *= scale
    return arm.X_base_from_arm0(X) if frame == "arm0" else X


def format_pose(X_base: np.ndarray, *, arm: BaxterArm, frame: str = "base", units: str = "m") -> list:
    """The top 3x4 of a base-frame pose [m], expressed in ``frame`` and ``units`` (inverse of parse_pose)."""
    X = arm.X_arm0_from_base(X_base) if frame == "arm0" else np.array(X_base, dtype=float)
    X[:3, 3] /= _unit_scale(units)
    return X[:3, :].tolist()


def _unit_scale(units: str) -> float:
    if units not in ("m", "cm"):
        raise ConfigurationError(f"units must be 'm' or 'cm', got {units!r}")
    return 1.0 if units == "m" else 0.01


def parse_joint_values(text: str, *, deg: bool = False, what: str = "--start-q") -> np.ndarray:
    """Seven comma-separated joint angles s0..w2 [rad, or deg with ``deg``] as radians."""
    try:
        q = np.array([float(v) for v in str(text).split(",")])
    except ValueError:
        raise CommandError(f"{what}: expected 7 comma-separated numbers, got {text!r}") from None
    if q.shape != (7,) or not np.all(np.isfinite(q)):
        raise CommandError(f"{what}: expected 7 finite joint angles s0..w2, got {text!r}")
    return np.radians(q) if deg else q


def parse_fixed_joints(items, *, deg: bool = False, side: str | None = None) -> dict[int, float]:
    """``["w0=-175.3", ...]`` to {joint index: angle [rad]}; names are s0..w2 or right_/left_ prefixed.

    With ``side``, a prefixed name must be that arm's (``left_w0`` for the right arm is refused);
    a joint may be fixed once.
    """
    fixed = {}
    for item in items or ():
        text, sep, value = str(item).partition("=")
        prefix, _, name = text.strip().rpartition("_")
        if not sep or name not in spec.ARM_JOINT_SUFFIXES or prefix not in ("", *spec.SIDES):
            raise CommandError(
                f"--fix-joint: expected NAME=VALUE with NAME in {spec.ARM_JOINT_SUFFIXES} (or prefixed "
                f"right_/left_), got {item!r}"
            )
        if side is not None and prefix and prefix != side:
            raise CommandError(
                f"--fix-joint {item!r} names a joint of the {prefix} arm, but the move is of the "
                f"{side} arm (--arm {side})"
            )
        if spec.ARM_JOINT_SUFFIXES.index(name) in fixed:
            raise CommandError(f"--fix-joint {item!r}: joint {name} is fixed twice; fix it once")
        try:
            angle = float(value)
        except ValueError:
            raise CommandError(f"--fix-joint {item!r}: the value is not a number") from None
        if not math.isfinite(angle):
            raise CommandError(f"--fix-joint {item!r}: the value must be finite")
        fixed[spec.ARM_JOINT_SUFFIXES.index(name)] = math.radians(angle) if deg else angle
    return fixed


# --------------------------------------------------------------------------- path


def _rotation_log(R: np.ndarray) -> np.ndarray:
    """Rotation vector [rad] of R (angle in [0, pi]), robust near 0 and pi."""
    angle_axis = RotationMatrix(R).ToAngleAxis()
    return angle_axis.angle() * np.asarray(angle_axis.axis())


def linear_waypoints(
    X_start: np.ndarray, X_goal: np.ndarray, *, speed: float, dt: float, angular_speed: float = DEFAULT_ANGULAR_SPEED
) -> tuple[np.ndarray, float]:
    """The waypoints of section 4.2, shape (N, 4, 4), the last one the goal, and the duration [s].

    Duration ``T = max(distance / speed, angle / angular_speed)``; ``N = ceil(T / dt)``
    (at least 1); waypoint i (1..N) is at path parameter i / N.
    """
    for name, value, (low, high) in (
        ("speed", speed, SPEED_RANGE),
        ("dt", dt, DT_RANGE),
        ("angular_speed", angular_speed, ANGULAR_SPEED_RANGE),
    ):
        if positive_finite(value, name, maximum=high) < low:
            raise ConfigurationError(f"{name} must be at least {low:g}, got {value!r}")
    dp = X_goal[:3, 3] - X_start[:3, 3]
    distance = float(np.linalg.norm(dp))
    if not distance <= MAX_PATH_M:
        raise CommandError(
            f"the goal is {distance:.4g} m from the start; a move is at most {MAX_PATH_M:g} m (Baxter "
            "reaches about 1.2 m): check the goal's units (--units) and frame (--frame)"
        )
    rotation_vector = _rotation_log(X_start[:3, :3].T @ X_goal[:3, :3])
    duration = max(distance / speed, float(np.linalg.norm(rotation_vector)) / angular_speed)
    steps = duration / dt
    if steps > MAX_MOVE_STEPS:  # checked before the (steps, 4, 4) waypoints are allocated
        raise ConfigurationError(
            f"the move takes {duration:.4g} s, {steps:.3g} steps of dt = {dt:g} s, more than "
            f"{MAX_MOVE_STEPS}: raise the speed or dt"
        )
    n = max(1, math.ceil(steps - 1e-9))
    waypoints = np.tile(np.eye(4), (n, 1, 1))
    for i in range(1, n + 1):
        s = i / n
        waypoints[i - 1, :3, 3] = X_start[:3, 3] + s * dp
        waypoints[i - 1, :3, :3] = X_start[:3, :3] @ rotation_exp(s * rotation_vector)
    waypoints[-1] = X_goal
    return waypoints, duration


# --------------------------------------------------------------------------- rates


class _DrakeQP:
    """Drake's DoDifferentialInverseKinematics on our plant, for one arm (other joints held)."""

    def __init__(self, arm: BaxterArm, limits: ArmLimits, dt: float, fixed: np.ndarray):

        self.plant = MultibodyPlant(0.0)
        add_baxter(self.plant)
        self.plant.Finalize()
        self.context = self.plant.CreateDefaultContext()
        self.index = arm_position_indices(self.plant, arm.side)
        self.frame = self.plant.GetFrameByName(f"{arm.side}_{arm.tool}")
        nq = self.plant.num_positions()
        self.parameters = DifferentialInverseKinematicsParameters(nq, self.plant.num_velocities())
        self.parameters.set_time_step(dt)
        self.limits, self.fixed = limits, fixed
        velocity = np.zeros(nq)
        velocity[self.index] = np.where(fixed, 0.0, limits.velocity)
        self.parameters.set_joint_velocity_limits((-velocity, velocity))
        self.q_full = np.zeros(nq)

    def rates(self, q: np.ndarray, X_target: np.ndarray) -> tuple[np.ndarray, str]:
        self.q_full[self.index] = q
        lower, upper = self.q_full.copy(), self.q_full.copy()  # other joints held where they are
        # The QP needs q_current feasible: a joint a hair past a limit gets that hair of slack.
        lower[self.index] = np.minimum(self.limits.lower, q)
        upper[self.index] = np.maximum(self.limits.upper, q)
        self.parameters.set_joint_position_limits((lower, upper))
        self.plant.SetPositions(self.context, self.q_full)
        result = DoDifferentialInverseKinematics(
            self.plant, self.context, RigidTransform(X_target), self.frame, self.parameters
        )
        if result.joint_velocities is None:  # kNoSolutionFound
            return np.zeros(7), "no_solution"
        # kStuck (the direction-preserving scale alpha is tiny) still carries the QP's velocities.
        stuck = result.status == DifferentialInverseKinematicsStatus.kStuck
        return np.asarray(result.joint_velocities)[self.index], "stuck" if stuck else "ok"


# --------------------------------------------------------------------------- start IK


@dataclass(frozen=True)
class StartIK:
    """A position IK result.

    Attributes:
        q: joint angles s0..w2 [rad].
        position_residual_m, orientation_residual_rad: remaining pose error [m, rad].
        notes: what was adjusted (a fixed value snapped onto a limit).
    """

    q: np.ndarray
    position_residual_m: float
    orientation_residual_rad: float
    notes: tuple[str, ...] = ()


#: A fixed value past a limit by at most half a 0.1-degree print digit is taken as the limit itself.
_FIX_SNAP_RAD = math.radians(0.05)


def solve_start_ik(
    arm: BaxterArm,
    X_target: np.ndarray,
    *,
    fixed: dict[int, float] | None = None,
    limits: ArmLimits | None = None,
    seeds: int = 96,
    seed: int = 0,
) -> StartIK:
    """Position IK for a pose in base [m], joints inside ``limits``, the ``fixed`` joints held.

    Damped Gauss-Newton on the free joints (damping 1e-4 min(1, |error|), at most 0.5 rad per
    joint and step, steps projected onto the limit box), from the mid-range pose, Baxter's ready pose and ``seeds``
    uniform random starts (seeded: deterministic). Among the starts that
    converge (pose error <= 1e-10) it returns the one farthest from its
    limits (largest smallest margin of the free joints, relative to their
    span), else the one with the smallest error.

    A fixed value past its limit by at most 0.05 deg (half the 0.1-degree
    digit the thesis prints: its "-175.3 deg, on the limit" for w0 is 0.03 deg
    past the URDF's 3.059 rad) is set on the limit and noted; further past is
    an error.
    """
    limits = limits or arm.limits
    fixed = dict(fixed or {})
    notes = []
    for i, value in fixed.items():
        lo, hi = limits.lower[i], limits.upper[i]
        if lo <= value <= hi:
            continue
        bound = lo if value < lo else hi
        name = spec.ARM_JOINT_SUFFIXES[i]
        if abs(value - bound) > _FIX_SNAP_RAD:
            raise CommandError(
                f"--fix-joint {name}={value:.6f} rad ({math.degrees(value):.3f} deg) is outside its limits "
                f"[{lo:.6f}, {hi:.6f}] rad"
            )
        fixed[i] = float(bound)
        notes.append(
            f"fixed {name} = {math.degrees(value):.3f} deg is {math.degrees(abs(value - bound)):.3f} deg "
            f"past its limit; set on the limit {math.degrees(bound):.3f} deg"
        )
    free = np.array([i for i in range(7) if i not in fixed])
    if free.size == 0:
        raise CommandError("--fix-joint fixes all seven joints: nothing left for the IK")
    rng = np.random.default_rng(seed)
    starts = [(limits.lower + limits.upper) / 2, READY_POSE[arm.side].copy()]
    starts += [limits.lower + rng.random(7) * (limits.upper - limits.lower) for _ in range(seeds)]
    span = (limits.upper - limits.lower)[free]
    best_converged, best_margin, best_any, best_error = None, -np.inf, None, np.inf
    for q in starts:
        q = np.clip(q, limits.lower, limits.upper)
        for i, value in fixed.items():
            q[i] = value
        stalled, best_here = 0, np.inf
        for _ in range(200):
            X, J = arm.fk_and_jacobian(q)
            e = pose_error(X, X_target)
            error = float(np.linalg.norm(e))
            stalled = 0 if error < best_here * (1 - 1e-6) else stalled + 1
            best_here = min(best_here, error)
            if error < 1e-13 or stalled >= 10:  # converged, or stuck on the limit box
                break
            Jf = J[:, free]
            # Levenberg-Marquardt-like: damping shrinks with the error, so the end is Gauss-Newton fast.
            step = Jf.T @ np.linalg.solve(Jf @ Jf.T + 1e-4 * min(1.0, error) * np.eye(6), e)
            step *= min(1.0, 0.5 / max(float(np.abs(step).max()), 1e-300))  # at most 0.5 rad per joint
            q[free] = np.clip(q[free] + step, limits.lower[free], limits.upper[free])
        error = float(np.linalg.norm(pose_error(arm.fk(q), X_target)))
        if error <= 1e-10:
            margin = float(np.min(np.minimum(q[free] - limits.lower[free], limits.upper[free] - q[free]) / span))
            if margin > best_margin:
                best_converged, best_margin = q.copy(), margin
        elif error < best_error:
            best_any, best_error = q.copy(), error
    q = best_converged if best_converged is not None else best_any
    e = pose_error(arm.fk(q), X_target)
    return StartIK(
        q=q,
        position_residual_m=float(np.linalg.norm(e[:3])),
        orientation_residual_rad=float(np.linalg.norm(e[3:])),
        notes=tuple(notes),
    )


# --------------------------------------------------------------------------- the move


@dataclass
class MoveResult:
    """The outcome of :func:`plan_linear_move`. Angles [rad], times [s], poses in base [m].

    Attributes:
        method, status: the method and how the move ended: "reached" (within
            1e-6 m and 1e-5 rad), "unreachable" (stopped short with a joint
            held at a limit), "singular" (stopped short with the damping on,
            w < w0), "not_converged" (stopped short otherwise), or
            "qp_failed" (drake_qp: the QP found no solution at some step;
            those steps command zero rates).
        start_q, final_q: joint angles (7,).
        X_final, X_goal: 4x4 poses in base.
        position_error_m, orientation_error_rad: |p_goal - p| and |e_o| (eq. 3.7) at the end.
        limit_violation_s: time (steps times dt) with any joint past a position limit (by more than
            LIMIT_TOLERANCE).
        limit_violation_s_per_joint: the same per joint (7,).
        max_limit_excursion_rad: largest distance past a limit.
        max_joint_speed_ratio: max over time and joints of |qdot_i| / qdot_max_i.
        locked_joint_s: time with any joint locked: its unweighted forecast
            rate exceeds LOCK_RATE_EPS towards mid-range (it should move, and
            moving cannot cross a limit) while its weight is >= LOCK_HEAVY_WEIGHT
            or infinite (drake_qp: its rate is below LOCK_RATE_FRACTION of
            the forecast's). A joint heading for a limit and slowed or stopped
            by its weight is the method working, not a lock.
        locked_joint_s_per_joint: the same per joint (7,).
        steps, settle_steps: increments run in all, and in the convergence phase.
        duration_s: planned path time; wall_s: computing time.
        t, q, qdot, w, weights, locked, position_error, orientation_error: time series, one row per step
            (t[0] = 0 with q = start_q; qdot, w, weights, locked of step i in row i, row 0 repeats row 1).
    """

    method: str
    status: str
    start_q: np.ndarray
    final_q: np.ndarray
    X_final: np.ndarray
    X_goal: np.ndarray
    position_error_m: float
    orientation_error_rad: float
    limit_violation_s: float
    limit_violation_s_per_joint: np.ndarray
    max_limit_excursion_rad: float
    max_joint_speed_ratio: float
    locked_joint_s: float
    locked_joint_s_per_joint: np.ndarray
    steps: int
    settle_steps: int
    duration_s: float
    dt: float
    speed: float
    wall_s: float
    t: np.ndarray = field(repr=False)
    q: np.ndarray = field(repr=False)
    qdot: np.ndarray = field(repr=False)
    w: np.ndarray = field(repr=False)
    weights: np.ndarray = field(repr=False)
    locked: np.ndarray = field(repr=False)
    position_error: np.ndarray = field(repr=False)
    orientation_error: np.ndarray = field(repr=False)
    notes: list = field(default_factory=list)


def plan_linear_move(
    arm: BaxterArm,
    q_start,
    X_goal: np.ndarray,
    *,
    method: str = RECOMMENDED_MOVE_METHOD,
    speed: float = DEFAULT_SPEED,
    dt: float = DEFAULT_DT,
    params: RedundancyParams = RedundancyParams(),
    fixed_joints=(),
    angular_speed: float = DEFAULT_ANGULAR_SPEED,
    settle_s: float = DEFAULT_SETTLE_S,
    limits: ArmLimits | None = None,
) -> MoveResult:
    """Runs the section 4.2 loop from ``q_start`` [rad] to the goal pose ``X_goal`` (4x4, base, m).

    Args:
        method: one of MOVE_METHODS.
        speed: end-effector speed along the path [m/s].
        dt: time increment [s].
        params: SR damping and condition tuning (redundancy.RedundancyParams).
        fixed_joints: joint indices (0..6) held at their start angle during the move
            (their Jacobian columns are zeroed, so every method leaves them still).
        angular_speed: cap of the orientation interpolation rate [rad/s] (module docstring).
        settle_s: bound of the final convergence phase at the goal [s], >= 0.
        limits: joint limits (default the arm's, the URDF's).

    Never raises for an unreachable or singular goal: the run ends with the
    closest pose it got to and a status. A non-finite rate (it cannot happen
    with the damped inverse, but is guarded) stops the run at the last finite q.
    """
    rule = planner_method(method, MOVE_METHODS)
    nonnegative_finite(settle_s, "settle_s", maximum=MAX_SETTLE_S)
    if not isinstance(arm, BaxterArm):
        raise ConfigurationError(f"arm must be a BaxterArm, got {type(arm).__name__}")
    limits = limits or arm.limits
    q = arm.checked_q(q_start).copy()
    if np.iscomplexobj(X_goal):
        raise CommandError("X_goal must be a real 4x4 pose, got complex numbers")
    try:
        X_goal = np.array(X_goal, dtype=float)
    except (TypeError, ValueError):
        raise CommandError(f"X_goal must be a finite 4x4 pose, got {X_goal!r}") from None
    if X_goal.shape != (4, 4) or not np.all(np.isfinite(X_goal)):
        raise CommandError(f"X_goal must be a finite 4x4 pose, got shape {X_goal.shape}")
    X_goal[:3, :3] = _rotation_checked(X_goal[:3, :3], "X_goal")
    fixed = np.zeros(7, dtype=bool)
    for index in fixed_joints:
        fixed[whole_number(index, "fixed_joints entry", minimum=0, maximum=6, error=CommandError)] = True

    started = time.perf_counter()
    waypoints, duration = linear_waypoints(arm.fk(q), X_goal, speed=speed, dt=dt, angular_speed=angular_speed)
    n_path, n_settle = len(waypoints), int(round(settle_s / dt))
    if n_path + n_settle > MAX_MOVE_STEPS:  # the settle phase's steps count too
        raise ConfigurationError(
            f"the move takes {n_path} path and {n_settle} settle steps, more than "
            f"{MAX_MOVE_STEPS}: raise dt or lower settle_s"
        )
    qp = None if rule.compiled else _DrakeQP(arm, limits, dt, fixed)
    mid = (limits.lower + limits.upper) / 2

    qs, qdots, ws, weights_log, locked_log, pos_err, ori_err = [q.copy()], [], [], [], [], [], []
    q_prev, qp_failed, qp_stuck_steps, settle_steps, notes = q.copy(), False, 0, 0, []
    for step in range(n_path + n_settle):
        X_target = waypoints[min(step, n_path - 1)]
        X, J = arm.fk_and_jacobian(q)
        if step >= n_path:
            e = pose_error(X, X_goal)
            if np.linalg.norm(e[:3]) <= _SETTLE_FLOOR and np.linalg.norm(e[3:]) <= _SETTLE_FLOOR:
                break
            settle_steps += 1
        J[:, fixed] = 0.0
        twist = pose_error(X, X_target) / dt
        # Drake's QP takes the pinv solution's w and forecast for its metrics.
        solution = resolve_rates(J, twist, q, q_prev, dt, limits, method if rule.compiled else "pinv", params)
        if qp is not None:
            qdot, qp_status = qp.rates(q, X_target)
            qp_failed |= qp_status == "no_solution"
            qp_stuck_steps += qp_status == "stuck"
            weights = np.ones(7)
        else:
            qdot, weights = solution.qdot, solution.weights
        if not np.all(np.isfinite(qdot)):
            notes.append(f"non-finite joint rates at step {step + 1}: stopped at the last finite angles")
            break
        plain_rate = (solution.q_fore - q) / dt
        should_move = (np.abs(plain_rate) > LOCK_RATE_EPS) & (np.abs(solution.q_fore - mid) < np.abs(q - mid))
        if qp is not None:
            held = np.abs(qdot) < LOCK_RATE_FRACTION * np.abs(plain_rate)
        else:
            held = weights >= LOCK_HEAVY_WEIGHT
        q_prev, q = q, q + qdot * dt
        qs.append(q.copy())
        qdots.append(qdot)
        ws.append(solution.w)
        weights_log.append(weights)
        locked_log.append(should_move & held)
        e = pose_error(arm.fk(q), X_target)
        pos_err.append(np.linalg.norm(e[:3]))
        ori_err.append(np.linalg.norm(e[3:]))

    q_series = np.array(qs)
    steps = len(qdots)
    qdot_series = _with_first_row(qdots, 7)
    locked = _with_first_row(locked_log, 7).astype(bool)
    weights_series = _with_first_row(weights_log, 7)
    w_series = _with_first_row(ws, 1)[:, 0]
    X_final = arm.fk(q)
    e = pose_error(X_final, X_goal)
    position_error, orientation_error = float(np.linalg.norm(e[:3])), float(np.linalg.norm(e[3:]))
    excursion = np.maximum(limits.lower - q_series, q_series - limits.upper)  # > 0 past a limit
    past = excursion[1:] > LIMIT_TOLERANCE
    at_limit = (np.minimum(q - limits.lower, limits.upper - q) <= 1e-6) & ~fixed
    if position_error <= _REACH_TOL_M and orientation_error <= _REACH_TOL_RAD:
        status = "reached"
    elif qp_failed:
        status = "qp_failed"
    elif at_limit.any() or (past[-1].any() if steps else False):
        status = "unreachable"
    elif w_series[-1] < params.w0:
        status = "singular"
    else:
        status = "not_converged"
    if qp_stuck_steps:
        notes.append(f"drake_qp reported kStuck (direction-preserving scale near 0) at {qp_stuck_steps} steps")
    if qp_failed and status == "reached":
        notes.append("the QP found no solution at some steps (zero rates commanded there)")
    return MoveResult(
        method=method,
        status=status,
        start_q=q_series[0],
        final_q=q,
        X_final=X_final,
        X_goal=X_goal,
        position_error_m=position_error,
        orientation_error_rad=orientation_error,
        limit_violation_s=float(past.any(axis=1).sum() * dt),
        limit_violation_s_per_joint=past.sum(axis=0) * dt,
        max_limit_excursion_rad=float(max(0.0, excursion.max())),
        max_joint_speed_ratio=float(np.max(np.abs(qdot_series) / limits.velocity)),
        locked_joint_s=float(locked[1:].any(axis=1).sum() * dt),
        locked_joint_s_per_joint=locked[1:].sum(axis=0) * dt,
        steps=steps,
        settle_steps=settle_steps,
        duration_s=float(duration),
        dt=float(dt),
        speed=float(speed),
        wall_s=time.perf_counter() - started,
        t=np.arange(steps + 1) * dt,
        q=q_series,
        qdot=qdot_series,
        w=np.asarray(w_series, dtype=float),
        weights=weights_series,
        locked=locked,
        position_error=_with_first_row(pos_err, 1)[:, 0],
        orientation_error=_with_first_row(ori_err, 1)[:, 0],
        notes=notes,
    )


def _with_first_row(rows: list, width: int) -> np.ndarray:
    """Per-step rows as an array with row 0 (t = 0) a copy of row 1; zeros if there were no steps."""
    array = np.asarray(rows, dtype=float).reshape(len(rows), width)
    return np.vstack([array[:1], array]) if len(rows) else np.zeros((1, width))


# --------------------------------------------------------------------------- output


def _clean(x):
    """JSON-safe lists: inf weights become the string "inf", NaN becomes None."""
    if isinstance(x, dict):
        return {key: _clean(value) for key, value in x.items()}
    if isinstance(x, np.ndarray):
        return _clean(x.tolist())
    if isinstance(x, (list, tuple)):
        return [_clean(v) for v in x]
    if isinstance(x, (float, np.floating)):
        x = float(x)
        return "inf" if x == math.inf else None if math.isnan(x) else x
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    return x


def move_to_json(
    result: MoveResult, *, arm: BaxterArm, frame: str = "base", units: str = "m", series: bool = True
) -> dict:
    """The metrics of a move as a JSON-ready dict (final_pose in ``frame`` and ``units``)."""
    data = {
        "method": result.method,
        "status": result.status,
        "start_q": result.start_q,
        "final_q": result.final_q,
        "final_pose": format_pose(result.X_final, arm=arm, frame=frame, units=units),
        "goal_pose": format_pose(result.X_goal, arm=arm, frame=frame, units=units),
        "pose_frame": frame,
        "pose_units": units,
        "position_error_m": result.position_error_m,
        "orientation_error_rad": result.orientation_error_rad,
        "limit_violation_s": result.limit_violation_s,
        "limit_violation_s_per_joint": result.limit_violation_s_per_joint,
        "max_limit_excursion_rad": result.max_limit_excursion_rad,
        "max_joint_speed_ratio": result.max_joint_speed_ratio,
        "locked_joint_s": result.locked_joint_s,
        "locked_joint_s_per_joint": result.locked_joint_s_per_joint,
        "steps": result.steps,
        "settle_steps": result.settle_steps,
        "duration_s": result.duration_s,
        "dt": result.dt,
        "speed_m_per_s": result.speed,
        "wall_s": result.wall_s,
        "joint_names": list(spec.ARM_JOINT_SUFFIXES),
        "notes": result.notes,
    }
    if series:
        data["series"] = {
            "t": result.t,
            "q": result.q,
            "qdot": result.qdot,
            "w": result.w,
            "weights": result.weights,
            "locked": result.locked,
            "position_error_m": result.position_error,
            "orientation_error_rad": result.orientation_error,
        }
    return _clean(data)


def write_move_plots(
    out_dir: Path, result: MoveResult, *, limits: ArmLimits | None = None, prefix: str = "", title: str | None = None
) -> list[Path]:
    """Joint angles and joint velocities against time [deg, deg/s], like the thesis's figures 4.5 to 4.20."""
    limits = limits or spec.arm_limits()
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    title = title or result.method
    return [
        plot_joint_series(
            out_dir / f"{prefix}joint_angles.png",
            result.t,
            np.degrees(result.q),
            title=f"{title}: joint angles (dotted: limits)",
            ylabel="angle [deg]",
            limits=(np.degrees(limits.lower), np.degrees(limits.upper)),
        ),
        plot_joint_series(
            out_dir / f"{prefix}joint_velocities.png",
            result.t,
            np.degrees(result.qdot),
            title=f"{title}: joint velocities",
            ylabel="velocity [deg/s]",
        ),
    ]


# --------------------------------------------------------------------------- CLI


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``drake-baxter move``."""
    parser.add_argument("--arm", required=True, choices=spec.SIDES, help="which arm")
    start = parser.add_mutually_exclusive_group(required=True)
    start.add_argument("--start-q", help="start joint angles s0..w2, comma-separated [rad, deg with --deg]")
    start.add_argument(
        "--start-pose",
        help="start pose (12 numbers, top 3 rows of the 4x4), solved by IK; '--start-pose=...' if it starts with '-'",
    )
    parser.add_argument(
        "--fix-joint",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="with --start-pose: hold this joint at VALUE in the IK (repeatable), e.g. w0=-175.3",
    )
    parser.add_argument(
        "--goal-pose",
        required=True,
        help="goal pose (12 numbers, top 3 rows of the 4x4); '--goal-pose=...' if it starts with '-'",
    )
    parser.add_argument(
        "--frame",
        choices=("base", "arm0"),
        default="base",
        help="frame of the poses: the robot's base or the arm's DH frame {0} (default base)",
    )
    parser.add_argument("--units", choices=("m", "cm"), default="m", help="units of the pose translations")
    parser.add_argument("--deg", action="store_true", help="angles of --start-q and --fix-joint are in degrees")
    parser.add_argument(
        "--method",
        choices=MOVE_METHODS,
        default=RECOMMENDED_MOVE_METHOD,
        metavar="METHOD",
        help=f"redundancy resolution (default {RECOMMENDED_MOVE_METHOD}): {describe(MOVE_METHODS, sep='; ')}",
    )
    parser.add_argument(
        "--speed",
        type=float,
        default=DEFAULT_SPEED,
        help=f"end-effector speed along the path [m/s] (default {DEFAULT_SPEED})",
    )
    parser.add_argument("--dt", type=float, default=DEFAULT_DT, help=f"time increment [s] (default {DEFAULT_DT})")
    parser.add_argument("--json", metavar="PATH|-", help="write the metrics and time series as JSON ('-': stdout)")
    parser.add_argument(
        "--plots",
        metavar="DIR",
        help="write joint angle and velocity plots (PNG) into this folder (new or empty, or see --force)",
    )
    parser.add_argument(
        "--force", action="store_true", help="replace the --json file and the --plots run if they exist"
    )
    parser.add_argument(
        "--on-robot",
        action="store_true",
        help="also play the commanded angles on the simulated Baxter (RobotStation, one command per "
        "dt) and report commanded against measured angles: the platform test of thesis 5.3 "
        "(jobs/move_on_robot.py)",
    )


def run(args: argparse.Namespace) -> int:
    """``drake-baxter move``: prints a summary; returns 0 when the goal is reached, 1 otherwise.

    The --json file and the --plots folder are checked before anything is computed, and written
    atomically (the output rule of drake_baxter.outputs).
    """
    force = getattr(args, "force", False)
    json_path = (
        check_output_file(args.json, "--json", force=force, allow_stdout=True) if args.json is not None else None
    )
    if json_path is not None and args.plots is not None:
        check_outside_folder(json_path, "--json", args.plots, "--plots")
    plots = RunFolder(args.plots, "move", force=force, what="--plots") if args.plots is not None else None
    with plots or contextlib.nullcontext():
        return _run(args, json_path, plots)


def _run(args: argparse.Namespace, json_path, plots) -> int:
    arm = BaxterArm(args.arm)
    X_goal = parse_pose(args.goal_pose, arm=arm, frame=args.frame, units=args.units, what="--goal-pose")
    ik = None
    if args.start_q is not None:
        if args.fix_joint:
            raise ConfigurationError("--fix-joint applies to the IK of --start-pose, not to --start-q")
        q_start = parse_joint_values(args.start_q, deg=args.deg)
        arm.limits.check_within(q_start, tolerance=1e-9, what="--start-q")  # a real arm cannot start there
    else:
        X_start = parse_pose(args.start_pose, arm=arm, frame=args.frame, units=args.units, what="--start-pose")
        ik = solve_start_ik(arm, X_start, fixed=parse_fixed_joints(args.fix_joint, deg=args.deg, side=args.arm))
        if ik.position_residual_m > _REACH_TOL_M or ik.orientation_residual_rad > _REACH_TOL_RAD:
            raise CommandError(
                f"--start-pose is not reachable inside the joint limits with the fixed joints: best IK residual "
                f"{ik.position_residual_m:.3e} m, {ik.orientation_residual_rad:.3e} rad"
            )
        q_start = ik.q
    result = plan_linear_move(arm, q_start, X_goal, method=args.method, speed=args.speed, dt=args.dt)
    data = move_to_json(result, arm=arm, frame=args.frame, units=args.units)
    if ik is not None:
        data["start_ik"] = {
            "q": ik.q.tolist(),
            "q_deg": np.degrees(ik.q).tolist(),
            "position_residual_m": ik.position_residual_m,
            "orientation_residual_rad": ik.orientation_residual_rad,
            "notes": list(ik.notes),
        }
    out = sys.stderr if json_path == "-" else sys.stdout
    if ik is not None:
        print(
            f"start angles from IK [deg]: {np.array2string(np.degrees(ik.q), precision=3)} "
            f"(residual {ik.position_residual_m:.1e} m, {ik.orientation_residual_rad:.1e} rad)",
            file=out,
        )
        for note in ik.notes:
            print(f"  note: {note}", file=out)
    print(
        f"{result.method}: {result.status} after {result.steps} steps ({result.duration_s:.2f} s path, "
        f"{result.settle_steps} settle steps); error {result.position_error_m:.2e} m, "
        f"{result.orientation_error_rad:.2e} rad; past limits {result.limit_violation_s:.2f} s "
        f"(max {math.degrees(result.max_limit_excursion_rad):.3f} deg); locked {result.locked_joint_s:.2f} s; "
        f"max speed/limit {result.max_joint_speed_ratio:.2f}",
        file=out,
    )
    playback = None
    if getattr(args, "on_robot", False):
        playback = play_on_robot(args.arm, result.q, result.dt)
        data["on_robot"] = playback_to_json(playback)
        print(
            f"on the simulated robot: max |commanded - measured| per joint [deg] "
            f"{np.array2string(playback.max_difference_deg(), precision=3)}; settled "
            f"{np.linalg.norm(arm.fk(playback.final_q)[:3, 3] - X_goal[:3, 3]):.2e} m from the goal",
            file=out,
        )
    if json_path is not None:
        text = json.dumps(data, indent=1)
        if json_path == "-":
            print(text)
        else:
            write_text(json_path, text)
    if plots is not None:
        paths = write_move_plots(plots.path, result)
        if playback is not None:
            paths += write_playback_plots(plots.path, playback)
        for path in paths:
            print(f"wrote {path}", file=out)
    return 0 if result.status == "reached" else 1
