"""OperatorStation: the operator's side of the network, as one Drake Diagram.

Per driven arm, the Phantom Omni (HapticSource, with the arm's stylus) and the motion
planner (ForecastWLNDiffIK, or Drake's DifferentialInverseKinematicsIntegrator behind a
TwistTarget for ``planner.method: drake_qp``), as the thesis's client program (5.2).

Ports, per driven arm (``{side}`` is "right" or "left"):

- inputs ``{side}.q_measured`` (7) [rad], the joint angles that came back over the link
  (read by the "measured" wiring and by the own-command correction), and
  ``{side}.force_W`` (3) [N], the collision force to render;
- outputs ``{side}.q_command`` (7) [rad], ``{side}.target_pose`` (7, [p; quaternion
  wxyz] of the tool in base), ``{side}.diagnostics`` (16, not for drake_qp),
  ``{side}.planner_rejected`` (1), ``{side}.planner_signals`` (31: the planner's
  four outputs stacked, ForecastWLNDiffIK.SIGNALS_LAYOUT, not for drake_qp), and the Omni's
  ``{side}.twist_command`` (6), ``{side}.clutch``, ``{side}.gripper``,
  ``{side}.command_stamp``, ``{side}.haptic_rejected`` (1 each) and
  ``{side}.rendered_force`` (3, in the device frame); with the local wall
  (``collision.render_at: operator``) also ``{side}.received_force_W`` (3): the robot side's force as
  it came back, kept for display and logs while the Omni renders the local one.

The force the Omni renders (``collision.force_side()``): "robot", the ``{side}.force_W`` input; or
"operator", the local wall ``{side}.local_wall`` (a CollisionFeedbackEstimator on the planner's target
position against the scenario's boxes). The local wall is read at every device tick when the planner
updates every tick (``omni.device_model``: the force moves the stylus); a batching planner (a scripted
stylus, which no force moves) is read only at its commits, so that it keeps its batches.

Every output is right whenever it is read: a batching planner takes its pending ticks
when evaluated (ForecastWLNDiffIK).
"""

from __future__ import annotations

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import (
    ConstantValueSource,
    ConstantVectorSource,
    Demultiplexer,
    Multiplexer,
    PassThrough,
)

from drake_baxter.devices.recording import RecordedStylus
from drake_baxter.devices.stylus import ScriptedStylus, Stylus
from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.methods import TELEOP_METHODS, planner_method
from drake_baxter.numerics.planner import FROM_MEASURED, PlannerSettings
from drake_baxter.numerics.redundancy import RedundancyParams
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.scenario import ArmConfig, Scenario, oriented_boxes
from drake_baxter.stations.timing import TimingPlan
from drake_baxter.systems.collision_feedback import CollisionFeedbackEstimator
from drake_baxter.systems.coupled_twist import CoupledTwist
from drake_baxter.systems.drake_diff_ik import TwistTarget, make_drake_diff_ik
from drake_baxter.systems.forecast_wln_diff_ik import (
    BatchedForecastWLNDiffIK,
    ForecastWLNDiffIK,
    ForecastWLNDiffIKBase,
    SplitRateForecastWLNDiffIK,
)
from drake_baxter.systems.haptic_source import (
    BatchedHapticSource,
    HapticSource,
    HapticSourceBase,
    LiveBatchHapticSource,
)
from drake_baxter.systems.omni_device import HandSetpoint, OmniDeviceSource, PortDeviceSource
from drake_baxter.systems.stylus_port import HeldPortStylusSource, PortStylus, PortStylusSource
from drake_baxter.validation import is_whole_multiple

__all__ = ["haptic_source_class", "make_operator_station", "planner_settings", "styluses_of"]


def planner_settings(scenario: Scenario) -> PlannerSettings:
    """The planner tick's settings from the scenario's planner and Omni sections."""
    cfg = scenario.planner
    return PlannerSettings(
        method=cfg.method,
        params=RedundancyParams(k0=cfg.k0, w0=cfg.w0, band=cfg.band_rad),
        joint_feedback=cfg.joint_feedback,
        control_frame=scenario.omni.control_frame,
        correction_rate=cfg.correction_rate,
        max_correction_speed=cfg.max_correction_speed,
        max_lead_m=cfg.max_target_lead_m,
        max_lead_rad=cfg.max_target_lead_rad,
    )


def styluses_of(scenario: Scenario) -> dict[str, Stylus]:
    """Each driven arm's stylus: its script, or the recording it names (the hand's set-point with
    ``omni.device_model``)."""
    styluses = {
        arm.side: (
            RecordedStylus(arm.stylus.recording, arm.side, rate_hz=scenario.omni.rate_hz)
            if arm.stylus.recording
            else ScriptedStylus.from_config(arm.stylus)
        )
        for arm in scenario.arms
    }
    return {side: HandSetpoint(stylus) for side, stylus in styluses.items()} if scenario.omni.device_model else styluses


def haptic_source_class(stylus: Stylus, device_model: bool = False) -> type[HapticSourceBase]:
    """The Omni's source for ``stylus``: a port's (per tick, or in blocks of its held period), the
    device model's (per tick, its tip moved by the force: a port's set-point or a script's), a script's
    (batched), a live stylus's with ``sample_many`` (live batches), else per tick."""
    if isinstance(stylus, PortStylus):
        if device_model:
            return PortDeviceSource
        return PortStylusSource if stylus.held_period_s is None else HeldPortStylusSource
    if device_model:
        return OmniDeviceSource
    if callable(getattr(stylus, "sample_many", None)):
        return LiveBatchHapticSource if getattr(stylus, "live", False) else BatchedHapticSource
    return HapticSource


def _haptic_source(scenario: Scenario, timing: TimingPlan, stylus: Stylus) -> HapticSourceBase:
    omni = scenario.omni
    if omni.device_model and not isinstance(stylus, (HandSetpoint, PortStylus)):
        raise ConfigurationError(
            "omni.device_model moves the scenario's own styluses and a simulated operator's; a live one's "
            "cannot be moved"
        )
    return haptic_source_class(stylus, omni.device_model)(
        stylus,
        rate_hz=omni.rate_hz,
        linear_gain=omni.linear_gain,
        angular_gain=omni.angular_gain,
        max_linear_speed=omni.max_linear_speed,
        max_angular_speed=omni.max_angular_speed,
        R_BD=omni.R_BD(),
        control_frame=omni.control_frame,
        max_force_N=scenario.collision.max_force_N,
        force_rate_hz=_force_rate_hz(scenario, timing),
        frame_ticks=timing.command_frame_ticks,
    )


def _force_rate_hz(scenario: Scenario, timing: TimingPlan) -> float:
    """The Omni's force-update rate: the robot's state rate for the robot path; for the local wall the
    device rate, or a batching planner's commit rate (reading its target between commits would take
    its batches apart, and with a scripted stylus the force moves nothing)."""
    if scenario.collision.force_side() == "robot":
        return timing.force_rate_hz
    if timing.planner_commits is not None:
        period, offset, _ = timing.planner_commits
        if offset == 0.0 and is_whole_multiple(period * scenario.omni.rate_hz, 1.0):
            return 1.0 / period
    return scenario.omni.rate_hz


def _add_local_wall(builder, side: str, scenario: Scenario, target_pose, haptic) -> None:
    """The local wall: the collision force of the planner's target position, into the Omni's force input."""
    cfg = scenario.collision
    position = builder.AddNamedSystem(f"{side}.target_position", Demultiplexer([3, 4]))
    wall = builder.AddNamedSystem(
        f"{side}.local_wall",
        CollisionFeedbackEstimator(
            oriented_boxes(scenario),
            cfg.radius_m,
            cfg.force_model,
            constant_force_N=cfg.constant_force_N,
            stiffness_N_per_m=cfg.stiffness_N_per_m,
            max_force_N=cfg.max_force_N,
        ),
    )
    builder.Connect(target_pose, position.get_input_port())
    builder.Connect(position.get_output_port(0), wall.get_position_input_port())
    builder.Connect(wall.get_force_output_port(), haptic.GetInputPort("force_W"))


def _add_drake_qp_planner(builder, arm: ArmConfig, scenario: Scenario, timing: TimingPlan):
    """Drake's DifferentialInverseKinematicsIntegrator in place of ForecastWLNDiffIK (the baseline).
    Returns (the twist-following system, the q_command port, the q_measured input or None)."""
    side, cfg, q0 = arm.side, scenario.planner, np.asarray(arm.q0, dtype=float)
    target = builder.AddNamedSystem(
        f"{side}.planner",
        TwistTarget(
            side,
            q0,
            rate_hz=timing.planner_rate_hz,
            tool=cfg.tool,
            control_frame=scenario.omni.control_frame,
            command_timeout_s=cfg.command_timeout_s,
            max_lead_m=cfg.max_target_lead_m,
            max_lead_rad=cfg.max_target_lead_rad,
        ),
    )
    integrator = builder.AddNamedSystem(
        f"{side}.drake_diff_ik",
        make_drake_diff_ik(side, q0, spec.arm_limits(), rate_hz=timing.planner_rate_hz, tool=cfg.tool),
    )
    builder.Connect(target.GetOutputPort("X_WE_desired"), integrator.GetInputPort("X_AE_desired"))
    builder.Connect(integrator.GetOutputPort("joint_positions"), target.GetInputPort("q_command"))
    use_state = builder.AddNamedSystem(
        f"{side}.use_robot_state", ConstantValueSource(AbstractValue.Make(cfg.joint_feedback in FROM_MEASURED))
    )
    builder.Connect(use_state.get_output_port(), integrator.GetInputPort("use_robot_state"))
    state = builder.AddNamedSystem(f"{side}.measured_state", Multiplexer([7, 7]))
    zeros = builder.AddNamedSystem(f"{side}.zero_velocity", ConstantVectorSource(np.zeros(7)))
    builder.Connect(zeros.get_output_port(), state.get_input_port(1))
    builder.Connect(state.get_output_port(), integrator.GetInputPort("robot_state"))
    return target, integrator.GetOutputPort("joint_positions"), state.get_input_port(0)


def _planner(arm: ArmConfig, settings: PlannerSettings, cfg, timing: TimingPlan) -> ForecastWLNDiffIKBase:
    """The arm's ForecastWLNDiffIK: in batches (the timing plan's commits), with the IK step at the
    robot's rate (its solve), or every tick."""
    common = dict(
        rate_hz=timing.planner_rate_hz, settings=settings, tool=cfg.tool, command_timeout_s=cfg.command_timeout_s
    )
    q0 = np.asarray(arm.q0, dtype=float)
    if timing.planner_commits is not None:
        period, offset, shift = timing.planner_commits
        return BatchedForecastWLNDiffIK(
            arm.side,
            q0,
            spec.arm_limits(),
            commits=(period, offset),
            commit_shift_s=shift,
            measurement_updates=timing.measurement_updates,
            haptic_rate_hz=timing.haptic_rate_hz,
            frame_ticks=timing.command_frame_ticks,
            **common,
        )
    if timing.solve:
        return SplitRateForecastWLNDiffIK(
            arm.side, q0, spec.arm_limits(), solve_rate_hz=timing.solve[0], solve_offset_s=timing.solve[1], **common
        )
    return ForecastWLNDiffIK(arm.side, q0, spec.arm_limits(), **common)


def _couple(builder, driven: dict, timing: TimingPlan) -> None:
    """Both planners follow the first arm's device as one rigid body (scenario coupled_arms)."""
    sides = list(driven)
    if timing.planner_commits is not None:
        raise ConfigurationError(
            "coupled_arms needs the planner to update every tick (build with planner_batches=False)"
        )
    coupler = builder.AddNamedSystem("coupled_twist", CoupledTwist(sides, timing.planner_rate_hz))
    builder.Connect(driven[sides[0]][0].GetOutputPort("twist_command"), coupler.GetInputPort("twist_command"))
    for side, (_, planner) in driven.items():
        builder.Connect(planner.GetOutputPort("target_pose"), coupler.GetInputPort(f"{side}.target_pose"))
        builder.Connect(coupler.GetOutputPort(f"{side}.twist_command"), planner.GetInputPort("twist_command"))


def make_operator_station(scenario: Scenario, timing: TimingPlan, styluses: dict[str, Stylus] | None = None) -> Diagram:
    """The OperatorStation of ``scenario`` (validated), named "operator". ``styluses`` (side ->
    stylus) replaces the scenario's scripted ones; ``timing`` must have been planned for them."""
    styluses = styluses_of(scenario) if styluses is None else styluses
    builder = DiagramBuilder()
    settings = planner_settings(scenario)
    cfg = scenario.planner
    driven = {}
    for arm in scenario.arms:
        side = arm.side
        haptic = builder.AddNamedSystem(f"{side}.haptic", _haptic_source(scenario, timing, styluses[side]))
        if planner_method(cfg.method, TELEOP_METHODS).drake_integrator:
            planner, q_command, q_measured = _add_drake_qp_planner(builder, arm, scenario, timing)
        else:
            planner = builder.AddNamedSystem(f"{side}.planner", _planner(arm, settings, cfg, timing))
            q_command, q_measured = planner.GetOutputPort("q_command"), planner.GetInputPort("q_measured")
            if timing.planner_commits:
                builder.Connect(haptic.GetOutputPort("command_frame"), planner.GetInputPort("command_frame"))
            builder.ExportOutput(planner.GetOutputPort("diagnostics"), f"{side}.diagnostics")
            builder.ExportOutput(planner.GetOutputPort("signals"), f"{side}.planner_signals")
        if not scenario.coupled_arms:
            builder.Connect(haptic.GetOutputPort("twist_command"), planner.GetInputPort("twist_command"))
        driven[side] = (haptic, planner)
        builder.Connect(haptic.GetOutputPort("command_stamp"), planner.GetInputPort("command_stamp"))
        builder.ExportInput(q_measured, f"{side}.q_measured")
        if scenario.collision.force_side() == "operator":
            _add_local_wall(builder, side, scenario, planner.GetOutputPort("target_pose"), haptic)
            received = builder.AddNamedSystem(f"{side}.received_force", PassThrough(3))
            builder.ExportInput(received.get_input_port(), f"{side}.force_W")
            builder.ExportOutput(received.get_output_port(), f"{side}.received_force_W")
        else:
            builder.ExportInput(haptic.GetInputPort("force_W"), f"{side}.force_W")
        if isinstance(styluses[side], PortStylus):
            builder.ExportInput(haptic.GetInputPort("stylus"), f"{side}.stylus")
        builder.ExportOutput(q_command, f"{side}.q_command")
        builder.ExportOutput(planner.GetOutputPort("target_pose"), f"{side}.target_pose")
        builder.ExportOutput(planner.GetOutputPort("rejected_commands"), f"{side}.planner_rejected")
        for name, port in (
            ("twist_command", "twist_command"),
            ("clutch", "clutch"),
            ("gripper", "gripper"),
            ("command_stamp", "command_stamp"),
            ("haptic_rejected", "rejected_samples"),
            ("rendered_force", "rendered_force"),
        ):
            builder.ExportOutput(haptic.GetOutputPort(port), f"{side}.{name}")
    if scenario.coupled_arms:
        _couple(builder, driven, timing)
    station = builder.Build()
    station.set_name("operator")
    return station
