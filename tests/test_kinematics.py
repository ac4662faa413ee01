"""DH kinematics (Table 3.1) against the Drake plant, Drake's Jacobians and finite differences."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.multibody.tree import JacobianWrtVariable

from drake_baxter.errors import CommandError, ConfigurationError
from drake_baxter.numerics.kinematics import BaxterArm, dh_transform, jacobian_in_end_effector_frame, orientation_error
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import arm_position_indices

LIMITS = spec.arm_limits()


def _random_q(rng):
    return rng.uniform(LIMITS.lower, LIMITS.upper)


def _plant_pose(plant, context, side, q, frame):
    x = np.zeros(plant.num_positions())
    x[arm_position_indices(plant, side)] = q
    plant.SetPositions(context, x)
    return plant.GetFrameByName(frame).CalcPose(context, plant.GetFrameByName("base")).GetAsMatrix4()


@pytest.mark.parametrize("side", spec.SIDES)
@pytest.mark.parametrize("tool", ["hand", "gripper"])
def test_dh_fk_equals_plant(side, tool, baxter_plant):
    """DH forward kinematics equals the plant's pose of the tool frame to 1e-9 at 100 random configurations."""
    plant, _, context = baxter_plant
    arm = BaxterArm(side, tool=tool)
    rng = np.random.default_rng(1)
    for _ in range(100):
        q = _random_q(rng)
        assert np.abs(arm.fk(q) - _plant_pose(plant, context, side, q, f"{side}_{tool}")).max() < 1e-9


@pytest.mark.parametrize("side", spec.SIDES)
def test_arm0_frame_is_s0_joint_frame(side, baxter_plant):
    """Frame {0} is the s0 joint origin, axis-aligned with base; {0}->base conversions are inverse."""
    plant, _, context = baxter_plant
    arm = BaxterArm(side)
    X_s0 = _plant_pose(plant, context, side, np.zeros(7), f"{side}_upper_shoulder")
    np.testing.assert_allclose(arm.X_Base0[:3, 3], X_s0[:3, 3], atol=1e-12)
    np.testing.assert_allclose(arm.X_Base0[:3, :3], np.eye(3))
    q = _random_q(np.random.default_rng(3))
    np.testing.assert_allclose(arm.X_base_from_arm0(arm.fk_in_arm0(q)), arm.fk(q), atol=1e-15)
    np.testing.assert_allclose(arm.X_arm0_from_base(arm.fk(q)), arm.fk_in_arm0(q), atol=1e-15)


@pytest.mark.parametrize("side", spec.SIDES)
def test_jacobian_equals_drake(side, baxter_plant):
    """The geometric Jacobian equals Drake's CalcJacobianSpatialVelocity at the hand origin, in base."""
    plant, instances, context = baxter_plant
    arm = BaxterArm(side)
    idx = arm_position_indices(plant, side)
    rng = np.random.default_rng(2)
    for _ in range(30):
        q = _random_q(rng)
        _plant_pose(plant, context, side, q, f"{side}_hand")
        J_drake = plant.CalcJacobianSpatialVelocity(
            context,
            JacobianWrtVariable.kQDot,
            plant.GetFrameByName(f"{side}_hand"),
            np.zeros(3),
            plant.GetFrameByName("base"),
            plant.GetFrameByName("base"),
        )[:, idx]
        J = arm.jacobian(q)
        # Drake orders spatial velocity [angular; linear], the thesis [linear; angular].
        np.testing.assert_allclose(J[:3], J_drake[3:], atol=1e-10)
        np.testing.assert_allclose(J[3:], J_drake[:3], atol=1e-10)


def _rotation_vector(R):
    angle = np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))
    if angle < 1e-12:
        return np.zeros(3)
    return angle / (2 * np.sin(angle)) * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_jacobian_equals_finite_differences(seed):
    """Central differences of fk (position and rotation) match the Jacobian columns to 1e-7."""
    arm = BaxterArm("right")
    q = _random_q(np.random.default_rng(seed))
    J = arm.jacobian(q)
    h = 1e-6
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = h
        Xp, Xm = arm.fk(q + dq), arm.fk(q - dq)
        np.testing.assert_allclose((Xp[:3, 3] - Xm[:3, 3]) / (2 * h), J[:3, i], atol=1e-7)
        omega = _rotation_vector(Xp[:3, :3] @ Xm[:3, :3].T) / (2 * h)
        np.testing.assert_allclose(omega, J[3:, i], atol=1e-7)


def test_dh_transform_matches_eq_3_2():
    """dh_transform reproduces the printed ^1T_2 of eq. 3.2 (alpha = -90 deg, a = d1)."""
    theta = 0.3
    T = dh_transform(spec.D1, -np.pi / 2, 0.0, theta)
    expected = np.array(
        [
            [np.cos(theta), -np.sin(theta), 0, spec.D1],
            [0, 0, 1, 0],
            [-np.sin(theta), -np.cos(theta), 0, 0],
            [0, 0, 0, 1],
        ]
    )
    np.testing.assert_allclose(T, expected, atol=1e-15)


def test_orientation_error_small_rotation_is_rotation_vector():
    """For a small rotation about a fixed axis, eq. 3.7 gives angle * axis (to second order)."""
    axis = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    angle = 1e-3
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    R_d = np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K
    np.testing.assert_allclose(orientation_error(np.eye(3), R_d), angle * axis, atol=1e-9)
    assert np.linalg.norm(orientation_error(R_d, R_d)) < 1e-15


def test_orientation_error_large_rotation_closed_form():
    """Eq. 3.7 for a rotation by a about an axis k has magnitude sin(a) along k."""
    a = 2.0
    R_d = np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])
    np.testing.assert_allclose(orientation_error(np.eye(3), R_d), [0, 0, np.sin(a)], atol=1e-15)


def test_end_effector_frame_jacobian():
    """Eq. 3.39: the end-effector-frame Jacobian maps qdot to the tool's twist expressed in its own axes."""
    arm = BaxterArm("left")
    q = _random_q(np.random.default_rng(5))
    X, J = arm.fk_and_jacobian(q)
    qdot = np.random.default_rng(6).normal(size=7)
    np.testing.assert_allclose(
        arm.jacobian_in_tool_frame(q) @ qdot,
        np.concatenate([X[:3, :3].T @ (J[:3] @ qdot), X[:3, :3].T @ (J[3:] @ qdot)]),
    )
    np.testing.assert_allclose(jacobian_in_end_effector_frame(J, np.eye(3)), J)


def test_bad_inputs_raise():
    """Unknown sides and tools, wrong shapes and NaN joint angles raise clear errors."""
    with pytest.raises(ConfigurationError, match="side"):
        BaxterArm("middle")
    with pytest.raises(ConfigurationError, match="tool"):
        BaxterArm("right", tool="elbow")
    arm = BaxterArm("right")
    with pytest.raises(CommandError, match="7 joint"):
        arm.fk(np.zeros(6))
    with pytest.raises(CommandError, match="finite"):
        arm.jacobian([0, 0, np.nan, 0, 0, 0, 0])


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from(["right", "left"]), st.sampled_from(["hand", "gripper"]))
def test_fast_chain_equals_matrix_chain(seed, side, tool):
    """The scalar chain behind fk/fk_and_jacobian equals the product of eq. 3.1 matrices to 1e-14."""
    arm = BaxterArm(side, tool=tool)
    q = _random_q(np.random.default_rng(seed))
    frames = arm.frames_in_arm0(q)
    np.testing.assert_allclose(arm.fk_in_arm0(q), frames[6], atol=1e-14)
    _, _, axes, origins = arm._chain(q)
    np.testing.assert_allclose(axes, frames[:, :3, 2], atol=1e-14)
    np.testing.assert_allclose(origins, frames[:, :3, 3], atol=1e-14)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_quaternion_round_trip_matches_drake(seed):
    """Our quaternion conversions agree with Drake's RotationMatrix (up to sign) and round-trip."""
    from pydrake.math import RotationMatrix

    from drake_baxter.numerics.kinematics import pose_from_vector, pose_to_vector, quaternion_from_rotation

    X = BaxterArm("right").fk(_random_q(np.random.default_rng(seed)))
    q = quaternion_from_rotation(X[:3, :3])
    drake = RotationMatrix(X[:3, :3]).ToQuaternion().wxyz()
    np.testing.assert_allclose(q, drake if np.dot(q, drake) > 0 else -drake, atol=1e-12)
    np.testing.assert_allclose(pose_from_vector(pose_to_vector(X)), X, atol=1e-12)
