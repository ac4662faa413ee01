"""Baxter's own safety in the robot station: self-collision avoidance, contact safety, the speed governor.

Wired between each arm's SafetySaturation and the plant's desired-state input:
SafetySaturation -> SelfCollisionAvoidance (one for both arms, ``safety.collision_avoidance``) ->
ContactSafety (per arm, ``safety.contact_safety``) ->
JointSpeedGovernor (per arm, ``safety.speed_governor``) -> the plant's PD. Exports, per driven arm,
``{side}.suppress_collision_avoidance`` (input, 1; above 0.5 suppresses, unconnected: the
scenario's setting), ``{side}.avoidance_state`` (output, AVOIDANCE_STATE_FIELDS),
``{side}.collision_objects`` (output, tuple of body names), ``self_collision.closest_pair`` (output,
CLOSEST_PAIR_FIELDS, with the avoidance on) and ``{side}.servo_reference`` (output, 14:
what the PD is sent), ``{side}.suppress_contact_safety`` (input, 1, as the avoidance's),
``{side}.collision_detection_state`` (output, DETECTION_STATE_FIELDS) and ``{side}.external_torque``
(output, 7: the momentum observer's estimate [N m]; zeros with contact safety off).
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.collision_geometry import self_collision_pairs
from drake_baxter.scenario import Scenario
from drake_baxter.systems.contact_safety import DETECTION_STATE_FIELDS, ArmsMomentumTerms, ContactSafety
from drake_baxter.systems.joint_speed_governor import (
    JointSpeedBarrier,
    JointSpeedGovernor,
)
from drake_baxter.systems.self_collision_avoidance import (
    AVOIDANCE_STATE_FIELDS,
    NOT_MEASURED_M,
    SelfCollisionAvoidance,
)

__all__ = ["APPROACH_SERVO_TIME_CONSTANTS", "GOVERNOR_ACCELERATION_RAD_S2", "add_robot_safety"]

#: The governor's acceleration bound per joint [rad/s^2] (ours: a joint reaches its speed limit in
#: 4 servo time constants, 1/25 s each, so the PD never lags the ramp by more than it can recover).
GOVERNOR_ACCELERATION_RAD_S2 = spec.arm_limits().velocity * spec.SERVO_BANDWIDTH_RAD_S / 4.0


#: The avoidance's approach time constant, in servo time constants (ours: the PD, critically damped,
#: follows an exponential approach that slow with a lag well under the margin).
APPROACH_SERVO_TIME_CONSTANTS = 4.0


#: The speed barrier brakes a joint above this fraction of its limit, removing this fraction of the
#: excess per plant step (through the arm's mass matrix); the governor's reference runs at most at that fraction,
#: leaving the servo's tracking overshoot the rest (ours: onset in {0.9, 0.95} and gain in
#: {0.25, 0.3, 0.5, 1, 1.5} tried on a step command of four joints, this pair overshot least).
BARRIER_ONSET = 0.9
BARRIER_GAIN_FRACTION = 0.5


def _add_contact_safety(
    builder: DiagramBuilder, scenario: Scenario, plant, instances, side: str, q0, desired_port, momentum
):
    """One arm's ContactSafety after ``desired_port`` (``momentum``: the ArmsMomentumTerms the arms
    share); exports its state, residual and suppress input. Returns its desired-state output."""
    safety = scenario.safety
    contact = builder.AddNamedSystem(
        f"{side}.contact_safety",
        ContactSafety(
            plant,
            instances,
            side,
            q0,
            spec.arm_limits(),
            time_step=plant.time_step(),
            gain=safety.observer_gain_per_s,
            threshold=safety.impact_threshold_Nm,
            hold_s=safety.impact_hold_s,
            return_acceleration=GOVERNOR_ACCELERATION_RAD_S2,
            suppressed=getattr(safety, f"suppress_contact_{side}"),
            momentum=momentum,
        ),
    )
    builder.Connect(desired_port, contact.GetInputPort("desired_state_in"))
    builder.Connect(plant.get_state_output_port(), contact.GetInputPort("plant_state"))
    builder.Connect(plant.get_net_actuation_output_port(instances.arms[side]), contact.GetInputPort("actuation"))
    builder.ExportInput(contact.GetInputPort("suppress_contact_safety"), f"{side}.suppress_contact_safety")
    builder.ExportOutput(contact.GetOutputPort("collision_detection_state"), f"{side}.collision_detection_state")
    builder.ExportOutput(contact.GetOutputPort("external_torque"), f"{side}.external_torque")
    return contact.GetOutputPort("desired_state")


def add_robot_safety(
    builder: DiagramBuilder, scenario: Scenario, plant, scene_graph, instances, desired: dict, timing
) -> None:
    """Connects each driven arm's command-rate desired state (``desired[side]``, an output port)
    through the safety systems to the plant, and exports their ports."""
    safety, limits = scenario.safety, spec.arm_limits()
    q0 = {arm.side: np.asarray(arm.q0, dtype=float) for arm in scenario.arms}
    ports = dict(desired)
    if safety.collision_avoidance:
        suppressed = tuple(side for side in spec.SIDES if getattr(safety, f"suppress_{side}"))
        avoidance = builder.AddNamedSystem(
            "self_collision_avoidance",
            SelfCollisionAvoidance(
                plant,
                scene_graph.model_inspector(),
                self_collision_pairs(
                    plant, scene_graph.model_inspector(), safety.exclude_links, body=safety.check_body
                ),
                q0,
                limits,
                rate_hz=scenario.robot.command_rate_hz,
                offset_s=timing.safety_offset_s,
                time_step=plant.time_step(),
                margin_m=safety.margin_m,
                influence_m=safety.influence_m,
                approach_time_s=APPROACH_SERVO_TIME_CONSTANTS / scenario.robot.servo_bandwidth_rad_s,
                suppressed=suppressed,
            ),
        )
        builder.Connect(scene_graph.get_query_output_port(), avoidance.GetInputPort("query_object"))
        builder.Connect(plant.get_state_output_port(), avoidance.GetInputPort("plant_state"))
        builder.ExportOutput(avoidance.GetOutputPort("closest_pair"), "self_collision.closest_pair")
        for side in q0:
            builder.Connect(desired[side], avoidance.GetInputPort(f"{side}.desired_state_in"))
            builder.ExportInput(
                avoidance.GetInputPort(f"{side}.suppress_collision_avoidance"), f"{side}.suppress_collision_avoidance"
            )
            ports[side] = avoidance.GetOutputPort(f"{side}.desired_state")
            builder.ExportOutput(avoidance.GetOutputPort(f"{side}.avoidance_state"), f"{side}.avoidance_state")
            builder.ExportOutput(avoidance.GetOutputPort(f"{side}.collision_objects"), f"{side}.collision_objects")
    else:
        for side in q0:  # the same ports, reporting nothing
            off = builder.AddNamedSystem(
                f"{side}.avoidance_off", ConstantVectorSource(np.array([0.0, 0.0, NOT_MEASURED_M, 0.0, 0.0]))
            )
            assert off.get_output_port().size() == len(AVOIDANCE_STATE_FIELDS)
            builder.ExportOutput(off.get_output_port(), f"{side}.avoidance_state")
    momentum = ArmsMomentumTerms(plant)  # the arms' observers sample one state: its terms computed once
    for side, q0_side in q0.items():
        if safety.contact_safety:
            ports[side] = _add_contact_safety(builder, scenario, plant, instances, side, q0_side, ports[side], momentum)
        else:  # the same ports, reporting nothing
            builder.ExportOutput(
                builder.AddNamedSystem(
                    f"{side}.contact_safety_off", ConstantVectorSource(np.zeros(len(DETECTION_STATE_FIELDS)))
                ).get_output_port(),
                f"{side}.collision_detection_state",
            )
            builder.ExportOutput(
                builder.AddNamedSystem(
                    f"{side}.external_torque_off", ConstantVectorSource(np.zeros(7))
                ).get_output_port(),
                f"{side}.external_torque",
            )
        if safety.speed_governor:
            governor = builder.AddNamedSystem(
                f"{side}.speed_governor",
                JointSpeedGovernor(
                    q0_side,
                    limits,
                    time_step=plant.time_step(),
                    acceleration=GOVERNOR_ACCELERATION_RAD_S2,
                    speed_fraction=BARRIER_ONSET,
                ),
            )
            builder.Connect(ports[side], governor.GetInputPort("desired_state_in"))
            ports[side] = governor.GetOutputPort("desired_state")
        if safety.speed_governor:
            barrier = builder.AddNamedSystem(
                f"{side}.speed_barrier",
                JointSpeedBarrier(
                    limits,
                    plant=plant,
                    side=side,
                    time_step=plant.time_step(),
                    onset=BARRIER_ONSET,
                    gain_fraction=BARRIER_GAIN_FRACTION,
                ),
            )
            builder.Connect(plant.get_state_output_port(instances.arms[side]), barrier.GetInputPort("state"))
            builder.Connect(barrier.GetOutputPort("actuation"), plant.get_actuation_input_port(instances.arms[side]))
        builder.Connect(ports[side], plant.get_desired_state_input_port(instances.arms[side]))
        builder.ExportOutput(ports[side], f"{side}.servo_reference")
