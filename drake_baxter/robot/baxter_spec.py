"""Facts about Baxter's arms, in SI units (m, rad, rad/s, N m).

These numbers are physical facts of the robot (Rethink Robotics' published
description, release 1.2.0, and its hardware specification). Our model files
in ``models/`` are generated from them by ``tools/make_baxter_models.py`` and
the DH kinematics in :mod:`drake_baxter.numerics.kinematics` use the same numbers, so
the DH model and the Drake plant agree exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_baxter.errors import ConfigurationError

SIDES = ("right", "left")

#: Baxter's joint names per arm, shoulder to wrist (thesis joints 1..7).
ARM_JOINT_SUFFIXES = ("s0", "s1", "e0", "e1", "w0", "w1", "w2")

# Position limits [rad] (lower, upper), velocity limits [rad/s], effort [N m].
_POSITION_LIMITS = np.array(
    [
        [-1.70167993878, 1.70167993878],
        [-2.147, 1.047],
        [-3.05417993878, 3.05417993878],
        [-0.05, 2.618],
        [-3.059, 3.059],
        [-1.57079632679, 2.094],
        [-3.059, 3.059],
    ]
)
_VELOCITY_LIMITS = np.array([1.5, 1.5, 1.5, 1.5, 4.0, 4.0, 4.0])
_EFFORT_LIMITS = np.array([50.0, 100.0, 50.0, 50.0, 15.0, 15.0, 15.0])

# Link offsets along the chain [m], as they stand in the robot description.
#: s0 joint above the arm mount, along the mount's x and z.
S0_IN_MOUNT = (0.055695, 0.0, 0.011038)
#: Arm mount in the torso/base frame: x, |y|, z; negative y for the right arm.
MOUNT_IN_BASE = (0.024645, 0.219645, 0.118588)
#: Arm mount yaw [rad]: the description publishes 0.7854, not pi/4 (3.7e-6 rad apart).
MOUNT_YAW = {"right": -0.7854, "left": 0.7854}
#: Head pan joint in the torso frame [m].
HEAD_PAN_IN_TORSO = (0.06, 0.0, 0.686)
HEAD_PAN_LIMITS = (-1.57079632679, 1.57079632679)
L1 = 0.27035  # s0 -> s1 along the s0 axis
D1 = 0.069  # s1 offset from the s0 axis
L2_E0 = 0.102  # s1 -> e0 along the upper arm
L2_E1 = 0.26242  # e0 -> e1 along the upper arm
D3 = 0.069  # e1 offset from the upper-arm axis
L4_W0 = 0.10359  # e1 -> w0
L4_W1 = 0.2707  # w0 -> w1
D5 = 0.010  # w1 offset from the forearm axis
W1_TO_W2 = 0.115975  # w1 -> w2 along the wrist axis
W2_TO_HAND = 0.11355  # w2 -> hand frame along the wrist axis
#: Bandwidth of each arm joint's PD position servo in our model [rad/s] (the thesis gives none;
#: tools/make_baxter_models.py sets the gains from it, critically damped).
SERVO_BANDWIDTH_RAD_S = 25.0
HAND_TO_GRIPPER = 0.025  # hand -> gripper tip ("right_gripper"/"left_gripper")

# Baxter's cameras, as the description's fixed camera frames place them (xyz [m], rpy [rad]). Each
# frame's z is the view axis (the description's Gazebo sensors look along it). The hand camera's
# frame is an optical one (x right, y down in the image, as Drake's cameras); the head camera's is
# the screen's (x left, y up: the image upright is the frame turned half a turn about z).
#: ``{side}_hand_camera`` in ``{side}_hand`` (joint ``{side}_hand_camera``; the same on both arms).
HAND_CAMERA_IN_HAND = ((0.03825, 0.012, 0.015355), (0.0, 0.0, -1.57079633))
#: ``head_camera`` in ``head`` (joint ``head_camera``): at the top of the screen, tilted as it is (head_nod).
HEAD_CAMERA_IN_HEAD = ((0.12839, 0.0, 0.06368), (1.75057, 0.0, 1.57079632679))
#: The head camera's view below the frame's z axis [rad], as the description's Gazebo head sensor
#: looks: its ``<pose>`` (rpy 0 -0.8 -pi/2) turns the view from the frame's -y (down the screen) up
#: by 0.8 rad, 0.771 rad (44 degrees) below z, to the workspace.
HEAD_CAMERA_TILT_RAD = np.pi / 2 - 0.8

# The electric parallel gripper (one per arm), from Rethink's published end-effector description
# (rethink_ee_description 1.2.0, rethink_electric_gripper.xacro, extended_narrow fingers in slot 2,
# as baxter_description's right_end_effector.urdf.xacro) and Machine Design, "Baxter: a robot for
# the rest of us" (16 Oct 2012): the grippers "open or shut within 1 sec".
#: Gripper base above the hand frame [m] (= HAND_TO_GRIPPER: our ``{side}_gripper`` frame is its origin).
GRIPPER_BASE_IN_HAND = 0.025
#: Each finger's prismatic travel [m] (its joint limit; both fingers: 2 x 0.020833 m of opening).
FINGER_STROKE = 0.020833
#: Each finger's force limit [N] (the joint's effort limit).
FINGER_FORCE_LIMIT = 20.0
#: Time for a full open or close [s] (Machine Design 2012); the finger speed is stroke / this.
GRIPPER_STROKE_TIME_S = 1.0
FINGER_SPEED = FINGER_STROKE / GRIPPER_STROKE_TIME_S
#: Position error at which our finger PD reaches the force limit [m] (an assumption: a grasp squeezes
#: with the full force once the commanded closure is this far past the object).
FINGER_SATURATION_ERROR = 0.005
#: Finger joint origins in the gripper base [m]: y = -/+ (slot 2 offset 0.0015), 0.02 above the base.
FINGER_JOINT_Y = 0.0015
FINGER_JOINT_Z = 0.02
#: Finger length from its joint to the tip joint [m] (extended_narrow) and the pad's lateral offset.
FINGER_LENGTH = 0.1127
FINGER_WIDTH = 0.01725
#: Masses [kg]: base, each finger, each fingertip.
GRIPPER_BASE_MASS = 0.3
FINGER_MASS = 0.02
FINGERTIP_MASS = 0.01

#: Craig DH lengths of Table 3.1, derived from the chain above [m].
L2 = L2_E0 + L2_E1  # 0.36442; the specification quotes 0.36435
L4 = L4_W0 + L4_W1  # 0.37429, as the specification
L6_HAND = W1_TO_W2 + W2_TO_HAND  # 0.229525: thesis frame {7} at the hand frame


@dataclass(frozen=True)
class ArmLimits:
    """Per-joint limits of one arm, in joint order s0..w2.

    Attributes:
        lower, upper: position limits [rad].
        velocity: speed limits [rad/s] (symmetric).
        effort: torque limits [N m] (symmetric).
    """

    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray

    def check_within(self, q, *, tolerance: float = 0.0, what: str = "q") -> None:
        """Raises ConfigurationError naming the joints of ``q`` outside the limits."""
        q = np.asarray(q, dtype=float)
        if q.shape != (7,) or not np.all(np.isfinite(q)):
            raise ConfigurationError(f"{what} must be 7 finite joint angles [rad], got {q!r}")
        bad = np.flatnonzero((q < self.lower - tolerance) | (q > self.upper + tolerance))
        if bad.size:
            details = ", ".join(
                f"{ARM_JOINT_SUFFIXES[i]}={q[i]:.6f} not in [{self.lower[i]:.6f}, {self.upper[i]:.6f}]" for i in bad
            )
            raise ConfigurationError(f"{what} outside the joint limits: {details}")


def arm_limits() -> ArmLimits:
    """The limits of one arm (both arms have the same), as fresh arrays."""
    return ArmLimits(
        lower=_POSITION_LIMITS[:, 0].copy(),
        upper=_POSITION_LIMITS[:, 1].copy(),
        velocity=_VELOCITY_LIMITS.copy(),
        effort=_EFFORT_LIMITS.copy(),
    )


def check_side(side: str) -> str:
    """Returns ``side`` if it is "right" or "left", else raises ConfigurationError."""
    if side not in SIDES:
        raise ConfigurationError(f"arm side must be one of {SIDES}, got {side!r}")
    return side


def arm_joint_names(side: str) -> list[str]:
    """Full joint names of one arm, e.g. ``right_s0`` .. ``right_w2``."""
    check_side(side)
    return [f"{side}_{suffix}" for suffix in ARM_JOINT_SUFFIXES]


def finger_joint_names(side: str) -> list[str]:
    """The gripper's finger joints of one arm, l then r, e.g. ``r_gripper_l_finger_joint`` (official names)."""
    check_side(side)
    return [f"{side[0]}_gripper_{finger}_finger_joint" for finger in ("l", "r")]
