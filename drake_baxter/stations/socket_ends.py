"""The two ends of a real operator/robot link, as station-shaped Diagrams (issue 12, thesis 5.2).

The in-process NetworkLink (:mod:`drake_baxter.stations.network`) holds both directions of the
simulated link. Over a real socket the operator and the robot are two processes, so the link is
split into its two ends, each a Diagram with the port names of the NetworkLink's side it replaces:

- :func:`make_operator_link_end` ("operator_link"): inputs ``{side}.q_command`` (7) [rad] and
  ``{side}.gripper`` (1, 0 open .. 1 closed); outputs ``{side}.q_measured`` (7) [rad],
  ``{side}.force_W`` (3) [N], ``{side}.distance`` (1) [m], ``{side}.contact`` (1), as they came back
  from the robot;
- :func:`make_robot_link_end` ("robot_link"): inputs ``{side}.q_measured`` (7) [rad] and
  ``{side}.collision_feedback`` (5: force_W [N], distance [m], contact); outputs
  ``{side}.q_command`` (7) [rad], ``{side}.gripper`` (1) and ``{side}.command_age`` (1) [s], as they
  came from the operator (the gripper open until the first command).

The gripper travels in every command frame (its flag set), in the same SocketLink as the joints,
so it is as fresh as they are. A stale command keeps the gripper where it is, as the guard keeps
the arm: :func:`connect_robot_link_end` puts a :class:`GripperHold` before the robot's
``{side}.gripper``, which, while the robot's guard reports ``timed_out``, commands the closure the
gripper is already commanded to (the station's ``gripper_desired_state``: the simulated servo's
target, so the fingers stop and keep their grip; over ROS the last position sent, and the ROS
station sends Baxter's gripper a "stop" as well).

:func:`connect_operator_link_end` and :func:`connect_robot_link_end` wire them to the stations
exactly where :func:`drake_baxter.stations.teleop.connect_stations` wires the NetworkLink. Each end
also has counters and ages for logs: ``{side}.command_lost``, ``{side}.command_rejected``,
``{side}.feedback_delivered``, ``{side}.feedback_rejected``, ``{side}.feedback_age`` (operator) and
``{side}.command_delivered``, ``{side}.command_rejected``, ``{side}.feedback_lost``,
``{side}.feedback_rejected`` (robot), each 1 wide.

Inside, one :class:`~drake_baxter.systems.socket_link.SocketLink` per arm and direction
(``{side}.command_link``, ``{side}.feedback_link``), all on one endpoint (the thesis's single
socket), at the timing plan's schedules:

- commands are sent at the plan's command-link send schedule (the planner rate thinned to the
  ticks the robot will take, as the simulated link does) when that schedule has phase 0, else at
  every planner tick (SocketLink sends at phase 0); they are taken at the robot's command rate;
- feedback is sent at the robot's state rate and taken on the plan's feedback delivery ticks
  (1 us after the nominal tick, as :mod:`drake_baxter.systems.tick_order` orders deliveries), so a
  batching planner sees its measurement change only where it expects to.

Delay, jitter, loss. The network is the delay: the scenario's ``delay_s`` models it in the
simulated link and is not added here. ``loss_probability`` and ``jitter_s`` are injected at the
sending end with the simulated link's seeds (:func:`drake_baxter.stations.network.link_seed`) and
draws, so the same packets are lost. Both ends measure age from *arrival* on their own clock
(``age_reference="arrival"``: two processes have two clocks), which is what Baxter's own command
timeout counts: build the robot station from :func:`socket_robot_scenario`, whose timeout is the
robot's ``command_timeout_s`` itself, with no modelled transport delay added.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from pydrake.systems.framework import BasicVector, Diagram, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import Demultiplexer, Multiplexer

from drake_baxter.network.transport import Endpoint
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.scenario import Scenario, validate
from drake_baxter.stations.network import FEEDBACK_FIELDS, link_seed
from drake_baxter.stations.timing import TimingPlan
from drake_baxter.systems.socket_link import SocketLink
from drake_baxter.systems.tick_order import LINK_SHIFT_S

__all__ = [
    "OPERATOR_END_COUNTERS",
    "ROBOT_END_COUNTERS",
    "GripperHold",
    "add_gripper_hold",
    "command_send_rate_hz",
    "connect_operator_link_end",
    "connect_robot_link_end",
    "held_gripper_command",
    "make_operator_link_end",
    "make_robot_link_end",
    "operator_clock_phase",
    "socket_robot_scenario",
]

#: The operator end's extra outputs ``{side}.{name}`` -> (direction, SocketLink port).
OPERATOR_END_COUNTERS = {
    "command_lost": ("command", "lost_count"),
    "command_rejected": ("command", "rejected_count"),
    "feedback_delivered": ("feedback", "delivered_count"),
    "feedback_rejected": ("feedback", "rejected_count"),
    "feedback_age": ("feedback", "age"),
}
#: The robot end's extra outputs ``{side}.{name}`` -> (direction, SocketLink port).
ROBOT_END_COUNTERS = {
    "command_delivered": ("command", "delivered_count"),
    "command_rejected": ("command", "rejected_count"),
    "feedback_lost": ("feedback", "lost_count"),
    "feedback_rejected": ("feedback", "rejected_count"),
}

_FEEDBACK_SIZE = sum(FEEDBACK_FIELDS.values())


def held_gripper_command(delivered: float, hold: bool, servo_target) -> float:
    """The gripper command (0 open .. 1 closed) the robot's gripper servo is given: the delivered one,
    or while ``hold`` (the guard timed out), or if it is not finite, the closure of the servo's own
    target ``servo_target`` ([q_l, q_r, v_l, v_r] of the fingers, m), so the fingers stay put."""
    if hold or not np.isfinite(delivered):
        return float(np.clip(1.0 - servo_target[0] / spec.FINGER_STROKE, 0.0, 1.0))
    return float(delivered)


class GripperHold(LeafSystem):
    """:func:`held_gripper_command` as a system: inputs ``delivered`` (1), ``hold`` (1, > 0.5 holds),
    ``servo_target`` (4, the GripperServo's ``desired_state``); output ``gripper`` (1). No state: the
    servo target is the servo's state, so holding it is exact."""

    def __init__(self):
        super().__init__()
        self._delivered = self.DeclareVectorInputPort("delivered", 1)
        self._hold = self.DeclareVectorInputPort("hold", 1)
        self._target = self.DeclareVectorInputPort("servo_target", 4)
        self.DeclareVectorOutputPort("gripper", BasicVector(1), self._calc)

    def _calc(self, context, output):
        output.SetAtIndex(
            0,
            held_gripper_command(
                self._delivered.Eval(context)[0], self._hold.Eval(context)[0] > 0.5, self._target.Eval(context)
            ),
        )


def _phase_zero(schedule: tuple[float, float]) -> bool:
    period, offset = schedule
    phase = offset / period
    return abs(phase - round(phase)) < 1e-9


def command_send_rate_hz(timing: TimingPlan) -> float:
    """The operator end's command send rate [Hz]: the plan's thinned schedule where it has phase 0
    (SocketLink sends at phase 0), else every planner tick (always right, more frames)."""
    link = timing.command_link
    return 1.0 / link.send[0] if _phase_zero(link.send) else link.sender_rate_hz


def _feedback_send_rate_hz(timing: TimingPlan) -> float:
    link = timing.feedback_link
    return 1.0 / link.send[0] if _phase_zero(link.send) else link.sender_rate_hz


def operator_clock_phase(timing: TimingPlan) -> tuple[float, float]:
    """(phase, period) [s]: where on the robot's clock the operator's t = 0 should fall (robot time
    phase + n period), so that frames arrive mid-way between the other side's ticks. A delivery then
    keeps its tick through up to half a period of latency and pacing lateness, where a phase near zero
    would make every delivery a coin toss.

    With commands thinned to the robot's command ticks the commands decide (the operator sends at its
    phase 0: half a command period after a robot tick); with a command at every planner tick (the
    robot takes the newest anyway) the feedback does (each frame, sent at a robot tick, half a
    period before an operator delivery). For the default plan both hold at once.
    """
    period, offset = timing.command_link.receive
    if abs(1.0 / command_send_rate_hz(timing) - period) < 1e-12:
        return (offset + 0.5 * period) % period, period
    period, offset = timing.feedback_link.receive
    return (0.5 * period - offset) % period, period


def socket_robot_scenario(scenario: Scenario) -> Scenario:
    """``scenario`` for the robot station behind a socket: the command link's modelled delay and
    jitter zeroed, so the guard's timeout is ``robot.command_timeout_s`` counted from arrival
    (RobotStation adds them because the simulated link's age counts from sending)."""
    link = dataclasses.replace(scenario.command_link, delay_s=0.0, jitter_s=0.0)
    return validate(dataclasses.replace(scenario, command_link=link))


def _q0(scenario: Scenario) -> dict[str, np.ndarray]:
    return {arm.side: np.asarray(arm.q0, dtype=float) for arm in scenario.arms}


def _faults(scenario: Scenario, name: str, side: str, direction: str) -> dict:
    config = getattr(scenario, name)
    return {
        "loss_probability": config.loss_probability,
        "jitter_s": config.jitter_s,
        "seed": link_seed(scenario.random_seed, side, direction),
    }


def _export_counters(builder, links: dict, counters: dict, side: str) -> None:
    for name, (direction, port) in counters.items():
        builder.ExportOutput(links[direction].GetOutputPort(port), f"{side}.{name}")


def make_operator_link_end(scenario: Scenario, timing: TimingPlan, endpoint: Endpoint) -> Diagram:
    """The operator's end of the link on ``endpoint`` (a connected or connecting TcpClient, or a UDP
    endpoint), named "operator_link"; ports in the module docstring."""
    validate(scenario)
    builder = DiagramBuilder()
    feedback_period, feedback_offset = timing.feedback_link.receive
    for side, q0 in _q0(scenario).items():
        command = builder.AddNamedSystem(
            f"{side}.command_link",
            SocketLink(
                "command",
                side,
                sender=endpoint,
                sender_rate_hz=command_send_rate_hz(timing),
                with_gripper=True,
                **_faults(scenario, "command_link", side, "command"),
            ),
        )
        pack = builder.AddNamedSystem(f"{side}.command_packet", Multiplexer([7, 1]))
        builder.Connect(pack.get_output_port(), command.GetInputPort("input"))
        feedback = builder.AddNamedSystem(
            f"{side}.feedback_link",
            SocketLink(
                "feedback",
                side,
                receiver=endpoint,
                receiver_rate_hz=1.0 / feedback_period,
                offset_s=feedback_offset + LINK_SHIFT_S,
                age_reference="arrival",
                initial_value=np.concatenate([q0, np.zeros(_FEEDBACK_SIZE - 7)]),
            ),
        )
        unpack = builder.AddNamedSystem(f"{side}.feedback_unpack", Demultiplexer(list(FEEDBACK_FIELDS.values())))
        builder.Connect(feedback.GetOutputPort("output"), unpack.get_input_port())
        builder.ExportInput(pack.get_input_port(0), f"{side}.q_command")
        builder.ExportInput(pack.get_input_port(1), f"{side}.gripper")
        for i, name in enumerate(FEEDBACK_FIELDS):
            builder.ExportOutput(unpack.get_output_port(i), f"{side}.{name}")
        _export_counters(builder, {"command": command, "feedback": feedback}, OPERATOR_END_COUNTERS, side)
    end = builder.Build()
    end.set_name("operator_link")
    return end


def make_robot_link_end(scenario: Scenario, timing: TimingPlan, endpoint: Endpoint) -> Diagram:
    """The robot's end of the link on ``endpoint`` (a TcpServer, or a UDP endpoint), named
    "robot_link"; ports in the module docstring. Its ``command_age`` counts from arrival."""
    validate(scenario)
    builder = DiagramBuilder()
    command_period, command_offset = timing.command_link.receive
    for side, q0 in _q0(scenario).items():
        # The gripper starts open (0), as the Omni's toggle.
        command = builder.AddNamedSystem(
            f"{side}.command_link",
            SocketLink(
                "command",
                side,
                receiver=endpoint,
                receiver_rate_hz=1.0 / command_period,
                with_gripper=True,
                offset_s=command_offset + LINK_SHIFT_S,
                age_reference="arrival",
                initial_value=np.append(q0, 0.0),
            ),
        )
        unpack = builder.AddNamedSystem(f"{side}.command_unpack", Demultiplexer([7, 1]))
        builder.Connect(command.GetOutputPort("output"), unpack.get_input_port())
        feedback = builder.AddNamedSystem(
            f"{side}.feedback_link",
            SocketLink(
                "feedback",
                side,
                sender=endpoint,
                sender_rate_hz=_feedback_send_rate_hz(timing),
                **_faults(scenario, "feedback_link", side, "feedback"),
            ),
        )
        pack = builder.AddNamedSystem(f"{side}.feedback_packet", Multiplexer([7, _FEEDBACK_SIZE - 7]))
        builder.Connect(pack.get_output_port(), feedback.GetInputPort("input"))
        builder.ExportInput(pack.get_input_port(0), f"{side}.q_measured")
        builder.ExportInput(pack.get_input_port(1), f"{side}.collision_feedback")
        builder.ExportOutput(unpack.get_output_port(0), f"{side}.q_command")
        builder.ExportOutput(unpack.get_output_port(1), f"{side}.gripper")
        builder.ExportOutput(command.GetOutputPort("age"), f"{side}.command_age")
        _export_counters(builder, {"command": command, "feedback": feedback}, ROBOT_END_COUNTERS, side)
    end = builder.Build()
    end.set_name("robot_link")
    return end


def connect_operator_link_end(builder: DiagramBuilder, operator, end, sides) -> None:
    """Wires the OperatorStation to its link end, port by port, where connect_stations wires the
    NetworkLink."""
    for side in sides:
        for name in ("q_command", "gripper"):
            builder.Connect(operator.GetOutputPort(f"{side}.{name}"), end.GetInputPort(f"{side}.{name}"))
        for name in ("q_measured", "force_W"):
            builder.Connect(end.GetOutputPort(f"{side}.{name}"), operator.GetInputPort(f"{side}.{name}"))


def add_gripper_hold(builder: DiagramBuilder, side: str, robot, delivered, hold) -> None:
    """Feeds the station's ``{side}.gripper`` from the ``delivered`` gripper command through a
    :class:`GripperHold` (``{side}.gripper_hold``) that freezes the fingers while ``hold`` is set."""
    gripper = builder.AddNamedSystem(f"{side}.gripper_hold", GripperHold())
    builder.Connect(delivered, gripper.GetInputPort("delivered"))
    builder.Connect(hold, gripper.GetInputPort("hold"))
    builder.Connect(robot.GetOutputPort(f"{side}.gripper_desired_state"), gripper.GetInputPort("servo_target"))
    builder.Connect(gripper.GetOutputPort("gripper"), robot.GetInputPort(f"{side}.gripper"))


def connect_robot_link_end(builder: DiagramBuilder, end, robot, sides) -> None:
    """Wires the robot's link end to the RobotStation (or the ROS station), port by port, where
    connect_stations wires the NetworkLink; the gripper command goes through a :class:`GripperHold`
    (``{side}.gripper_hold``) driven by the station's ``timed_out`` and ``gripper_desired_state``."""
    for side in sides:
        for name in ("q_command", "command_age"):
            builder.Connect(end.GetOutputPort(f"{side}.{name}"), robot.GetInputPort(f"{side}.{name}"))
        add_gripper_hold(
            builder, side, robot, end.GetOutputPort(f"{side}.gripper"), robot.GetOutputPort(f"{side}.timed_out")
        )
        for name in ("q_measured", "collision_feedback"):
            builder.Connect(robot.GetOutputPort(f"{side}.{name}"), end.GetInputPort(f"{side}.{name}"))
