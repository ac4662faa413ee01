"""Baxter arm kinematics in the thesis's terms: Craig (modified) DH, Table 3.1.

Units are SI (m, rad). The thesis's Table 3.1 is the same for both arms:

    i  alpha_{i-1}  a_{i-1}  d_i  theta_i
    1     0           0      L1   q_s0 + yaw   (yaw = -0.7854 right, +0.7854 left)
    2   -90 deg       d1     0    q_s1 + 90 deg
    3    90 deg       0      L2   q_e0
    4   -90 deg       d3     0    q_e1
    5    90 deg       0      L4   q_w0
    6   -90 deg       d5     0    q_w1
    7    90 deg       0      L6   q_w2

Mapping onto our Drake model (checked to 1e-9 against the plant in
tests/test_kinematics.py): frame {0} sits at the s0 joint origin
(``{side}_upper_shoulder`` at q = 0), axis-aligned with ``base`` as in the
thesis's eq. 3.4; its translation is (0.064027, -/+0.259027, 0.129626) m, the
thesis's (6.4027, -/+25.9027, 11.8588) cm but 0.011038 m higher: the thesis
quotes the arm-mount height, the s0 joint sits 1.1038 cm above it. Because
{0} is not yawed while the mount is, theta_1 carries the mount yaw. With
L6 = 0.229525 m frame {7} *is* the official ``{side}_hand`` frame (same
origin and axes); L6 = 0.254525 m gives the ``{side}_gripper`` tip. L2 =
0.36442 m is the model's sum of the e0 and e1 offsets, 0.07 mm more than the
specification's 0.36435 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from drake_baxter.errors import CommandError, ConfigurationError
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.validation import finite_real

#: Thesis tool points: the length L6 [m] from the w1 axis to the tool frame, by frame name.
TOOL_L6 = {
    "hand": spec.L6_HAND,
    "gripper": spec.L6_HAND + spec.HAND_TO_GRIPPER,
}

_HALF_PI = np.pi / 2
#: Table 3.1 columns alpha_{i-1} [rad], a_{i-1} [m], d_i [m] (d_7 = L6 is set per tool).
_ALPHA = np.array([0.0, -_HALF_PI, _HALF_PI, -_HALF_PI, _HALF_PI, -_HALF_PI, _HALF_PI])
DH_A = np.array([0.0, spec.D1, 0.0, spec.D3, 0.0, spec.D5, 0.0])
_D_WITHOUT_L6 = np.array([spec.L1, 0.0, spec.L2, 0.0, spec.L4, 0.0, 0.0])
# The same, as plain floats for the scalar chain: alpha as -1, 0, +1 quarter turns.
DH_TURNS = np.array([0.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0])  # alpha_i / 90 deg


def _real_array(value, name: str, shape: tuple, copy: bool = True) -> np.ndarray:
    """``value`` as a finite float array of ``shape`` (None: any length on that axis; a fresh copy
    unless ``copy`` is False), else CommandError naming ``name``. The one input check of this
    module's public functions: no complex part dropped, no NaN passed through, no empty or
    misshapen array taken."""
    if type(value) is np.ndarray and value.dtype == np.float64:  # the hot path: fk in every tick
        array = value.copy() if copy else value
    else:
        if np.iscomplexobj(value):
            raise CommandError(f"{name} must be real numbers, got complex {value!r}")
        try:
            array = np.array(value, dtype=float)
        except (TypeError, ValueError):
            raise CommandError(f"{name} must be an array of numbers of shape {shape}, got {value!r}") from None
    if array.shape != shape and (
        array.ndim != len(shape) or array.size == 0 or any(n is not None and n != m for n, m in zip(shape, array.shape))
    ):
        raise CommandError(f"{name} must have shape {shape}, got shape {array.shape}")
    if not np.isfinite(array).all():
        raise CommandError(f"{name} must be finite, got {array.tolist()}")
    return array


def _unit_quaternion(q, name: str) -> np.ndarray:
    q = _real_array(q, name, (4,))
    norm = float(np.linalg.norm(q))
    if not norm > 1e-12:
        raise CommandError(f"{name} must be a non-zero quaternion [w, x, y, z], got {q.tolist()}")
    return q / norm


def dh_transform(a: float, alpha: float, d: float, theta: float) -> np.ndarray:
    """Craig's link transform ^{i-1}T_i (eq. 3.1) from a_{i-1}, alpha_{i-1}, d_i, theta_i."""
    a, alpha, d, theta = (
        finite_real(value, name, CommandError)
        for value, name in ((a, "a"), (alpha, "alpha"), (d, "d"), (theta, "theta"))
    )
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array(
        [
            [ct, -st, 0.0, a],
            [st * ca, ct * ca, -sa, -sa * d],
            [st * sa, ct * sa, ca, ca * d],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def orientation_error(R: np.ndarray, R_desired: np.ndarray) -> np.ndarray:
    """Luh-Walker-Paul orientation error e_o = (n x n_d + s x s_d + a x a_d) / 2 (eq. 3.7).

    Columns n, s, a of the current and desired rotations, both expressed in the
    same frame; the result is expressed in that frame too. For small errors it
    is the rotation vector that takes R to R_desired.
    """
    R, R_desired = _real_array(R, "R", (3, 3)), _real_array(R_desired, "R_desired", (3, 3))
    # sum_i a_i x b_i = vee(B A^T - A B^T) for the columns a_i of A and b_i of B.
    M = R_desired @ R.T
    return 0.5 * np.array([M[2, 1] - M[1, 2], M[0, 2] - M[2, 0], M[1, 0] - M[0, 1]])


def quaternion_from_rotation(R: np.ndarray) -> np.ndarray:
    """Unit quaternion [w, x, y, z] (w >= 0) of a rotation matrix (Shepperd's method)."""
    m00, m01, m02, m10, m11, m12, m20, m21, m22 = _real_array(R, "R", (3, 3)).ravel().tolist()
    trace = m00 + m11 + m22
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    q = np.array(q)
    return -q if q[0] < 0.0 else q


def rotation_from_quaternion(q: np.ndarray) -> np.ndarray:
    """The rotation matrix of a quaternion [w, x, y, z] (normalised first; zero is refused)."""
    w, x, y, z = _unit_quaternion(q, "q").tolist()
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def pose_to_vector(X: np.ndarray) -> np.ndarray:
    """[p; quaternion wxyz] (7) of a 4x4 pose: the layout of our pose ports and logs."""
    X = _real_array(X, "X", (4, 4))
    return np.concatenate([X[:3, 3], quaternion_from_rotation(X[:3, :3])])


def pose_from_vector(v: np.ndarray) -> np.ndarray:
    """The 4x4 pose of a [p; quaternion wxyz] vector."""
    v = _real_array(v, "v", (7,))
    X = np.eye(4)
    X[:3, :3] = rotation_from_quaternion(_unit_quaternion(v[3:], "v[3:]"))
    X[:3, 3] = v[:3]
    return X


def jacobian_in_end_effector_frame(J_base: np.ndarray, R_base_ee: np.ndarray) -> np.ndarray:
    """Eq. 3.39: rows rotated into the end-effector frame, ^eJ = diag(R^T, R^T) ^bJ."""
    J_base = _real_array(J_base, "J_base", (6, None))
    R_base_ee = _real_array(R_base_ee, "R_base_ee", (3, 3))
    J = np.empty_like(J_base)
    J[:3] = R_base_ee.T @ J_base[:3]
    J[3:] = R_base_ee.T @ J_base[3:]
    return J


@njit(cache=True)
def dh_chain(q, theta_offset, a, d, turns, p_base, X, J, axes, origins):
    """Table 3.1's chain (eqs. 3.1 to 3.5) compiled: the tool pose in base into X (4x4), the
    geometric Jacobian at the tool origin in base, linear rows first, into J (6x7), and each
    joint's axis z_i and origin p_i in {0} into axes, origins (7x3).

    In scalars (this runs every planner tick): with alpha in {0, +-90 deg} (``turns`` -1, 0, +1),
    right-multiplying by Rx(alpha) only permutes and negates columns, and Rz(theta) mixes the
    first two. {0} is axis-aligned with base, at ``p_base``. ``frames_in_arm0`` is the
    matrix-form reference the tests compare this with.
    """
    xx, xy, xz, yx, yy, yz, zx, zy, zz = 1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0
    px = py = pz = 0.0
    for i in range(7):
        if turns[i] < 0.0:  # Rx(-90): columns (x, -z, y)
            yx, yy, yz, zx, zy, zz = -zx, -zy, -zz, yx, yy, yz
        elif turns[i] > 0.0:  # Rx(+90): columns (x, z, -y)
            yx, yy, yz, zx, zy, zz = zx, zy, zz, -yx, -yy, -yz
        px, py, pz = px + a[i] * xx + d[i] * zx, py + a[i] * xy + d[i] * zy, pz + a[i] * xz + d[i] * zz
        theta = q[i] + theta_offset[i]
        c, s = math.cos(theta), math.sin(theta)
        xx, xy, xz, yx, yy, yz = (
            c * xx + s * yx,
            c * xy + s * yy,
            c * xz + s * yz,
            c * yx - s * xx,
            c * yy - s * xy,
            c * yz - s * xz,
        )
        axes[i, 0], axes[i, 1], axes[i, 2] = zx, zy, zz
        origins[i, 0], origins[i, 1], origins[i, 2] = px, py, pz
    for i in range(7):  # revolute joint i: z_i x (p_tool - p_i)
        rx, ry, rz = px - origins[i, 0], py - origins[i, 1], pz - origins[i, 2]
        ax, ay, az = axes[i, 0], axes[i, 1], axes[i, 2]
        J[0, i], J[1, i], J[2, i] = ay * rz - az * ry, az * rx - ax * rz, ax * ry - ay * rx
        J[3, i], J[4, i], J[5, i] = ax, ay, az
    X[0, 0], X[0, 1], X[0, 2], X[0, 3] = xx, yx, zx, px + p_base[0]
    X[1, 0], X[1, 1], X[1, 2], X[1, 3] = xy, yy, zy, py + p_base[1]
    X[2, 0], X[2, 1], X[2, 2], X[2, 3] = xz, yz, zz, pz + p_base[2]
    X[3, 0], X[3, 1], X[3, 2], X[3, 3] = 0.0, 0.0, 0.0, 1.0


@dataclass
class BaxterArm:
    """One arm's DH kinematics, from joint angles q = (s0, s1, e0, e1, w0, w1, w2) [rad].

    Args:
        side: "right" or "left".
        tool: the tool frame {7}: "hand" (the official ``{side}_hand``, L6 =
            0.229525 m, default) or "gripper" (the gripper tip, L6 = 0.254525 m).

    Poses are 4x4 homogeneous transforms in metres, in the robot's ``base``
    frame unless the method says {0}.
    """

    side: str
    tool: str = "hand"
    limits: spec.ArmLimits = field(init=False)
    X_Base0: np.ndarray = field(init=False)

    def __post_init__(self):
        if not isinstance(self.side, str):
            raise ConfigurationError(f"arm side must be one of {spec.SIDES}, got {self.side!r}")
        spec.check_side(self.side)
        if not isinstance(self.tool, str) or self.tool not in TOOL_L6:
            raise ConfigurationError(f"tool frame must be one of {sorted(TOOL_L6)}, got {self.tool!r}")
        self.limits = spec.arm_limits()
        x, y, z = spec.MOUNT_IN_BASE
        yaw = spec.MOUNT_YAW[self.side]
        sign = -1.0 if self.side == "right" else 1.0
        self.X_Base0 = np.eye(4)
        self.X_Base0[:3, 3] = [
            x + spec.S0_IN_MOUNT[0] * np.cos(yaw),
            sign * y + spec.S0_IN_MOUNT[0] * np.sin(yaw),
            z + spec.S0_IN_MOUNT[2],
        ]
        self.theta_offset = np.array([yaw, _HALF_PI, 0.0, 0.0, 0.0, 0.0, 0.0])
        self.d = _D_WITHOUT_L6.copy()
        self.d[6] = TOOL_L6[self.tool]
        self.frame_name = f"{self.side}_{self.tool}"

    @property
    def L6(self) -> float:
        """The thesis's last link length to the tool frame [m]."""
        return float(self.d[6])

    def checked_q(self, q) -> np.ndarray:
        return _real_array(q, "q (the 7 joint angles s0..w2 [rad])", (7,), copy=False)

    def frames_in_arm0(self, q) -> np.ndarray:
        """^0T_i for i = 1..7 (eq. 3.3's partial products of eq. 3.1's link transforms), shape (7, 4, 4).

        The reference implementation, in matrix form; ``fk_and_jacobian`` computes
        the same chain faster and is tested against this.
        """
        theta = self.checked_q(q) + self.theta_offset
        frames = np.empty((7, 4, 4))
        T = np.eye(4)
        for i in range(7):
            T = T @ dh_transform(DH_A[i], _ALPHA[i], self.d[i], theta[i])
            frames[i] = T
        return frames

    def fk_in_arm0(self, q) -> np.ndarray:
        """^0T_7: the tool frame in the arm's DH frame {0}."""
        X = self._chain(q)[0]
        X[:3, 3] -= self.X_Base0[:3, 3]
        return X

    def fk(self, q) -> np.ndarray:
        """^{base}T_7 (eq. 3.5): the tool frame (default the hand) in the robot's base frame."""
        return self._chain(q)[0]

    def fk_and_jacobian(self, q) -> tuple[np.ndarray, np.ndarray]:
        """The tool pose in base and the 6x7 geometric Jacobian at its origin, in base, linear rows first."""
        X, J, _, _ = self._chain(q)
        return X, J

    def _chain(self, q) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(tool pose in base, Jacobian, each joint's axis z_i and origin p_i in {0} (7, 3)), by dh_chain."""
        X, J, axes, origins = np.empty((4, 4)), np.empty((6, 7)), np.empty((7, 3)), np.empty((7, 3))
        dh_chain(self.checked_q(q), self.theta_offset, DH_A, self.d, DH_TURNS, self.X_Base0[:3, 3], X, J, axes, origins)
        return X, J, axes, origins

    def jacobian(self, q) -> np.ndarray:
        """6x7 geometric Jacobian at the tool origin, expressed in base, linear rows first."""
        return self.fk_and_jacobian(q)[1]

    def jacobian_in_tool_frame(self, q) -> np.ndarray:
        """Eq. 3.39: the Jacobian with rows expressed in the tool (end-effector) frame."""
        X, J = self.fk_and_jacobian(q)
        return jacobian_in_end_effector_frame(J, X[:3, :3])

    def X_base_from_arm0(self, X_0T: np.ndarray) -> np.ndarray:
        """Converts a pose given in the arm's frame {0} into the base frame."""
        X = _real_array(X_0T, "X_0T", (4, 4))
        X[:3, 3] += self.X_Base0[:3, 3]
        return X

    def X_arm0_from_base(self, X_BT: np.ndarray) -> np.ndarray:
        """Converts a pose given in the base frame into the arm's frame {0}."""
        X = _real_array(X_BT, "X_BT", (4, 4))
        X[:3, 3] -= self.X_Base0[:3, 3]
        return X
