"""The thesis's motion planner as a sampled Drake system: forecast weighted least-norm differential IK."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import LeafSystem

from drake_baxter.baxter_spec import ArmLimits
from drake_baxter.errors import ConfigurationError
from drake_baxter.kinematics import BaxterArm, pose_from_vector, pose_to_vector
from drake_baxter.planner import (JOINT_FEEDBACK, PlannerSettings, follow_operator, ik_step, planner_tick,
                                  reference_angles)
from drake_baxter.redundancy import METHODS, RateResolver
from drake_baxter.validation import is_whole_multiple

__all__ = ["ForecastWLNDiffIK", "DIAGNOSTICS_SIZE"]

#: Diagnostics output: [w, k, W^-1 diagonal (7, 0 = frozen joint), condition codes (7)].
DIAGNOSTICS_SIZE = 16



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

    By default every tick advances the target and takes one IK step. With
    ``solve_rate_hz`` the target still follows the twist at ``rate_hz``, but the
    IK step (the costly part) runs at ``solve_rate_hz`` with phase
    ``solve_offset_s``: the diagram phases it to finish just before the command
    link sends, so the robot gets a command as fresh as with a step every tick.
    """

    def __init__(self, side: str, q0, limits: ArmLimits, *, rate_hz: float, settings: PlannerSettings,
                 tool: str = "gripper", command_timeout_s: float = 0.2, solve_rate_hz: float | None = None,
                 solve_offset_s: float = 0.0):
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
        self._resolver = RateResolver(limits, settings.method, settings.params)
        self._period = 1.0 / rate_hz
        self._timeout = command_timeout_s
        if solve_rate_hz is not None:
            if not (np.isfinite(solve_rate_hz) and solve_rate_hz > 0 and is_whole_multiple(rate_hz, solve_rate_hz)):
                raise ConfigurationError(f"ForecastWLNDiffIK solve_rate_hz must divide rate_hz = {rate_hz}, "
                                         f"got {solve_rate_hz!r}")
            if not (np.isfinite(solve_offset_s) and 0.0 <= solve_offset_s < 1.0 / solve_rate_hz):
                raise ConfigurationError(
                    f"ForecastWLNDiffIK solve_offset_s must be in [0, 1/solve_rate_hz), got {solve_offset_s!r}")
        self._solve_period = None if solve_rate_hz is None else 1.0 / solve_rate_hz

        self._twist_port = self.DeclareVectorInputPort("twist_command", 6)
        self._stamp_port = self.DeclareVectorInputPort("command_stamp", 1)
        self._q_measured_port = self.DeclareVectorInputPort("q_measured", 7)

        # One discrete state group per output, so that outputs (and logging them) cost no Python.
        diagnostics0 = np.zeros(DIAGNOSTICS_SIZE)
        diagnostics0[2:9] = 1.0
        self._q_command = self.DeclareDiscreteState(q0)
        self._q_prev = self.DeclareDiscreteState(q0)
        self._target = self.DeclareDiscreteState(pose_to_vector(self._arm.fk(q0)))
        self._diagnostics = self.DeclareDiscreteState(diagnostics0)
        self._rejected = self.DeclareDiscreteState(1)
        if self._solve_period is None:
            self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._update)
        else:
            self.DeclarePeriodicDiscreteUpdateEvent(self._period, 0.0, self._follow)
            self.DeclarePeriodicDiscreteUpdateEvent(self._solve_period, solve_offset_s, self._solve)
        self.DeclareStateOutputPort("q_command", self._q_command)
        self.DeclareStateOutputPort("target_pose", self._target)
        self.DeclareStateOutputPort("diagnostics", self._diagnostics)
        self.DeclareStateOutputPort("rejected_commands", self._rejected)

    @property
    def period(self) -> float:
        """Planner period [s]."""
        return self._period

    @property
    def arm(self) -> BaxterArm:
        """The arm kinematics (and tool frame) the planner controls."""
        return self._arm

    def _inputs(self, context, discrete_state):
        """(twist, q_measured, q_command, reference, fresh), or None for a rejected (NaN) twist."""
        twist = self._twist_port.Eval(context)
        q_command = context.get_discrete_state(self._q_command).get_value()
        if not np.all(np.isfinite(twist)):
            rejected = discrete_state.get_mutable_vector(self._rejected)
            rejected.SetAtIndex(0, rejected.GetAtIndex(0) + 1.0)
            return None  # hold: the command and target stay as they were
        q_measured = self._q_measured_port.Eval(context)
        if not np.all(np.isfinite(q_measured)):
            q_measured = q_command  # never let a broken measurement into the solve
        fresh = context.get_time() - self._stamp_port.Eval(context)[0] <= self._timeout
        return twist, q_measured, q_command, reference_angles(self._settings, q_command, q_measured), fresh

    def _update(self, context, discrete_state):
        """Every tick: the target follows the twist and one IK step is taken."""
        inputs = self._inputs(context, discrete_state)
        if inputs is None:
            return
        twist, q_measured, q_command, reference, fresh = inputs
        q_prev = context.get_discrete_state(self._q_prev).get_value().copy()
        discrete_state.get_mutable_vector(self._q_prev).SetFromVector(reference)
        if not fresh:
            # Stale command: hold the command and re-anchor the target where we are,
            # so nothing is made up when commands resume.
            discrete_state.get_mutable_vector(self._target).SetFromVector(pose_to_vector(self._arm.fk(reference)))
            return
        tick = planner_tick(self._arm, self._limits, self._settings, q_command=q_command,
                            q_measured=q_measured, q_prev_reference=q_prev,
                            X_target=pose_from_vector(context.get_discrete_state(self._target).get_value()),
                            twist=twist, dt=self._period, resolver=self._resolver)
        self._write_step(discrete_state, tick)

    def _follow(self, context, discrete_state):
        """Split mode, every tick: the target follows the twist (or re-anchors when stale)."""
        inputs = self._inputs(context, discrete_state)
        if inputs is None:
            return
        twist, _, _, reference, fresh = inputs
        X_ref = self._arm.fk(reference)
        X_target = pose_from_vector(context.get_discrete_state(self._target).get_value())
        X_next = follow_operator(X_target, twist, self._period, X_ref, self._settings) if fresh else X_ref
        discrete_state.get_mutable_vector(self._target).SetFromVector(pose_to_vector(X_next))

    def _solve(self, context, discrete_state):
        """Split mode, at the solve rate: one IK step towards the current target."""
        inputs = self._inputs(context, discrete_state)
        if inputs is None or not inputs[4]:
            return
        _, q_measured, q_command, reference, _ = inputs
        q_prev = context.get_discrete_state(self._q_prev).get_value().copy()
        discrete_state.get_mutable_vector(self._q_prev).SetFromVector(reference)
        tick = ik_step(self._arm, self._limits, self._settings, q_command=q_command, q_measured=q_measured,
                       q_prev_reference=q_prev,
                       X_target=pose_from_vector(context.get_discrete_state(self._target).get_value()),
                       dt=self._solve_period, resolver=self._resolver)
        self._write_step(discrete_state, tick, write_target=False)

    def _write_step(self, discrete_state, tick, write_target: bool = True):
        discrete_state.get_mutable_vector(self._q_command).SetFromVector(tick.q_command)
        if write_target:
            discrete_state.get_mutable_vector(self._target).SetFromVector(pose_to_vector(tick.X_target))
        weights = tick.solution.weights
        discrete_state.get_mutable_vector(self._diagnostics).SetFromVector(np.concatenate([
            [tick.solution.w, tick.solution.k], np.where(np.isinf(weights), 0.0, 1.0 / weights),
            tick.solution.conditions]))
