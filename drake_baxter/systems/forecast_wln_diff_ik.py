"""The thesis's motion planner as a sampled Drake system: forecast weighted least-norm differential IK."""

from __future__ import annotations

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.math import RotationMatrix
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_baxter.baxter_spec import ArmLimits
from drake_baxter.errors import ConfigurationError
from drake_baxter.kinematics import BaxterArm
from drake_baxter.planner import JOINT_FEEDBACK, PlannerSettings, planner_tick
from drake_baxter.redundancy import METHODS

__all__ = ["ForecastWLNDiffIK", "DIAGNOSTICS_SIZE"]

#: Diagnostics output: [w, k, W^-1 diagonal (7, 0 = frozen joint), condition codes (7)].
DIAGNOSTICS_SIZE = 16

# Discrete state layout.
_Q_CMD, _Q_PREV, _P_TARGET, _QUAT_TARGET, _DIAG, _REJECTED = (
    slice(0, 7), slice(7, 14), slice(14, 17), slice(17, 21), slice(21, 37), 37)
_STATE_SIZE = 38


def _pose_from_state(x: np.ndarray) -> np.ndarray:
    X = np.eye(4)
    X[:3, 3] = x[_P_TARGET]
    X[:3, :3] = RotationMatrix(Quaternion(x[_QUAT_TARGET] / np.linalg.norm(x[_QUAT_TARGET]))).matrix()
    return X


class ForecastWLNDiffIK(LeafSystem):
    """Joint-position commands for one arm from the operator's twist, at the planner's own rate.

    .. pydrake_system::

        name: ForecastWLNDiffIK
        input_ports:
        - twist_command
        - command_stamp
        - q_measured
        output_ports:
        - q_command
        - target_pose
        - diagnostics
        - rejected_commands

    ``twist_command`` (6) is [v; w] [m/s, rad/s] in the control frame;
    ``command_stamp`` (1) the time it was sampled [s]: a command older than
    ``command_timeout_s`` is stale and stops the arm (the target is re-anchored
    to the reference pose, so nothing is made up afterwards). ``q_measured``
    (7) [rad] are the angles delivered by the link. A non-finite twist is
    rejected (counted in ``rejected_commands``) and the arm holds. Outputs:
    ``q_command`` (7) [rad]; ``target_pose`` (7) [p; quaternion wxyz] of the
    tool in base; ``diagnostics`` (16) = [w, k, W^-1 diagonal, condition codes].
    """

    def __init__(self, side: str, q0, limits: ArmLimits, *, rate_hz: float, settings: PlannerSettings,
                 tool: str = "gripper", command_timeout_s: float = 0.2):
        super().__init__()
        if not (np.isfinite(rate_hz) and rate_hz > 0):
            raise ConfigurationError(f"ForecastWLNDiffIK rate_hz must be finite and > 0, got {rate_hz!r}")
        if not (np.isfinite(command_timeout_s) and command_timeout_s > 0):
            raise ConfigurationError(
                f"ForecastWLNDiffIK command_timeout_s must be finite and > 0, got {command_timeout_s!r}")
        if settings.method not in METHODS:
            raise ConfigurationError(f"planner method must be one of {METHODS}, got {settings.method!r}")
        if settings.joint_feedback not in JOINT_FEEDBACK:
            raise ConfigurationError(
                f"planner joint_feedback must be one of {JOINT_FEEDBACK}, got {settings.joint_feedback!r}")
        q0 = np.asarray(q0, dtype=float)
        limits.check_within(q0, what="ForecastWLNDiffIK q0")
        self._arm = BaxterArm(side, tool=tool)
        self._limits = limits
        self._settings = settings
        self._period = 1.0 / rate_hz
        self._timeout = command_timeout_s

        self._twist_port = self.DeclareVectorInputPort("twist_command", 6)
        self._stamp_port = self.DeclareVectorInputPort("command_stamp", 1)
        self._q_measured_port = self.DeclareVectorInputPort("q_measured", 7)

        X0 = self._arm.fk(q0)
        x0 = np.zeros(_STATE_SIZE)
        x0[_Q_CMD] = q0
        x0[_Q_PREV] = q0
        x0[_P_TARGET] = X0[:3, 3]
        x0[_QUAT_TARGET] = RotationMatrix(X0[:3, :3]).ToQuaternion().wxyz()
        x0[_DIAG][2:9] = 1.0
        self._state = self.DeclareDiscreteState(x0)
        self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        ticket = {self.discrete_state_ticket(self._state)}
        self.DeclareVectorOutputPort("q_command", 7, self._slice_output(_Q_CMD), prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("target_pose", 7, self._slice_output(slice(14, 21)),
                                     prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("diagnostics", DIAGNOSTICS_SIZE, self._slice_output(_DIAG),
                                     prerequisites_of_calc=ticket)
        self.DeclareVectorOutputPort("rejected_commands", 1, self._slice_output(slice(37, 38)),
                                     prerequisites_of_calc=ticket)

    @property
    def period(self) -> float:
        """Planner period [s]."""
        return self._period

    @property
    def arm(self) -> BaxterArm:
        """The arm kinematics (and tool frame) the planner controls."""
        return self._arm

    def _slice_output(self, part):
        def calc(context, output: BasicVector):
            output.SetFromVector(context.get_discrete_state(self._state).get_value()[part])
        return calc

    @staticmethod
    def _write_target(out: np.ndarray, X_target: np.ndarray) -> None:
        out[_P_TARGET] = X_target[:3, 3]
        out[_QUAT_TARGET] = RotationMatrix(X_target[:3, :3]).ToQuaternion().wxyz()

    def _update(self, context, discrete_state):
        x = context.get_discrete_state(self._state).get_value()
        out = discrete_state.get_mutable_vector(self._state).get_mutable_value()
        twist = self._twist_port.Eval(context)
        q_measured = self._q_measured_port.Eval(context)
        q_command = x[_Q_CMD]
        if not np.all(np.isfinite(twist)):
            out[_REJECTED] = x[_REJECTED] + 1.0
            return  # hold: the command and target stay as they were
        if not np.all(np.isfinite(q_measured)):
            q_measured = q_command  # never let a broken measurement into the solve
        reference = q_measured if self._settings.joint_feedback == "measured" else q_command
        out[_Q_PREV] = reference
        if not (context.get_time() - self._stamp_port.Eval(context)[0] <= self._timeout):
            # Stale command: hold the command and re-anchor the target where we are,
            # so nothing is made up when commands resume.
            self._write_target(out, self._arm.fk(reference))
            return
        tick = planner_tick(self._arm, self._limits, self._settings, q_command=q_command,
                            q_measured=q_measured, q_prev_reference=x[_Q_PREV], X_target=_pose_from_state(x),
                            twist=twist, dt=self._period)
        out[_Q_CMD] = tick.q_command
        self._write_target(out, tick.X_target)
        weights = tick.solution.weights
        out[21] = tick.solution.w
        out[22] = tick.solution.k
        out[23:30] = np.where(np.isinf(weights), 0.0, 1.0 / weights)
        out[30:37] = tick.solution.conditions
