"""A person at the Omni, as numbers: reaches, tremor, and the stylus that commands a wanted motion.

The operator of a rate-controlled arm (thesis 5.4: the stylus displacement from the clutch zero is
the tool's velocity command) does not put the stylus where the tool should be; they hold it off
centre as long as the tool should move. A person reaching plans a minimum-jerk path (Flash and
Hogan 1985) from where the tool is to where it should be, watches the tool with a reaction delay,
and corrects what they see against where the tool should have been by then. So the wanted twist is
the path's own velocity plus a correction proportional to the seen error, and the stylus
displacement is that twist divided by the Omni's gains, kept inside the device's workspace.

Everything here is SI: positions [m], angles [rad], times [s]. Poses are 4x4 arrays ``X_WTool``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.haptics import rotation_vector
from drake_baxter.numerics.planner import rotation_exp
from drake_baxter.validation import nonnegative_finite, positive_finite

__all__ = [
    "OMNI_WORKSPACE_HALF_M",
    "OperatorParams",
    "Tremor",
    "interpolate_pose",
    "minimum_jerk",
    "reach_duration",
    "segment_clearance",
    "stylus_for_twist",
    "turn",
]

#: Half the Omni's usable workspace (160 x 120 x 70 mm, SensAble) along the device axes x, y, z [m].
OMNI_WORKSPACE_HALF_M = np.array([0.080, 0.060, 0.035])


@dataclass(frozen=True)
class OperatorParams:
    """How the simulated person moves (assumed values, each stated; none tuned to a task).

    Attributes:
        reaction_delay_s: visual reaction time, from seeing the tool to the hand responding [s]
            (simple visual reaction 0.15 to 0.25 s).
        mean_speed_m_s, mean_rate_rad_s: the average tool speed of a planned reach [m/s, rad/s];
            a teleoperating person moves slowly and carefully.
        min_reach_s: the shortest reach [s].
        pace_spread: each reach's duration is the planned one times exp(N(0, pace_spread^2)), seeded: a
            person is not equally quick every time (0.2: about 20 % from reach to reach).
        caution_m: a reach that passes closer than this to an obstacle (the tool's straight path to an
            object the task does not grasp) slows down, linearly to half speed at no clearance [m].
        correction_gain: the correction of the seen error [1/s]; with the delay d the loop keeps a
            phase margin of (pi/2 - gain d) rad, 1.1 rad at 2 /s and 0.2 s.
        tremor_m, tremor_rad: amplitude of the hand's physiological tremor at the stylus (8 to 12 Hz)
            [m, rad].
        stylus_limit_rad: the largest stylus rotation the wrist makes from the clutch zero [rad].
        workspace_margin_m: how far inside the workspace walls the hand stays [m].
    """

    reaction_delay_s: float = 0.2
    mean_speed_m_s: float = 0.06
    mean_rate_rad_s: float = 0.35
    min_reach_s: float = 1.0
    pace_spread: float = 0.2
    caution_m: float = 0.25
    correction_gain: float = 2.0
    tremor_m: float = 2e-4
    tremor_rad: float = 2e-3
    stylus_limit_rad: float = 0.6
    workspace_margin_m: float = 0.005

    def __post_init__(self):
        for name in ("reaction_delay_s", "tremor_m", "tremor_rad", "workspace_margin_m", "pace_spread"):
            nonnegative_finite(getattr(self, name), name)
        for name in (
            "mean_speed_m_s",
            "mean_rate_rad_s",
            "min_reach_s",
            "correction_gain",
            "stylus_limit_rad",
            "caution_m",
        ):
            positive_finite(getattr(self, name), name)
        if self.workspace_margin_m >= float(OMNI_WORKSPACE_HALF_M.min()):
            raise ConfigurationError(f"workspace_margin_m = {self.workspace_margin_m} leaves no workspace")


def minimum_jerk(s: float) -> tuple[float, float]:
    """The minimum-jerk profile at normalised time ``s`` (clipped to [0, 1]): (fraction of the way,
    its derivative with respect to s). Multiply the derivative by 1/T for a reach of T seconds."""
    s = min(max(float(s), 0.0), 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s), 30.0 * s * s * (1.0 - s) ** 2


def turn(R_start: np.ndarray, R_goal: np.ndarray) -> np.ndarray:
    """The rotation vector in world that carries R_start onto R_goal (R_goal = exp(turn) R_start) [rad]."""
    return rotation_vector(R_goal @ R_start.T)


def segment_clearance(p_start, p_goal, points) -> float:
    """The smallest distance from the segment p_start-p_goal to any of ``points`` [m] (inf for none)."""
    a, b = np.asarray(p_start, dtype=float), np.asarray(p_goal, dtype=float)
    ab, best = b - a, math.inf
    for p in points:
        s = 0.0 if not ab.any() else float(np.clip(np.dot(np.asarray(p) - a, ab) / np.dot(ab, ab), 0.0, 1.0))
        best = min(best, float(np.linalg.norm(a + s * ab - np.asarray(p))))
    return best


def reach_duration(
    X_start: np.ndarray, X_goal: np.ndarray, params: OperatorParams, clearance_m: float = math.inf
) -> float:
    """How long the person takes for a reach [s]: its distance at the mean speed or its turn at the
    mean rate, whichever is longer, at least ``min_reach_s``; and slower near obstacles: with the reach
    passing ``clearance_m`` from one, closer than ``caution_m``, up to twice as long at no clearance."""
    distance = float(np.linalg.norm(X_goal[:3, 3] - X_start[:3, 3]))
    angle = float(np.linalg.norm(turn(X_start[:3, :3], X_goal[:3, :3])))
    caution = 1.0 + max(0.0, 1.0 - clearance_m / params.caution_m)
    return caution * max(params.min_reach_s, distance / params.mean_speed_m_s, angle / params.mean_rate_rad_s)


def interpolate_pose(X_start: np.ndarray, X_goal: np.ndarray, fraction: float) -> np.ndarray:
    """The pose ``fraction`` of the way from X_start to X_goal: straight line, constant-axis turn."""
    X = np.eye(4)
    X[:3, 3] = X_start[:3, 3] + fraction * (X_goal[:3, 3] - X_start[:3, 3])
    X[:3, :3] = rotation_exp(fraction * turn(X_start[:3, :3], X_goal[:3, :3])) @ X_start[:3, :3]
    return X


def stylus_for_twist(
    v_W, w_W, R_WD: np.ndarray, linear_gain: float, angular_gain: float, params: OperatorParams
) -> tuple[np.ndarray, np.ndarray]:
    """The stylus displacement (p_DS_D [m], rotation vector theta_D [rad], both from the clutch
    zero) that commands the twist (v_W, w_W) through the Omni's gains, each clipped to what the hand
    can do: the position inside the workspace less the margin (each axis), the rotation to
    ``stylus_limit_rad`` (its norm). The device frame D is the robot base's ``R_WD`` (base = world)."""
    limit = OMNI_WORKSPACE_HALF_M - params.workspace_margin_m
    p = np.clip(R_WD.T @ np.asarray(v_W, dtype=float) / linear_gain, -limit, limit)
    theta = R_WD.T @ np.asarray(w_W, dtype=float) / angular_gain
    norm = float(np.linalg.norm(theta))
    if norm > params.stylus_limit_rad:
        theta *= params.stylus_limit_rad / norm
    return p, theta


class Tremor:
    """The hand's physiological tremor: per axis, the sum of three sinusoids at seeded frequencies in
    8 to 12 Hz with seeded phases, scaled so that each axis's RMS is ``amplitude / sqrt(2)`` (that of
    one sinusoid of that amplitude). ``(t) -> (position (3) [m], rotation vector (3) [rad])``."""

    def __init__(self, rng: np.random.Generator, params: OperatorParams):
        self._frequencies = rng.uniform(8.0, 12.0, size=(6, 3))
        self._phases = rng.uniform(0.0, 2.0 * math.pi, size=(6, 3))
        self._scale = np.repeat([params.tremor_m, params.tremor_rad], 3) / math.sqrt(3.0)

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        wave = self._scale * np.sin(2.0 * math.pi * self._frequencies * t + self._phases).sum(axis=1)
        return wave[:3], wave[3:]
