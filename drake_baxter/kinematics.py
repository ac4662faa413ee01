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

from dataclasses import dataclass, field

import numpy as np

from drake_baxter import baxter_spec as spec
from drake_baxter.errors import CommandError, ConfigurationError

#: Thesis tool points: the length L6 [m] from the w1 axis to the tool frame, by frame name.
TOOL_L6 = {
    "hand": spec.L6_HAND,
    "gripper": spec.L6_HAND + spec.HAND_TO_GRIPPER,
}

_HALF_PI = np.pi / 2
#: Table 3.1 columns alpha_{i-1} [rad], a_{i-1} [m], d_i [m] (d_7 = L6 is set per tool).
_ALPHA = np.array([0.0, -_HALF_PI, _HALF_PI, -_HALF_PI, _HALF_PI, -_HALF_PI, _HALF_PI])
_A = np.array([0.0, spec.D1, 0.0, spec.D3, 0.0, spec.D5, 0.0])
_D_WITHOUT_L6 = np.array([spec.L1, 0.0, spec.L2, 0.0, spec.L4, 0.0, 0.0])


def dh_transform(a: float, alpha: float, d: float, theta: float) -> np.ndarray:
    """Craig's link transform ^{i-1}T_i (eq. 3.1) from a_{i-1}, alpha_{i-1}, d_i, theta_i."""
    ca, sa, ct, st = np.cos(alpha), np.sin(alpha), np.cos(theta), np.sin(theta)
    return np.array([
        [ct, -st, 0.0, a],
        [st * ca, ct * ca, -sa, -sa * d],
        [st * sa, ct * sa, ca, ca * d],
        [0.0, 0.0, 0.0, 1.0],
    ])


def orientation_error(R: np.ndarray, R_desired: np.ndarray) -> np.ndarray:
    """Luh-Walker-Paul orientation error e_o = (n x n_d + s x s_d + a x a_d) / 2 (eq. 3.7).

    Columns n, s, a of the current and desired rotations, both expressed in the
    same frame; the result is expressed in that frame too. For small errors it
    is the rotation vector that takes R to R_desired.
    """
    return 0.5 * (np.cross(R[:, 0], R_desired[:, 0]) + np.cross(R[:, 1], R_desired[:, 1])
                  + np.cross(R[:, 2], R_desired[:, 2]))


def jacobian_in_end_effector_frame(J_base: np.ndarray, R_base_ee: np.ndarray) -> np.ndarray:
    """Eq. 3.39: rows rotated into the end-effector frame, ^eJ = diag(R^T, R^T) ^bJ."""
    J = np.empty_like(J_base)
    J[:3] = R_base_ee.T @ J_base[:3]
    J[3:] = R_base_ee.T @ J_base[3:]
    return J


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
        spec.check_side(self.side)
        if self.tool not in TOOL_L6:
            raise ConfigurationError(f"tool frame must be one of {sorted(TOOL_L6)}, got {self.tool!r}")
        self.limits = spec.arm_limits()
        x, y, z = spec.MOUNT_IN_BASE
        yaw = spec.MOUNT_YAW[self.side]
        sign = -1.0 if self.side == "right" else 1.0
        self.X_Base0 = np.eye(4)
        self.X_Base0[:3, 3] = [x + spec.S0_IN_MOUNT[0] * np.cos(yaw),
                               sign * y + spec.S0_IN_MOUNT[0] * np.sin(yaw),
                               z + spec.S0_IN_MOUNT[2]]
        self.theta_offset = np.array([yaw, _HALF_PI, 0.0, 0.0, 0.0, 0.0, 0.0])
        self.d = _D_WITHOUT_L6.copy()
        self.d[6] = TOOL_L6[self.tool]
        self.frame_name = f"{self.side}_{self.tool}"

    @property
    def L6(self) -> float:
        """The thesis's last link length to the tool frame [m]."""
        return float(self.d[6])

    def _checked(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if q.shape != (7,):
            raise CommandError(f"q must have the 7 joint angles s0..w2 [rad], got shape {q.shape}")
        if not np.all(np.isfinite(q)):
            raise CommandError(f"q must be finite, got {q}")
        return q

    def frames_in_arm0(self, q) -> np.ndarray:
        """^0T_i for i = 1..7 (eq. 3.3's partial products), shape (7, 4, 4)."""
        theta = self._checked(q) + self.theta_offset
        ct, st = np.cos(theta), np.sin(theta)
        ca, sa = np.cos(_ALPHA), np.sin(_ALPHA)
        links = np.zeros((7, 4, 4))
        links[:, 0, 0], links[:, 0, 1], links[:, 0, 3] = ct, -st, _A
        links[:, 1, 0], links[:, 1, 1], links[:, 1, 2], links[:, 1, 3] = st * ca, ct * ca, -sa, -sa * self.d
        links[:, 2, 0], links[:, 2, 1], links[:, 2, 2], links[:, 2, 3] = st * sa, ct * sa, ca, ca * self.d
        links[:, 3, 3] = 1.0
        frames = np.empty((7, 4, 4))
        T = np.eye(4)
        for i in range(7):
            T = T @ links[i]
            frames[i] = T
        return frames

    def fk_in_arm0(self, q) -> np.ndarray:
        """^0T_7: the tool frame in the arm's DH frame {0}."""
        return self.frames_in_arm0(q)[6]

    def fk(self, q) -> np.ndarray:
        """^{base}T_7 (eq. 3.5): the tool frame (default the hand) in the robot's base frame."""
        X = self.fk_in_arm0(q)
        X[:3, 3] += self.X_Base0[:3, 3]  # {0} is axis-aligned with base
        return X

    def fk_and_jacobian(self, q) -> tuple[np.ndarray, np.ndarray]:
        """The tool pose in base and the 6x7 geometric Jacobian at its origin, in base, linear rows first."""
        frames = self.frames_in_arm0(q)
        z = frames[:, :3, 2]
        p = frames[:, :3, 3]
        p_tool = p[6]
        J = np.empty((6, 7))
        J[:3] = np.cross(z, p_tool - p).T  # revolute joint i: z_i x (p_tool - p_i)
        J[3:] = z.T
        X = frames[6].copy()
        X[:3, 3] += self.X_Base0[:3, 3]
        return X, J

    def jacobian(self, q) -> np.ndarray:
        """6x7 geometric Jacobian at the tool origin, expressed in base, linear rows first."""
        return self.fk_and_jacobian(q)[1]

    def jacobian_in_tool_frame(self, q) -> np.ndarray:
        """Eq. 3.39: the Jacobian with rows expressed in the tool (end-effector) frame."""
        X, J = self.fk_and_jacobian(q)
        return jacobian_in_end_effector_frame(J, X[:3, :3])

    def X_base_from_arm0(self, X_0T: np.ndarray) -> np.ndarray:
        """Converts a pose given in the arm's frame {0} into the base frame."""
        X = np.array(X_0T, dtype=float)
        X[:3, 3] += self.X_Base0[:3, 3]
        return X

    def X_arm0_from_base(self, X_BT: np.ndarray) -> np.ndarray:
        """Converts a pose given in the base frame into the arm's frame {0}."""
        X = np.array(X_BT, dtype=float)
        X[:3, 3] -= self.X_Base0[:3, 3]
        return X
