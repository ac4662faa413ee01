"""A joint trajectory goal as the Baxter SDK's joint trajectory action server takes it: checks, tolerances, spline.

Pure numerics (no ROS, no Drake context) behind :mod:`drake_baxter.ros.trajectory_action`. The rules
are those of RethinkRobotics/baxter_interface's ``joint_trajectory_action.py`` (release 1.2.0) and
its dynamic-reconfigure defaults (``cfg/PositionJointTrajectoryActionServer.cfg``), where noted ours:

- the goal names a subset of one arm's joints, each once; every point gives a finite position per
  named joint (and, if any, a velocity per joint), at times that never decrease; a point at the
  same time as the one before replaces it (the SDK's spline never samples a zero-length segment:
  it jumps there; joint_trajectory_file_playback.py sends such a pair when the arm is already at the
  recording's start); positions inside the joint limits (ours: Baxter clips them); at most
  MAX_POINTS points over at most MAX_DURATION_S (ours);
- a trajectory whose first point is later than 0 (a single point, always) starts from the arm's
  current angles at t = 0 (the SDK does so for a single point);
- tolerances per joint: on the way, ``PATH_TOLERANCE_RAD`` unless the goal's ``path_tolerance``
  names the joint with a nonzero position; at the end, none (``GOAL_TOLERANCE_RAD`` -1) unless
  named; a negative value checks nothing; ``goal_time`` is the goal's ``goal_time_tolerance`` when
  nonzero, else 0.1 s; a joint still moving faster than ``STOPPED_VELOCITY`` at the end fails;
- the path: a cubic spline through the points in time (natural ends; with velocities, the cubic
  Hermite through positions and velocities, the last velocity forced to 0 as the SDK does). The
  SDK's Bezier spline is parametrised per segment (each segment 0..1 whatever its duration); ours
  is C2 in time (ours).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.interpolate import CubicHermiteSpline, CubicSpline

from drake_baxter.errors import DrakeBaxterError

__all__ = [
    "GOAL_TIME_S",
    "GOAL_TOLERANCE_RAD",
    "PATH_TOLERANCE_RAD",
    "STOPPED_VELOCITY",
    "JointTrajectoryGoal",
    "TrajectoryGoalError",
    "Tolerances",
    "check_goal",
    "tolerances",
]

#: The SDK server's defaults (cfg/PositionJointTrajectoryActionServer.cfg): the largest error on the way
#: [rad], at the end [rad] (-1: unchecked), the time allowed past the end [s], the fastest joint at the
#: end [rad/s].
PATH_TOLERANCE_RAD, GOAL_TOLERANCE_RAD, GOAL_TIME_S, STOPPED_VELOCITY = 0.2, -1.0, 0.1, 0.25
#: The longest goal_time_tolerance taken (the SDK's dynamic-reconfigure range for goal_time) [s]; the most
#: points and the longest trajectory taken (ours: an hour's recording at 100 Hz is 360000 points) [-, s].
MAX_GOAL_TIME_S, MAX_POINTS, MAX_DURATION_S = 120.0, 400_000, 3600.0
#: FollowJointTrajectoryResult's error codes.
INVALID_GOAL, INVALID_JOINTS = -1, -2


class TrajectoryGoalError(DrakeBaxterError, ValueError):
    """A goal the server refuses: ``code`` is the FollowJointTrajectoryResult error code."""

    def __init__(self, code: int, message: str):
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class JointTrajectoryGoal:
    """A checked goal: the arm's joint indices it drives, and its spline of time from start [s]."""

    indices: tuple[int, ...]
    times: np.ndarray
    positions: np.ndarray  # (points, joints) [rad]
    velocities: np.ndarray | None  # (points, joints) [rad/s], or None

    @property
    def duration_s(self) -> float:
        return float(self.times[-1])

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(q [rad], v [rad/s]) of the named joints at ``t`` s from start, held at the ends."""
        t = float(np.clip(t, self.times[0], self.times[-1]))
        spline = self._spline()
        return spline(t), (spline(t, 1) if t < self.times[-1] else np.zeros(len(self.indices)))

    def _spline(self):
        cached = self.__dict__.get("_cached")
        if cached is None:
            if self.velocities is not None:
                cached = CubicHermiteSpline(self.times, self.positions, self.velocities, axis=0)
            else:
                cached = CubicSpline(self.times, self.positions, axis=0, bc_type="natural")
            object.__setattr__(self, "_cached", cached)
        return cached


def check_goal(names, points, arm_names, lower, upper, current) -> JointTrajectoryGoal:
    """The goal of ``names`` and ``points`` [(positions, velocities, time_from_start [s])] for the arm
    whose joints are ``arm_names`` (limits ``lower``, ``upper``; its angles now ``current``, all in
    arm order); TrajectoryGoalError naming what is wrong otherwise."""
    names, arm_names = list(names), list(arm_names)
    if not names or len(set(names)) != len(names) or any(name not in arm_names for name in names):
        raise TrajectoryGoalError(INVALID_JOINTS, f"joint_names must be distinct joints of {arm_names}, got {names}")
    if not points or len(points) > MAX_POINTS:
        raise TrajectoryGoalError(INVALID_GOAL, f"the trajectory must have 1 to {MAX_POINTS} points, got {len(points)}")
    indices = tuple(arm_names.index(name) for name in names)
    with_velocities = all(len(velocities) for _, velocities, _ in points)
    rows, rates, times = [], [], []
    for number, (positions, velocities, time_s) in enumerate(points):
        if len(positions) != len(names) or (with_velocities and len(velocities) != len(names)):
            raise TrajectoryGoalError(
                INVALID_GOAL,
                f"point {number} has {len(positions)} positions and "
                f"{len(velocities)} velocities for {len(names)} joints",
            )
        values = [*positions, *(velocities if with_velocities else ()), time_s]
        if not all(math.isfinite(value) for value in values):
            raise TrajectoryGoalError(INVALID_GOAL, f"point {number} is not finite: {values}")
        for name, index, value in zip(names, indices, positions):
            if not lower[index] <= value <= upper[index]:
                raise TrajectoryGoalError(
                    INVALID_GOAL,
                    f"point {number}: {name} = {value:.4f} rad is past the "
                    f"joint limits [{lower[index]:.4f}, {upper[index]:.4f}]",
                )
        rows.append(list(positions))
        rates.append(list(velocities) if with_velocities else [])
        times.append(float(time_s))
    if times[0] < 0.0 or any(b < a for a, b in zip(times, times[1:])):
        raise TrajectoryGoalError(INVALID_GOAL, f"time_from_start must not decrease, from 0, got {times}")
    if times[-1] > MAX_DURATION_S:
        raise TrajectoryGoalError(INVALID_GOAL, f"the trajectory lasts {times[-1]:g} s, more than {MAX_DURATION_S:g} s")
    for number in range(len(times) - 1, 0, -1):  # the later of two points at one time stands
        if times[number] == times[number - 1]:
            del rows[number - 1], rates[number - 1], times[number - 1]
    if times[0] > 0.0:  # start from where the arm is
        rows.insert(0, [float(current[index]) for index in indices])
        rates.insert(0, list(rates[0]) if with_velocities else [])
        times.insert(0, 0.0)
    velocities = None
    if with_velocities:
        velocities = np.array(rates, dtype=float)
        velocities[-1] = 0.0  # the SDK stops at the end
    return JointTrajectoryGoal(indices, np.array(times), np.array(rows, dtype=float), velocities)


@dataclass(frozen=True)
class Tolerances:
    """Per named joint: the largest error on the way and at the end [rad] (negative: unchecked); the
    time allowed past the end [s]; the fastest joint allowed at the end [rad/s] (negative: unchecked)."""

    path: np.ndarray
    goal: np.ndarray
    goal_time_s: float
    stopped_velocity: float = STOPPED_VELOCITY


def tolerances(names, path_tolerance, goal_tolerance, goal_time_s: float) -> Tolerances:
    """The Tolerances of a goal naming ``names``, from its [(name, position)] path and goal tolerances
    and its goal_time_tolerance [s], with the SDK server's defaults for what they leave at 0;
    TrajectoryGoalError for a tolerance of a joint the goal does not name, or a non-finite value."""
    names = list(names)

    def per_joint(given, default, what):
        values = np.full(len(names), default)
        for name, position in given:
            if name not in names:
                raise TrajectoryGoalError(INVALID_JOINTS, f"{what} names {name!r}, not a joint of the goal {names}")
            if not math.isfinite(position):
                raise TrajectoryGoalError(INVALID_GOAL, f"{what} of {name} is not finite: {position!r}")
            if position != 0.0:
                values[names.index(name)] = position
        return values

    if not 0.0 <= goal_time_s <= MAX_GOAL_TIME_S:  # NaN fails too
        raise TrajectoryGoalError(
            INVALID_GOAL, f"goal_time_tolerance must be in [0, {MAX_GOAL_TIME_S:g}] s, got {goal_time_s!r}"
        )
    return Tolerances(
        path=per_joint(path_tolerance, PATH_TOLERANCE_RAD, "path_tolerance"),
        goal=per_joint(goal_tolerance, GOAL_TOLERANCE_RAD, "goal_tolerance"),
        goal_time_s=goal_time_s if goal_time_s > 0.0 else GOAL_TIME_S,
    )
