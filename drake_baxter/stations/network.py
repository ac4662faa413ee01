"""NetworkLink: the thesis's TCP/IP link between the two programs (5.2), as one Drake Diagram.

Per driven arm, both directions of the rate-mismatch link (RateMismatchDelay): joint
commands with the gripper command from the operator to the robot in one packet (as the TCP
protocol's command entry), and back the measured joint angles with the collision feedback
(force, distance, contact) in one packet, as the thesis's messages.

Ports, per driven arm (the same names on both sides: what goes in at the sender comes
out at the receiver, late, sampled and held):

- inputs ``{side}.q_command`` (7) [rad] and ``{side}.gripper`` (1, 0 open .. 1 closed) (operator
  side), ``{side}.q_measured`` (7) [rad] and ``{side}.collision_feedback`` (5: force_W [N],
  distance [m], contact) (robot side);
- outputs ``{side}.q_command``, ``{side}.gripper``, ``{side}.q_measured``, ``{side}.force_W`` (3),
  ``{side}.distance`` (1), ``{side}.contact`` (1), delivered, and ``{side}.command_age`` (1) [s]:
  how long ago the delivered command was sent.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import Demultiplexer, Multiplexer

from drake_baxter.scenario import Scenario
from drake_baxter.stations.timing import TimingPlan
from drake_baxter.systems.rate_mismatch_delay import RateMismatchDelay

__all__ = ["COMMAND_FIELDS", "FEEDBACK_FIELDS", "link_seed", "make_network_link"]

#: The command packet and the feedback packet: field -> size, in order.
COMMAND_FIELDS = {"q_command": 7, "gripper": 1}
FEEDBACK_FIELDS = {"q_measured": 7, "force_W": 3, "distance": 1, "contact": 1}


def link_seed(seed: int, side: str, direction: str) -> int:
    """Independent, reproducible draws per arm and direction from one scenario seed."""
    return (int(seed) * 1_000_003 + zlib.crc32(f"{side}/{direction}".encode())) % (2**63)


def make_network_link(scenario: Scenario, timing: TimingPlan) -> Diagram:
    """The NetworkLink of ``scenario`` (validated), named "network".

    A direction without jitter or loss draws nothing per packet, so one RateMismatchDelay
    carries every arm's packets (named ``command_link`` / ``feedback_link``: the same
    deliveries as one link per arm, for half the events); a lossy or jittery direction has
    one link per arm (``{side}.command_link``, ...), each with its own draws.
    """
    builder = DiagramBuilder()
    sizes = list(FEEDBACK_FIELDS.values())
    arms = scenario.arms
    q0 = {arm.side: np.asarray(arm.q0, dtype=float) for arm in arms}
    command_sizes = list(COMMAND_FIELDS.values())
    # The gripper starts open (0), as the Omni's toggle.
    command = _direction(
        builder,
        scenario,
        "command_link",
        timing.command_link,
        sum(command_sizes),
        "command",
        {side: np.concatenate([q, [0.0]]) for side, q in q0.items()},
    )
    feedback = _direction(
        builder,
        scenario,
        "feedback_link",
        timing.feedback_link,
        sum(sizes),
        "feedback",
        {side: np.concatenate([q, np.zeros(sum(sizes) - 7)]) for side, q in q0.items()},
    )
    for arm in arms:
        side = arm.side
        pack = builder.AddNamedSystem(f"{side}.feedback_packet", Multiplexer([7, sum(sizes) - 7]))
        unpack = builder.AddNamedSystem(f"{side}.feedback_unpack", Demultiplexer(sizes))
        builder.Connect(pack.get_output_port(), feedback.inputs[side])
        builder.Connect(feedback.outputs[side], unpack.get_input_port())
        command_pack = builder.AddNamedSystem(f"{side}.command_packet", Multiplexer(command_sizes))
        command_unpack = builder.AddNamedSystem(f"{side}.command_unpack", Demultiplexer(command_sizes))
        builder.Connect(command_pack.get_output_port(), command.inputs[side])
        builder.Connect(command.outputs[side], command_unpack.get_input_port())
        for i, name in enumerate(COMMAND_FIELDS):
            builder.ExportInput(command_pack.get_input_port(i), f"{side}.{name}")
            builder.ExportOutput(command_unpack.get_output_port(i), f"{side}.{name}")
        builder.ExportOutput(command.ages[side], f"{side}.command_age")
        builder.ExportInput(pack.get_input_port(0), f"{side}.q_measured")
        builder.ExportInput(pack.get_input_port(1), f"{side}.collision_feedback")
        for i, name in enumerate(FEEDBACK_FIELDS):
            builder.ExportOutput(unpack.get_output_port(i), f"{side}.{name}")
    station = builder.Build()
    station.set_name("network")
    return station


@dataclass
class _Direction:
    """One direction's per-arm ends: side -> the input port to send into, the output port and age."""

    inputs: dict
    outputs: dict
    ages: dict


def _direction(
    builder, scenario: Scenario, name: str, timing, size: int, direction: str, initial: dict[str, np.ndarray]
) -> _Direction:
    config = getattr(scenario, name)
    sides = list(initial)

    def link(link_size, seed, initial_value):
        return RateMismatchDelay(
            link_size,
            sender_rate_hz=timing.sender_rate_hz,
            receiver_rate_hz=timing.receiver_rate_hz,
            delay_s=config.delay_s,
            jitter_s=config.jitter_s,
            loss_probability=config.loss_probability,
            seed=seed,
            initial_value=initial_value,
            send_after_tick=timing.send_after_tick,
            deliver_before_tick=timing.deliver_before_tick,
        )

    if config.jitter_s > 0.0 or config.loss_probability > 0.0:
        links = {
            side: builder.AddNamedSystem(
                f"{side}.{name}", link(size, link_seed(scenario.random_seed, side, direction), initial[side])
            )
            for side in sides
        }
        return _Direction(
            {side: links[side].GetInputPort("input") for side in sides},
            {side: links[side].GetOutputPort("output") for side in sides},
            {side: links[side].GetOutputPort("age") for side in sides},
        )
    shared = builder.AddNamedSystem(name, link(size * len(sides), 0, np.concatenate([initial[s] for s in sides])))
    stack = builder.AddNamedSystem(f"{name}.stack", Multiplexer([size] * len(sides)))
    split = builder.AddNamedSystem(f"{name}.split", Demultiplexer([size] * len(sides)))
    builder.Connect(stack.get_output_port(), shared.GetInputPort("input"))
    builder.Connect(shared.GetOutputPort("output"), split.get_input_port())
    return _Direction(
        {side: stack.get_input_port(i) for i, side in enumerate(sides)},
        {side: split.get_output_port(i) for i, side in enumerate(sides)},
        {side: shared.GetOutputPort("age") for side in sides},
    )
