"""The modern baseline planner: Drake's DifferentialInverseKinematicsIntegrator (a C++ QP per tick).

``TwistTarget`` turns the operator's twist stream into the desired end-effector
pose with the same rules as ForecastWLNDiffIK (twist integration, stale-command
stop, NaN rejection, anti-windup against the commanded pose), and Drake's
integrator solves for the joint positions with position and velocity limits.
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.multibody.inverse_kinematics import (
    DifferentialInverseKinematicsIntegrator,
    DifferentialInverseKinematicsParameters,
)
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import LeafSystem

from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.kinematics import BaxterArm, pose_from_vector, pose_to_vector
from drake_baxter.numerics.planner import PlannerSettings, follow_operator
from drake_baxter.robot.baxter_spec import ArmLimits
from drake_baxter.robot.model import X_BaseMount, models_dir

__all__ = ["TwistTarget", "arm_plant", "make_drake_diff_ik"]


class TwistTarget(LeafSystem):
    """The desired tool pose from the operator's twist, at the planner's rate.

    .. pydrake_system::

        name: TwistTarget
        input_ports:
        - twist_command
        - command_stamp
        - q_command
        output_ports:
        - X_WE_desired
        - target_pose
        - rejected_commands

    ``q_command`` (7) is the planner's own last command (the integrator's
    output): the target is clamped to within ``max_lead`` of its pose and,
    when the command is stale, re-anchored to it.
    """

    def __init__(
        self,
        side: str,
        q0,
        *,
        rate_hz: float,
        tool: str,
        control_frame: str,
        command_timeout_s: float,
        max_lead_m: float,
        max_lead_rad: float,
    ):
        super().__init__()
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ConfigurationError(f"TwistTarget rate_hz must be finite and > 0, got {rate_hz!r}")
        self._arm = BaxterArm(side, tool=tool)
        self._period = 1.0 / rate_hz
        # The same target rule as ForecastWLNDiffIK (twist integration, anti-windup lead).
        self._follow = PlannerSettings(control_frame=control_frame, max_lead_m=max_lead_m, max_lead_rad=max_lead_rad)
        self._timeout = command_timeout_s
        self._twist_port = self.DeclareVectorInputPort("twist_command", 6)
        self._stamp_port = self.DeclareVectorInputPort("command_stamp", 1)
        self._q_port = self.DeclareVectorInputPort("q_command", 7)
        self._target = self.DeclareDiscreteState(pose_to_vector(self._arm.fk(np.asarray(q0, dtype=float))))
        self._rejected = self.DeclareDiscreteState(1)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        self.DeclareStateOutputPort("target_pose", self._target)
        self.DeclareStateOutputPort("rejected_commands", self._rejected)
        self.DeclareAbstractOutputPort(
            "X_WE_desired",
            lambda: AbstractValue.Make(RigidTransform()),
            self._calc_pose,
            prerequisites_of_calc={self.discrete_state_ticket(self._target)},
        )

    def _update(self, context, discrete_state):
        twist = self._twist_port.Eval(context)
        if not np.all(np.isfinite(twist)):
            rejected = discrete_state.get_mutable_vector(self._rejected)
            rejected.SetAtIndex(0, rejected.GetAtIndex(0) + 1.0)
            return
        X_command = self._arm.fk(self._q_port.Eval(context))
        if not (context.get_time() - self._stamp_port.Eval(context)[0] <= self._timeout):
            X_target = X_command  # stale: stop where the command is
        else:
            X_previous = pose_from_vector(context.get_discrete_state(self._target).get_value())
            X_target = follow_operator(X_previous, twist, self._period, X_command, self._follow)
        discrete_state.get_mutable_vector(self._target).SetFromVector(pose_to_vector(X_target))

    def _calc_pose(self, context, value: AbstractValue):
        value.set_value(RigidTransform(pose_from_vector(context.get_discrete_state(self._target).get_value())))


def arm_plant(side: str) -> MultibodyPlant:
    """A plant of one arm alone (7 positions), its mount welded where it sits on the base (= world)."""
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModels(str(models_dir() / f"baxter_{side}_arm.urdf"))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName(f"{side}_arm_mount"), X_BaseMount(side))
    plant.Finalize()
    return plant


def make_drake_diff_ik(
    side: str, q0, limits: ArmLimits, *, rate_hz: float, tool: str
) -> DifferentialInverseKinematicsIntegrator:
    """Drake's integrator for one arm with Baxter's position and velocity limits, centred on q0.

    (The binding keeps the arm plant alive as long as the integrator.)
    """
    plant = arm_plant(side)
    parameters = DifferentialInverseKinematicsParameters(7, 7)
    parameters.set_joint_position_limits((limits.lower, limits.upper))
    parameters.set_joint_velocity_limits((-limits.velocity, limits.velocity))
    parameters.set_nominal_joint_position(np.asarray(q0, dtype=float))
    robot_context = plant.CreateDefaultContext()
    plant.SetPositions(robot_context, np.asarray(q0, dtype=float))
    integrator = DifferentialInverseKinematicsIntegrator(
        plant,
        plant.GetFrameByName(f"{side}_{tool}"),
        1.0 / rate_hz,
        parameters,
        robot_context,
        log_only_when_result_state_changes=True,
    )
    return integrator
