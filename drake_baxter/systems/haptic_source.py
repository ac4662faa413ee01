"""The Phantom Omni as a sampled Drake system: clutch, velocity command, gripper, force.

Thesis 5.4: the first stylus button is a clutch. On its press the current stylus pose
becomes the zero; while it is held, the difference between the current pose and the
zero (position and orientation) is the end-effector velocity command; on release the
command is zero. The second button toggles the gripper, one click per close or open.

The maths (all in plain functions below, the LeafSystem only owns ports, state, rate):

- Displacement from the zero pose Z to the current stylus pose S, both in the device
  frame D: ``dp_D = p_DS_D - p_DZ_D`` [m] and ``theta_D = log(R_DS R_DZ^T)`` [rad], the
  axis-angle vector of the rotation that carries Z onto S, expressed in D. (Equivalently
  ``R_DZ log(R_DZ^T R_DS)``: the same rotation seen in Z's axes, re-expressed in D.)
  The angle is in [0, pi]: past a half turn from the zero the command reverses, so a
  rotation of more than 180 degrees needs a re-clutch (it is saturated long before).
- Optional radial deadband on each part (``deadband_m``, ``deadband_rad``), then the
  gains: ``v = linear_gain dp`` [m/s], ``w = angular_gain theta`` [rad/s]; each part is
  saturated by its norm (``max_linear_speed``, ``max_angular_speed``), keeping direction.
- ``control_frame="base"``: the twist is re-expressed in the robot base frame B,
  ``[R_BD v, R_BD w]``. ``control_frame="end_effector"``: the D components are used as-is
  as components in the end-effector frame E (stylus right/up/towards-operator drive the
  end effector along its own x/y/z); the downstream IK then uses the end-effector-frame
  Jacobian (thesis eq. 3.39), and R_BD is not applied.
- Force feedback: ``F_D = R_BD^T F_B`` saturated by norm to the Omni's peak force, then a
  thermal-style continuous limit: ``m`` is an exponential moving average of ``|F_out|^2``
  with time constant ``force_time_constant`` [s] (per tick ``m <- m + alpha (|F_out|^2 - m)``,
  ``alpha = 1 - exp(-dt / tau)``). The output is scaled down, when needed, so that ``m``
  never exceeds ``continuous_force_N^2``: a short push gets up to the peak, a long push
  settles at the continuous force. A constant force ``F`` below the peak from rest is
  rendered whole until ``t* = -tau ln(1 - F_c^2 / F^2)``, then at ``F_c``.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.math import RotationMatrix
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_baxter.errors import ConfigurationError
from drake_baxter.stylus import Stylus, StylusSample

__all__ = [
    "CONTROL_FRAMES",
    "HapticSource",
    "clutch_displacement",
    "displacement_to_twist",
    "render_force",
    "rotation_vector",
    "saturate_norm",
    "validated_rotation",
]

CONTROL_FRAMES = ("base", "end_effector")

#: Omni force limits (SensAble specification) [N].
OMNI_PEAK_FORCE_N = 3.3
OMNI_CONTINUOUS_FORCE_N = 0.88

# Largest |R R^T - I| entry accepted from a device (float32 drivers round) [-].
_ROTATION_TOLERANCE = 1e-4

# Discrete state groups.
_ZERO_POSE, _BUTTONS, _GRIPPER, _TWIST, _STAMP, _REJECTED, _FORCE, _FORCE_MEAN_SQ = range(8)


def validated_rotation(R, tolerance: float = _ROTATION_TOLERANCE) -> np.ndarray | None:
    """Returns the nearest rotation to ``R`` if R is finite, 3x3, orthonormal within
    ``tolerance`` and has det +1; else None."""
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        return None
    if np.max(np.abs(R @ R.T - np.eye(3))) > tolerance or np.linalg.det(R) <= 0.0:
        return None
    return RotationMatrix.ProjectToRotationMatrix(R).matrix()


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """Axis-angle vector ``angle * axis`` of a rotation matrix, angle in [0, pi] [rad]."""
    angle_axis = RotationMatrix(R).ToAngleAxis()
    return angle_axis.angle() * angle_axis.axis()


def saturate_norm(v: np.ndarray, limit: float) -> np.ndarray:
    """``v`` scaled down to norm ``limit`` if it is longer; direction kept."""
    norm = float(np.linalg.norm(v))
    return v * (limit / norm) if norm > limit else v


def _deadband(v: np.ndarray, width: float) -> np.ndarray:
    # Radial deadband that shrinks the vector by `width`: continuous at the edge.
    norm = float(np.linalg.norm(v))
    return v * (1.0 - width / norm) if norm > width else np.zeros_like(v)


def clutch_displacement(p_DZ_D, R_DZ, p_DS_D, R_DS) -> tuple[np.ndarray, np.ndarray]:
    """Displacement of the stylus pose S from the clutch zero Z, both in D.

    Returns:
        ``(dp_D, theta_D)``: position difference [m] and the axis-angle vector of
        ``R_DS R_DZ^T`` [rad], both expressed in D.
    """
    dp_D = np.asarray(p_DS_D, dtype=float) - np.asarray(p_DZ_D, dtype=float)
    theta_D = rotation_vector(np.asarray(R_DS) @ np.asarray(R_DZ).T)
    return dp_D, theta_D


def displacement_to_twist(dp_D, theta_D, *, linear_gain: float, angular_gain: float,
                          max_linear_speed: float, max_angular_speed: float,
                          deadband_m: float = 0.0, deadband_rad: float = 0.0,
                          R_out_D=None) -> np.ndarray:
    """Velocity command ``[v, w]`` (6,) [m/s, rad/s] from a stylus displacement.

    Each part gets its deadband, its gain [1/s] and its norm saturation; then both are
    re-expressed by ``R_out_D`` (e.g. R_BD for the base frame; None keeps D's components).
    """
    v = saturate_norm(linear_gain * _deadband(np.asarray(dp_D, dtype=float), deadband_m),
                      max_linear_speed)
    w = saturate_norm(angular_gain * _deadband(np.asarray(theta_D, dtype=float), deadband_rad),
                      max_angular_speed)
    if R_out_D is not None:
        v, w = R_out_D @ v, R_out_D @ w
    return np.concatenate([v, w])


def render_force(force_B, R_BD, mean_sq: float, *, alpha: float, max_force: float,
                 continuous_force: float) -> tuple[np.ndarray, float]:
    """One device tick of force rendering.

    Args:
        force_B: requested force expressed in the robot base frame B (3,) [N]; a
            non-finite request renders as zero.
        R_BD: device-to-base rotation.
        mean_sq: moving average of the rendered |F|^2 before this tick [N^2].
        alpha: averaging weight of this tick, ``1 - exp(-dt / tau)`` [-].
        max_force: peak force [N]; continuous_force: continuous limit [N].

    Returns:
        ``(F_D, mean_sq_next)``: the force rendered on the stylus, in D [N], and the
        updated average [N^2]. If ``mean_sq <= continuous_force^2`` then so is
        ``mean_sq_next``.
    """
    force_B = np.asarray(force_B, dtype=float)
    if force_B.shape != (3,) or not np.all(np.isfinite(force_B)):
        force_D = np.zeros(3)
    else:
        force_D = saturate_norm(np.asarray(R_BD).T @ force_B, max_force)
    # Largest |F| this tick that keeps the average at or below the continuous limit.
    allowed_sq = mean_sq + (continuous_force**2 - mean_sq) / alpha
    force_D = saturate_norm(force_D, math.sqrt(max(allowed_sq, 0.0)))
    mean_sq_next = mean_sq + alpha * (float(force_D @ force_D) - mean_sq)
    return force_D, mean_sq_next


def _positive(value, name: str) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ConfigurationError(f"{name} must be finite and > 0, got {value}")
    return value


def _non_negative(value, name: str) -> float:
    value = float(value)
    if not (math.isfinite(value) and value >= 0.0):
        raise ConfigurationError(f"{name} must be finite and >= 0, got {value}")
    return value


class HapticSource(LeafSystem):
    """The Phantom Omni: samples a :class:`~drake_baxter.stylus.Stylus` at the device rate
    and turns the clutch displacement into an end-effector twist command (thesis 5.4).

    .. pydrake_system::

        name: HapticSource
        input_ports:
        - force_W (optional)
        output_ports:
        - twist_command
        - clutch
        - gripper
        - command_stamp
        - rejected_samples
        - rendered_force

    Input port:
        force_W (3): force to render, expressed in the robot base frame [N]. Optional:
        when it is not connected (``HasValue`` false) no force is rendered. A non-finite
        value renders as zero.

    Output ports (all from the discrete state: no direct feedthrough):
        twist_command (6): ``[v_x, v_y, v_z, w_x, w_y, w_z]`` [m/s, rad/s], linear first,
            in the base frame (or the end-effector frame, see ``control_frame``).
        clutch (1): 1 while the clutch button is held, else 0.
        gripper (1): 0 open, 1 closed; toggled on each press of button 2.
        command_stamp (1): time of the latest valid sample [s] (0 before the first).
        rejected_samples (1): number of rejected samples so far.
        rendered_force (3): force the operator feels, in the device frame D [N].

    Every ``1 / rate_hz`` seconds the stylus is sampled. A sample with any non-finite
    entry, or whose R_DS is not a rotation, is rejected: the twist becomes zero (the arm
    holds), ``rejected_samples`` increments, and neither ``command_stamp`` nor the
    remembered buttons change (so downstream staleness timeouts see the command age and
    button edges are judged against the last valid sample). The clutch zero survives a
    rejected sample. A clutch press sets the zero to that sample, so the command at the
    press tick is zero.

    Args:
        stylus: the device or script.
        rate_hz: device sampling rate [Hz] (the Omni servo loop runs at about 1 kHz).
        linear_gain: stylus displacement [m] to end-effector speed [m/s], [1/s]. Default
            5 /s: 5 cm of stylus travel reaches the 0.25 m/s cap.
        angular_gain: stylus rotation [rad] to angular speed [rad/s], [1/s]. Default 2 /s:
            0.5 rad (29 deg) of wrist rotation reaches the 1 rad/s cap.
        max_linear_speed: norm cap of the linear part [m/s]; default 0.25.
        max_angular_speed: norm cap of the angular part [rad/s]; default 1.0.
        deadband_m, deadband_rad: radial deadbands on the displacement [m], [rad].
        R_BD: device-to-robot-base rotation (3x3 array or RotationMatrix).
        control_frame: "base" or "end_effector".
        max_force_N: peak force of the device [N] (Omni: 3.3).
        continuous_force_N: continuous force limit [N] (Omni: 0.88).
        force_time_constant: time constant of the continuous-limit average [s].

    Raises:
        ConfigurationError: a parameter is not finite, out of range, or of the wrong shape.
    """

    def __init__(self, stylus: Stylus, *, rate_hz: float = 1000.0, linear_gain: float = 5.0,
                 angular_gain: float = 2.0, max_linear_speed: float = 0.25,
                 max_angular_speed: float = 1.0, deadband_m: float = 0.0,
                 deadband_rad: float = 0.0, R_BD=None, control_frame: str = "base",
                 max_force_N: float = OMNI_PEAK_FORCE_N,
                 continuous_force_N: float = OMNI_CONTINUOUS_FORCE_N,
                 force_time_constant: float = 1.0):
        super().__init__()
        if not isinstance(stylus, Stylus):
            raise ConfigurationError(
                f"stylus must have a sample(t) -> StylusSample method, got {type(stylus).__name__}")
        self._stylus = stylus
        self._period = 1.0 / _positive(rate_hz, "rate_hz")
        self._linear_gain = _positive(linear_gain, "linear_gain")
        self._angular_gain = _positive(angular_gain, "angular_gain")
        self._max_linear_speed = _positive(max_linear_speed, "max_linear_speed")
        self._max_angular_speed = _positive(max_angular_speed, "max_angular_speed")
        self._deadband_m = _non_negative(deadband_m, "deadband_m")
        self._deadband_rad = _non_negative(deadband_rad, "deadband_rad")
        if control_frame not in CONTROL_FRAMES:
            raise ConfigurationError(
                f"control_frame must be one of {CONTROL_FRAMES}, got {control_frame!r}")
        self._control_frame = control_frame
        if R_BD is None:
            R_BD = np.eye(3)
        elif isinstance(R_BD, RotationMatrix):
            R_BD = R_BD.matrix()
        R_BD_checked = validated_rotation(R_BD, tolerance=1e-6)
        if R_BD_checked is None:
            raise ConfigurationError(
                "R_BD must be a finite 3x3 rotation matrix (orthonormal, det +1), "
                f"got {np.asarray(R_BD).tolist()}")
        self._R_BD = R_BD_checked
        self._max_force = _positive(max_force_N, "max_force_N")
        self._continuous_force = _positive(continuous_force_N, "continuous_force_N")
        if self._continuous_force > self._max_force:
            raise ConfigurationError(
                f"continuous_force_N = {continuous_force_N} must not exceed "
                f"max_force_N = {max_force_N}")
        tau = _positive(force_time_constant, "force_time_constant")
        self._force_alpha = 1.0 - math.exp(-self._period / tau)

        self._force_port = self.DeclareVectorInputPort("force_W", 3)

        zero_pose = np.concatenate([np.zeros(3), np.eye(3).ravel()])
        initial = [zero_pose, np.zeros(2), np.zeros(1), np.zeros(6), np.zeros(1),
                   np.zeros(1), np.zeros(3), np.zeros(1)]
        # Declared in the order of the _ZERO_POSE.. _FORCE_MEAN_SQ group numbers.
        self._state_indices = [self.DeclareDiscreteState(value) for value in initial]

        self.DeclarePeriodicDiscreteUpdateEvent(
            period_sec=self._period, offset_sec=0.0, update=self._update)

        def state_output(name, group, size, select=slice(None)):
            def calc(context, output):
                output.SetFromVector(context.get_discrete_state(group).get_value()[select])
            return self.DeclareVectorOutputPort(
                name, BasicVector(size), calc,
                prerequisites_of_calc={self.discrete_state_ticket(self._state_indices[group])})

        self._twist_port = state_output("twist_command", _TWIST, 6)
        self._clutch_port = state_output("clutch", _BUTTONS, 1, slice(0, 1))
        self._gripper_port = state_output("gripper", _GRIPPER, 1)
        self._stamp_port = state_output("command_stamp", _STAMP, 1)
        self._rejected_port = state_output("rejected_samples", _REJECTED, 1)
        self._rendered_force_port = state_output("rendered_force", _FORCE, 3)

    @property
    def period(self) -> float:
        """Sampling period [s]."""
        return self._period

    @property
    def R_BD(self) -> np.ndarray:
        """Device-to-base rotation (a copy)."""
        return self._R_BD.copy()

    def _update(self, context, discrete_state):
        def state(group):
            return context.get_discrete_state(group).get_value()

        def write(group, value):
            discrete_state.get_mutable_vector(group).SetFromVector(np.asarray(value, float))

        # Force rendering runs every tick, whatever the stylus reports.
        force_B = (self._force_port.Eval(context) if self._force_port.HasValue(context)
                   else np.zeros(3))
        force_D, mean_sq = render_force(
            force_B, self._R_BD, float(state(_FORCE_MEAN_SQ)[0]), alpha=self._force_alpha,
            max_force=self._max_force, continuous_force=self._continuous_force)
        write(_FORCE, force_D)
        write(_FORCE_MEAN_SQ, [mean_sq])

        sample = self._stylus.sample(context.get_time())
        R_DS = validated_rotation(sample.R_DS) if isinstance(sample, StylusSample) else None
        if R_DS is None or not np.all(np.isfinite(sample.p_DS_D)):
            write(_TWIST, np.zeros(6))
            write(_REJECTED, state(_REJECTED) + 1.0)
            return

        clutch_was, button2_was = state(_BUTTONS) > 0.5
        if sample.button2 and not button2_was:
            write(_GRIPPER, 1.0 - state(_GRIPPER))
        if sample.button1 and not clutch_was:
            write(_ZERO_POSE, np.concatenate([sample.p_DS_D, R_DS.ravel()]))
            twist = np.zeros(6)
        elif sample.button1:
            zero = state(_ZERO_POSE)
            dp_D, theta_D = clutch_displacement(zero[:3], zero[3:].reshape(3, 3),
                                                sample.p_DS_D, R_DS)
            twist = displacement_to_twist(
                dp_D, theta_D, linear_gain=self._linear_gain, angular_gain=self._angular_gain,
                max_linear_speed=self._max_linear_speed,
                max_angular_speed=self._max_angular_speed, deadband_m=self._deadband_m,
                deadband_rad=self._deadband_rad,
                R_out_D=self._R_BD if self._control_frame == "base" else None)
        else:
            twist = np.zeros(6)
        write(_TWIST, twist)
        write(_BUTTONS, [float(sample.button1), float(sample.button2)])
        write(_STAMP, [context.get_time()])
