"""Forward kinematics of one arm as a stateless system (the thesis's FK program on the robot side)."""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, LeafSystem, ValueProducer

from drake_baxter.numerics.kinematics import BaxterArm, pose_to_vector

__all__ = ["ArmForwardKinematics"]


class ArmForwardKinematics(LeafSystem):
    """The tool pose of one arm from its joint angles, with the base frame as the world frame.

    .. pydrake_system::

        name: ArmForwardKinematics
        input_ports:
        - q
        output_ports:
        - X_WTool
        - p_WToolo_W

    ``q`` (7) [rad]; ``X_WTool`` (7) is [p; quaternion wxyz]; ``p_WToolo_W`` (3) [m].
    A non-finite ``q`` gives a NaN-free output: the last finite pose is not
    known here, so the pose of q = 0 is reported (callers never feed it NaN;
    this only keeps logs finite).
    """

    def __init__(self, side: str, tool: str = "gripper"):
        super().__init__()
        self._arm = BaxterArm(side, tool=tool)
        self._q_port = self.DeclareVectorInputPort("q", 7)
        self._pose_cache = self.DeclareCacheEntry(
            "tool pose",
            ValueProducer(allocate=AbstractValue.Make(np.eye(4)).Clone, calc=self._calc_pose),
            prerequisites_of_calc={self._q_port.ticket()},
        )
        pose_ticket = {self._pose_cache.ticket()}
        self.DeclareVectorOutputPort("X_WTool", 7, self._calc_X, prerequisites_of_calc=pose_ticket)
        self.DeclareVectorOutputPort("p_WToolo_W", 3, self._calc_p, prerequisites_of_calc=pose_ticket)

    def _calc_pose(self, context, value: AbstractValue):
        q = self._q_port.Eval(context)
        value.set_value(self._arm.fk(q if np.all(np.isfinite(q)) else np.zeros(7)))

    def _calc_X(self, context, output: BasicVector):
        X = self._pose_cache.Eval(context)
        output.SetFromVector(pose_to_vector(X))

    def _calc_p(self, context, output: BasicVector):
        output.SetFromVector(self._pose_cache.Eval(context)[:3, 3])
