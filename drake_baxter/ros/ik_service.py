"""Baxter's IK service, ``ExternalTools/{side}/PositionKinematicsNode/IKService`` (baxter_core_msgs/SolvePositionIK),
answered by our solver.

For each ``pose_stamp[i]`` (frame ``base``, or empty, meaning base; the ``{side}_gripper`` frame's
pose, as the SDK's ik_service_client.py asks) the answer's ``joints[i]`` holds the arm's seven
joint names and angles, ``isValid[i]`` whether they meet the pose (within
:data:`~drake_baxter.numerics.position_ik.TOLERANCE_M` and ``TOLERANCE_RAD``, inside the joint
limits) and ``result_type[i]`` the seed that gave it: SEED_USER (``seed_angles[i]``, picked by
name), SEED_CURRENT (the arm's current angles), SEED_NS_MAP (ours: the SDK's neutral pose,
limb.py move_to_neutral), or RESULT_INVALID. ``seed_mode`` SEED_AUTO tries them in that order
until one is valid; any other mode tries only that one. An invalid pose (another frame, a
non-finite number, a zero quaternion) or seed is answered invalid and counted in ``rejects``. The
angles of an invalid answer are the solver's last iterate (ours).
"""

from __future__ import annotations

import math
import threading

import numpy as np

from drake_baxter.numerics.kinematics import BaxterArm, rotation_from_quaternion
from drake_baxter.numerics.position_ik import solve_position_ik
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.ros.messages import RejectCounter, RosMessageError, pick_joints

__all__ = [
    "NEUTRAL_POSE",
    "SEED_AUTO",
    "SEED_CURRENT",
    "SEED_NS_MAP",
    "SEED_USER",
    "IkService",
    "ik_service_name",
    "target_pose",
]

SEED_AUTO, SEED_USER, SEED_CURRENT, SEED_NS_MAP = 0, 1, 2, 3
RESULT_INVALID = 0
#: The SDK's neutral pose (limb.py, move_to_neutral) [rad], our null-space seed.
NEUTRAL_POSE = np.array([0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0])


def ik_service_name(side: str) -> str:
    return f"ExternalTools/{spec.check_side(side)}/PositionKinematicsNode/IKService"


def target_pose(pose_stamped) -> np.ndarray:
    """X_BaseGripper (4x4) of a geometry_msgs/PoseStamped in base; RosMessageError otherwise."""
    frame = pose_stamped.header.frame_id.lstrip("/")
    if frame not in ("", "base"):
        raise RosMessageError("bad_frame", f"poses must be in frame 'base', got {pose_stamped.header.frame_id!r}")
    p, o = pose_stamped.pose.position, pose_stamped.pose.orientation
    values = [p.x, p.y, p.z, o.w, o.x, o.y, o.z]
    if not all(math.isfinite(value) for value in values):
        raise RosMessageError("non_finite", f"the pose must be finite, got {values}")
    if np.linalg.norm(values[3:]) < 1e-6:
        raise RosMessageError("bad_value", "the pose's quaternion is zero")
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = rotation_from_quaternion(np.array(values[3:])), values[:3]
    return X


class IkService(RejectCounter):
    """One arm's SolvePositionIK handler (``__call__(request) -> response``); ``current()`` gives the
    arm's angles now [rad]; ``response_class`` is SolvePositionIKResponse, ``joint_state`` builds a
    sensor_msgs/JointState."""

    def __init__(self, side: str, current, response_class, joint_state):
        super().__init__()
        self.side = spec.check_side(side)
        self._arm = BaxterArm(self.side, tool="gripper")
        self._names = spec.arm_joint_names(self.side)
        self._current, self._response, self._joint_state = current, response_class, joint_state
        self._lock = threading.Lock()

    def warm_up(self, q) -> None:
        """Solves once (FK(q) from the neutral pose), so the first request is not the one that waits for
        the compiled kernels."""
        solve_position_ik(self._arm, self._arm.fk(np.asarray(q, float)), NEUTRAL_POSE)

    def _seeds(self, request, index: int) -> list[tuple[int, np.ndarray]]:
        mode = request.seed_mode
        if mode not in (SEED_AUTO, SEED_USER, SEED_CURRENT, SEED_NS_MAP):
            raise RosMessageError("bad_mode", f"seed_mode must be 0 to 3, got {mode}")
        seeds = []
        if mode in (SEED_AUTO, SEED_USER) and index < len(request.seed_angles) and request.seed_angles[index].name:
            seed = request.seed_angles[index]
            seeds.append((SEED_USER, pick_joints(seed.name, list(seed.position), self.side, "IK seed")))
        elif mode == SEED_USER:
            raise RosMessageError("bad_names", f"seed_mode SEED_USER without seed_angles[{index}]")
        if mode in (SEED_AUTO, SEED_CURRENT):
            seeds.append((SEED_CURRENT, np.asarray(self._current(), float)))
        if mode in (SEED_AUTO, SEED_NS_MAP):
            seeds.append((SEED_NS_MAP, NEUTRAL_POSE))
        return seeds

    def _solve(self, request, index: int) -> tuple[np.ndarray, int]:
        X = target_pose(request.pose_stamp[index])
        q = NEUTRAL_POSE
        for seed_type, seed in self._seeds(request, index):
            result = solve_position_ik(self._arm, X, seed)
            if result.valid:
                return result.q, seed_type
            q = result.q
        return q, RESULT_INVALID

    def __call__(self, request):
        joints, valid, types = [], [], []
        with self._lock:
            for index in range(len(request.pose_stamp)):
                answer = self._guard(lambda r, i=index: self._solve(r, i), request)
                q, seed_type = answer if answer is not None else (np.zeros(7), RESULT_INVALID)
                joints.append(self._joint_state(list(self._names), [float(value) for value in q]))
                valid.append(seed_type != RESULT_INVALID)
                types.append(seed_type)
        return self._response(joints=joints, isValid=valid, result_type=bytes(types))
