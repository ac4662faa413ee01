"""The Phantom Omni's maths, in plain functions: clutch, velocity command, gripper, force.

Thesis 5.4: the first stylus button is a clutch. On its press the current stylus pose
becomes the zero; while it is held, the difference between the current pose and the
zero (position and orientation) is the end-effector velocity command; on release the
command is zero. The second button toggles the gripper, one click per close or open.

The maths (the LeafSystems that sample a stylus, systems/haptic_source.py, own only ports, state and rates):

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
  with time constant ``force_time_constant`` [s] (per device tick
  ``m <- m + alpha (|F_out|^2 - m)``, ``alpha = 1 - exp(-dt / tau)``). The output is scaled
  down, when needed, so that ``m`` never exceeds ``continuous_force_N^2``: a short push
  gets up to the peak, a long push settles at the continuous force. A constant force
  ``F`` below the peak from rest is rendered whole until ``t* = -tau ln(1 - F_c^2 / F^2)``,
  then at ``F_c``.

The command stream is a recursion over device ticks, :func:`process_samples`: vectorised
over any number of consecutive samples, with the carried state (:class:`HapticState`:
clutch zero, last valid buttons, gripper, stamp, rejected count) explicit. It is the one
implementation behind every execution path of systems/haptic_source.py: one sample per periodic
update for a live stylus, or blocks of thousands of samples for a stylus whose readings are known
in advance (``sample_many``), so that no Python runs per device tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from pydrake.math import RotationMatrix

from drake_baxter.errors import ConfigurationError
from drake_baxter.validation import nonnegative_finite, positive_finite

__all__ = [
    "COMMAND_COLUMNS",
    "CONTROL_FRAMES",
    "HapticParams",
    "HapticState",
    "OMNI_CONTINUOUS_FORCE_N",
    "OMNI_PEAK_FORCE_N",
    "MAX_STYLUS_READING_M",
    "process_sample",
    "clutch_displacement",
    "displacement_to_twist",
    "process_samples",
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
#: A stylus reading further than this from the device origin [m] is a fault, rejected and counted
#: like a NaN: the Omni's workspace is 160 x 120 x 70 mm, and bounded readings keep every
#: difference and gain product of the twist finite.
MAX_STYLUS_READING_M = 1.0

#: Columns of the per-tick command rows of :func:`process_samples`, by output port name.
COMMAND_COLUMNS = {
    "twist_command": slice(0, 6),
    "clutch": slice(6, 7),
    "gripper": slice(7, 8),
    "command_stamp": slice(8, 9),
    "rejected_samples": slice(9, 10),
}
NUM_COMMAND_COLUMNS = 10

IDENTITY_ROTATION = np.eye(3)
# Stands in for a rejected sample in the arithmetic: [p_DS_D, R_DS row-major].
_HARMLESS_SAMPLE = np.concatenate([np.zeros(3), IDENTITY_ROTATION.ravel()])


class HapticState(NamedTuple):
    """What :func:`process_samples` carries from one device tick to the next.

    Attributes:
        p_DZ_D: clutch zero position in D (3,) [m].
        R_DZ: clutch zero orientation in D (3, 3).
        button1, button2: the buttons of the last valid sample.
        gripper: True when closed.
        stamp: time of the last valid sample [s] (0 before the first).
        rejected: number of rejected samples so far.
    """

    p_DZ_D: np.ndarray
    R_DZ: np.ndarray
    button1: bool
    button2: bool
    gripper: bool
    stamp: float
    rejected: int

    @classmethod
    def initial(cls) -> HapticState:
        """The state before the first tick: zero at the origin, buttons released, open."""
        return cls(np.zeros(3), np.eye(3), False, False, False, 0.0, 0)


@dataclass(frozen=True)
class HapticParams:
    """Parameters of the command stream (validated by :class:`HapticSource`).

    Attributes:
        linear_gain, angular_gain: [1/s]. max_linear_speed [m/s], max_angular_speed
        [rad/s]: norm caps. deadband_m [m], deadband_rad [rad]: radial deadbands.
        R_out_D: rotation applied to both twist parts (R_BD for the base frame), or None
        to keep D's components. rotation_tolerance: largest |R R^T - I| entry of a valid
        sample's R_DS [-].
    """

    linear_gain: float = 5.0
    angular_gain: float = 2.0
    max_linear_speed: float = 0.25
    max_angular_speed: float = 1.0
    deadband_m: float = 0.0
    deadband_rad: float = 0.0
    R_out_D: np.ndarray | None = None
    rotation_tolerance: float = _ROTATION_TOLERANCE

    def __post_init__(self):
        # A gain, cap or deadband that is not finite can never give a finite twist: refused here.
        for name in ("linear_gain", "angular_gain", "max_linear_speed", "max_angular_speed", "rotation_tolerance"):
            positive_finite(getattr(self, name), f"HapticParams.{name}")
        for name in ("deadband_m", "deadband_rad"):
            nonnegative_finite(getattr(self, name), f"HapticParams.{name}")
        if self.R_out_D is not None:
            R = np.asarray(self.R_out_D)
            if R.shape != (3, 3) or np.iscomplexobj(R) or not np.all(np.isfinite(R)):
                raise ConfigurationError(
                    f"HapticParams.R_out_D must be a finite real 3x3 rotation or None, got shape {R.shape}"
                )
        # Per-part columns [linear, angular] for the row-wise twist maths (not fields).
        object.__setattr__(self, "_gains", np.array([[self.linear_gain], [self.angular_gain]]))
        object.__setattr__(self, "_limits", np.array([[self.max_linear_speed], [self.max_angular_speed]]))
        object.__setattr__(self, "_deadbands", np.array([[self.deadband_m], [self.deadband_rad]]))


# Row-wise helpers. Every row's result must be the same bits whatever the number of rows
# (the per-tick and the precomputed paths agree exactly), so they use elementwise
# operations, reductions over a last axis of length 3, and batched matmuls whose every
# row is one BLAS call of the same shape.

_TINY = 1e-300


def _norms(V: np.ndarray) -> np.ndarray:
    with np.errstate(over="ignore"):
        norms = np.sqrt(np.add.reduce(V * V, axis=-1, keepdims=True))
    overflowed = np.isinf(norms) & np.all(np.isfinite(V), axis=-1, keepdims=True)
    if overflowed.any():
        # Finite parts whose squares overflow: scale by the largest entry first (only those rows,
        # so every other row keeps its bits).
        scale = np.max(np.abs(V), axis=-1, keepdims=True)
        scaled = np.sqrt(np.add.reduce((V / np.where(overflowed, scale, 1.0)) ** 2, axis=-1, keepdims=True))
        norms = np.where(overflowed, scale * scaled, norms)
    return norms


def _mul_transpose(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Row-wise ``A B^T`` of (n, 3, 3) stacks."""
    return A @ B.transpose(0, 2, 1)


def _is_rotation(R: np.ndarray, tolerance: float) -> np.ndarray:
    """Which of the finite (n, 3, 3) matrices are orthonormal within tolerance with det > 0."""
    with np.errstate(over="ignore", invalid="ignore"):  # huge entries overflow: not a rotation, quietly
        error = np.maximum.reduce(np.abs(_mul_transpose(R, R) - IDENTITY_ROTATION).reshape(len(R), 9), axis=1)
        return (error <= tolerance) & (np.linalg.det(R) > 0.0)


def _shepperd_map() -> np.ndarray:
    """(10, 16): ``[1, R (row-major)]`` to ``4 q q^T`` (q = [w, x, y, z]) of a rotation R."""
    M = np.zeros((10, 4, 4))

    def entry(i, j):
        return 1 + 3 * i + j

    diagonal_signs = [(1, 1, 1), (1, -1, -1), (-1, 1, -1), (-1, -1, 1)]
    for c, signs in enumerate(diagonal_signs):
        M[0, c, c] = 1.0
        for i, sign in enumerate(signs):
            M[entry(i, i), c, c] = sign
    # 4 w x = R21 - R12, 4 w y = R02 - R20, 4 w z = R10 - R01.
    for c, (plus, minus) in enumerate([((2, 1), (1, 2)), ((0, 2), (2, 0)), ((1, 0), (0, 1))], 1):
        for a, b in ((0, c), (c, 0)):
            M[entry(*plus), a, b], M[entry(*minus), a, b] = 1.0, -1.0
    # 4 x y = R01 + R10, 4 x z = R02 + R20, 4 y z = R12 + R21.
    for (a, b), (i, j) in [((1, 2), (0, 1)), ((1, 3), (0, 2)), ((2, 3), (1, 2))]:
        for u, v in ((a, b), (b, a)):
            M[entry(i, j), u, v] = M[entry(j, i), u, v] = 1.0
    return M.reshape(10, 16)


_SHEPPERD = _shepperd_map()


def _rotation_vectors(R: np.ndarray) -> np.ndarray:
    """Axis-angle vectors (n, 3) of rotations (n, 3, 3), angles in [0, pi] [rad].

    Shepperd's quaternion extraction (the row of ``4 q q^T`` of the largest of |w|, |x|,
    |y|, |z|: accurate at every angle including pi), then ``angle = 2 atan2(|xyz|, w)``
    with w >= 0. Both steps are scale-free, so a matrix orthonormal only to the rotation
    tolerance needs no projection.
    """
    n = len(R)
    augmented = np.ones((n, 1, 10))
    augmented[:, 0, 1:] = R.reshape(n, 9)
    products = (augmented @ _SHEPPERD).reshape(n, 4, 4)
    largest = np.argmax(products.reshape(n, 16)[:, ::5], axis=1)
    q = products[np.arange(n), largest]
    q = q * np.copysign(1.0, q[:, :1])
    xyz = q[:, 1:]
    xyz_norm = _norms(xyz)
    # At xyz = 0 the angle is 0 and so is the vector.
    return xyz * (2.0 * np.arctan2(xyz_norm, q[:, :1]) / np.maximum(xyz_norm, _TINY))


def _twists(dp_D: np.ndarray, theta_D: np.ndarray, params: HapticParams) -> np.ndarray:
    # Rows [linear; angular] (n, 2, 3): deadband, gain, norm cap per part, then R_out_D.
    V = np.concatenate([dp_D, theta_D], axis=1).reshape(-1, 2, 3)
    if params.deadband_m > 0.0 or params.deadband_rad > 0.0:
        # Radial deadband that shrinks each part by its width: continuous at the edge.
        norm = _norms(V)
        outside = norm > params._deadbands
        V = V * np.where(outside, 1.0 - params._deadbands / np.where(outside, norm, 1.0), 0.0)
    with np.errstate(over="ignore", invalid="ignore"):
        gained = V * params._gains
        # limit / max(norm, limit) is exactly 1.0 when a part is short enough.
        saturated = gained * (params._limits / np.maximum(_norms(gained), params._limits))
    lost = ~np.isfinite(saturated)
    if lost.any():
        # A gain times a displacement that overflows: saturate first, V min(gain, limit / |V|),
        # which is the same command without the overflowing product.
        norms = np.maximum(_norms(V), _TINY)
        safe = V * np.minimum(params._gains, params._limits / norms)
        saturated = np.where(lost, safe, saturated)
    V = saturated
    if params.R_out_D is not None:
        V = V @ params.R_out_D.T
    return V.reshape(-1, 6)


def validated_rotation(R, tolerance: float = _ROTATION_TOLERANCE) -> np.ndarray | None:
    """Returns the nearest rotation to ``R`` if R is finite, 3x3, orthonormal within
    ``tolerance`` and has det +1; else None."""
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)) or not _is_rotation(R[None], tolerance)[0]:
        return None
    return RotationMatrix.ProjectToRotationMatrix(R).matrix()


def rotation_vector(R: np.ndarray) -> np.ndarray:
    """Axis-angle vector ``angle * axis`` of a rotation matrix, angle in [0, pi] [rad]."""
    return _rotation_vectors(np.asarray(R, dtype=float).reshape(1, 3, 3))[0]


def saturate_norm(v: np.ndarray, limit: float) -> np.ndarray:
    """``v`` scaled down to norm ``limit`` if it is longer; direction kept."""
    v = np.asarray(v, dtype=float)
    return v * (limit / np.maximum(_norms(v), limit))


def clutch_displacement(p_DZ_D, R_DZ, p_DS_D, R_DS) -> tuple[np.ndarray, np.ndarray]:
    """Displacement of the stylus pose S from the clutch zero Z, both in D.

    Returns:
        ``(dp_D, theta_D)``: position difference [m] and the axis-angle vector of
        ``R_DS R_DZ^T`` [rad], both expressed in D.
    """
    dp_D = np.asarray(p_DS_D, dtype=float) - np.asarray(p_DZ_D, dtype=float)
    R_ZS = _mul_transpose(
        np.asarray(R_DS, dtype=float).reshape(1, 3, 3), np.asarray(R_DZ, dtype=float).reshape(1, 3, 3)
    )
    return dp_D, _rotation_vectors(R_ZS)[0]


def displacement_to_twist(
    dp_D,
    theta_D,
    *,
    linear_gain: float,
    angular_gain: float,
    max_linear_speed: float,
    max_angular_speed: float,
    deadband_m: float = 0.0,
    deadband_rad: float = 0.0,
    R_out_D=None,
) -> np.ndarray:
    """Velocity command ``[v, w]`` (6,) [m/s, rad/s] from a stylus displacement.

    Each part gets its deadband, its gain [1/s] and its norm saturation; then both are
    re-expressed by ``R_out_D`` (e.g. R_BD for the base frame; None keeps D's components).
    """
    params = HapticParams(
        linear_gain,
        angular_gain,
        max_linear_speed,
        max_angular_speed,
        deadband_m,
        deadband_rad,
        None if R_out_D is None else np.asarray(R_out_D, dtype=float),
    )
    return _twists(np.asarray(dp_D, dtype=float).reshape(1, 3), np.asarray(theta_D, dtype=float).reshape(1, 3), params)[
        0
    ]


def process_samples(
    state0: HapticState, t, p_DS_D, R_DS, button1, button2, params: HapticParams
) -> tuple[np.ndarray, HapticState]:
    """The command stream over n consecutive device ticks.

    Per tick k, in order: a sample with any non-finite entry, or whose R_DS is not a
    rotation (``max |R R^T - I| > params.rotation_tolerance`` or det <= 0), is rejected:
    zero twist, the rejected count grows, and the stamp, the remembered buttons, the
    gripper and the clutch zero hold. Otherwise button edges are judged against the last
    valid sample: a button-2 press toggles the gripper; a button-1 press makes this
    sample the clutch zero (zero twist this tick); while button 1 is held the twist is
    the gained, deadbanded, saturated displacement from the zero; released, zero. The
    stamp becomes t_k.

    Vectorised: the last valid sample, the last press (the clutch zero) and the gripper
    parity are running maxima and cumulative sums over the ticks; only the ticks that
    drive a twist compute one.

    Args:
        state0: the carried state before tick 0.
        t: tick times (n,) [s]. p_DS_D: (n, 3) [m]. R_DS: (n, 3, 3). button1, button2: (n,).
        params: gains, limits, deadbands, output rotation, rotation tolerance.

    Returns:
        ``(commands, state1)``: commands (n, 10), row k the outputs after tick k in the
        columns of :data:`COMMAND_COLUMNS` (twist [m/s, rad/s], clutch, gripper, stamp
        [s], rejected count); state1 the carried state after the last tick.

    Raises:
        ConfigurationError: an argument has the wrong shape.
    """
    t = np.asarray(t, dtype=float)
    if t.ndim != 1:
        raise ConfigurationError(f"t must be a 1-D array of tick times, got shape {t.shape}")
    n = len(t)
    p = np.asarray(p_DS_D, dtype=float)
    R = np.asarray(R_DS, dtype=float)
    b1 = np.asarray(button1, dtype=bool)
    b2 = np.asarray(button2, dtype=bool)
    if p.shape != (n, 3) or R.shape != (n, 3, 3) or b1.shape != (n,) or b2.shape != (n,):
        for name, value, shape in (
            ("p_DS_D", p, (n, 3)),
            ("R_DS", R, (n, 3, 3)),
            ("button1", b1, (n,)),
            ("button2", b2, (n,)),
        ):
            if value.shape != shape:
                raise ConfigurationError(f"{name} must have shape {shape}, got {value.shape}")
    if n == 0:
        return np.zeros((0, NUM_COMMAND_COLUMNS)), state0

    # One table of rows [p (3), R (9), button1, button2, t]: row 0 is what state0 holds
    # (the clutch zero, the last valid buttons and stamp), row k + 1 is sample k. Every
    # "last such tick" below is then a running maximum of row numbers, 0 for "none yet".
    table = np.empty((n + 1, 15))
    table[0, :3], table[0, 3:12] = state0.p_DZ_D, np.ravel(state0.R_DZ)
    table[0, 12:] = state0.button1, state0.button2, state0.stamp
    table[1:, :3], table[1:, 3:12] = p, R.reshape(n, 9)
    table[1:, 12], table[1:, 13], table[1:, 14] = b1, b2, t
    samples = table[1:]

    # Rejection; rejected poses are replaced by a harmless one so that no NaN is computed.
    finite = np.logical_and.reduce(np.isfinite(samples[:, :12]), axis=1)
    if not finite.all():
        samples[~finite, :12] = _HARMLESS_SAMPLE
    valid = finite & _is_rotation(samples[:, 3:12].reshape(n, 3, 3), params.rotation_tolerance)
    # A finite reading beyond any workspace is a fault too (near float max its differences overflow).
    far = np.maximum.reduce(np.abs(samples[:, :3]), axis=1) > MAX_STYLUS_READING_M
    if far.any():
        valid &= ~far

    rows = np.arange(1, n + 1)
    last_valid = np.maximum.accumulate(np.where(valid, rows, 0))
    held = table[last_valid, 12:]
    held_before = np.concatenate([table[:1, 12:14], held[:-1, :2]])
    press = (samples[:, 12:14] > held_before) & valid[:, None]
    gripper = (int(state0.gripper) + np.add.accumulate(press[:, 1], dtype=int)) & 1
    rejected = state0.rejected + np.add.accumulate(~valid, dtype=int)
    zero_row = np.maximum.accumulate(np.where(press[:, 0], rows, 0))

    commands = np.zeros((n, NUM_COMMAND_COLUMNS))
    # A twist only while the clutch stays held from one valid sample to the next.
    driving = np.flatnonzero(valid & (samples[:, 12] > 0.5) & (held_before[:, 0] > 0.5))
    if driving.size:
        S, Z = samples[driving], table[zero_row[driving]]
        R_DS_DZ = _mul_transpose(S[:, 3:12].reshape(-1, 3, 3), Z[:, 3:12].reshape(-1, 3, 3))
        commands[driving, :6] = _twists(S[:, :3] - Z[:, :3], _rotation_vectors(R_DS_DZ), params)
    commands[:, 6] = held[:, 0]
    commands[:, 7] = gripper
    commands[:, 8] = held[:, 2]
    commands[:, 9] = rejected

    # Copies: a view would keep the whole table alive in the stored block start states.
    zero = table[zero_row[-1]].copy()
    state1 = HapticState(
        zero[:3],
        zero[3:12].reshape(3, 3),
        bool(held[-1, 0]),
        bool(held[-1, 1]),
        bool(gripper[-1]),
        float(held[-1, 2]),
        int(rejected[-1]),
    )
    return commands, state1


def process_sample(
    state0: HapticState,
    t: float,
    p_DS_D: np.ndarray,
    R_DS: np.ndarray,
    button1: bool,
    button2: bool,
    params: HapticParams,
) -> tuple[np.ndarray, HapticState]:
    """:func:`process_samples` for one tick, bit for bit, at a fraction of its cost (a live device's
    per-tick path): the bookkeeping in scalars, the twist through the same row-wise helpers."""
    p = np.asarray(p_DS_D, dtype=float).reshape(3)
    R = np.asarray(R_DS, dtype=float).reshape(3, 3)
    valid = (
        bool(np.isfinite(p).all() and np.isfinite(R).all())
        and float(np.abs(p).max()) <= MAX_STYLUS_READING_M
        and bool(_is_rotation(R[None], params.rotation_tolerance)[0])
    )
    command = np.zeros(NUM_COMMAND_COLUMNS)
    if not valid:
        command[6:10] = state0.button1, state0.gripper, state0.stamp, state0.rejected + 1
        return command, state0._replace(rejected=state0.rejected + 1)
    button1, button2 = bool(button1), bool(button2)
    gripper = state0.gripper ^ (button2 and not state0.button2)
    if button1 and not state0.button1:  # a press: this sample is the new clutch zero, no twist yet
        p_DZ, R_DZ = p.copy(), R.copy()
    else:
        p_DZ, R_DZ = state0.p_DZ_D, state0.R_DZ
        if button1:
            R_DS_DZ = _mul_transpose(R[None], np.asarray(R_DZ, dtype=float).reshape(1, 3, 3))
            command[:6] = _twists((p - p_DZ)[None], _rotation_vectors(R_DS_DZ), params)[0]
    command[6:10] = float(button1), float(gripper), t, state0.rejected
    return command, HapticState(p_DZ, R_DZ, button1, button2, bool(gripper), float(t), state0.rejected)


def render_force(
    force_B, R_BD, mean_sq: float, *, alpha: float, max_force: float, continuous_force: float, ticks: int = 1
) -> tuple[np.ndarray, float]:
    """Force rendering over ``ticks`` device ticks with the request held.

    Args:
        force_B: requested force expressed in the robot base frame B (3,) [N]; a
            non-finite request renders as zero.
        R_BD: device-to-base rotation.
        mean_sq: moving average of the rendered |F|^2 before the first tick [N^2].
        alpha: averaging weight of one tick, ``1 - exp(-dt / tau)`` [-].
        max_force: peak force [N]; continuous_force: continuous limit [N].
        ticks: number of device ticks (>= 1) over which the request is held.

    Returns:
        ``(F_D, mean_sq_next)``: the force rendered on the stylus at the last tick, in D
        [N], and the average after the last tick [N^2]; exactly what ``ticks`` one-tick
        calls would give. If ``mean_sq <= continuous_force^2`` then so is ``mean_sq_next``.

    Raises:
        ConfigurationError: ticks < 1.
    """
    if ticks < 1:
        raise ConfigurationError(f"ticks must be >= 1, got {ticks}")
    force_B = np.asarray(force_B, dtype=float)
    if force_B.shape != (3,) or not np.isfinite(force_B).all():
        force_D, request = np.zeros(3), 0.0
    else:
        # A C-ordered R_BD whatever the caller's, so that the rounding never depends on layout.
        R_DB = np.ascontiguousarray(R_BD, dtype=float).T
        with np.errstate(over="ignore", invalid="ignore"):
            force_D = R_DB @ force_B
            request = math.sqrt(float(force_D @ force_D))
        if not math.isfinite(request):
            # A finite request so large that it overflows saturates anyway: only its direction counts
            # (zero would be the wrong answer in contact).
            unit = R_DB @ (force_B / np.max(np.abs(force_B)))
            force_D, request = unit * (max_force / math.sqrt(float(unit @ unit))), max_force
        elif request > max_force:
            force_D, request = force_D * (max_force / request), max_force
    request_sq = request * request
    continuous_sq = continuous_force**2
    scale = 1.0
    # Scalar recursion: the direction is fixed while the request is held.
    for _ in range(ticks):
        # Largest |F| this tick that keeps the average at or below the continuous limit.
        allowed = math.sqrt(max(mean_sq + (continuous_sq - mean_sq) / alpha, 0.0))
        if request > allowed:
            scale, rendered_sq = allowed / request, allowed * allowed
        else:
            scale, rendered_sq = 1.0, request_sq
        mean_sq = mean_sq + alpha * (rendered_sq - mean_sq)
    return force_D * scale, mean_sq
