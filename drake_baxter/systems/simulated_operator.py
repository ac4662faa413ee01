"""SimulatedOperator: a person doing a task plan through the Omnis, as a Drake system.

It sees the robot station (each tool's pose from the measured joints, each gripper's fingers, every
body's pose from the plant) at its own rate, and its :class:`~drake_baxter.devices.operator_mind.OperatorMind`
(state: a Drake abstract state, copied at each update) decides the styluses, which it outputs for
the operator station's PortStylusSources (systems/stylus_port.py).

.. pydrake_system::

    name: SimulatedOperator
    input_ports:
    - right.X_WTool
    - right.gripper_state
    - body_poses
    output_ports:
    - right.stylus
    - progress

Ports, per driven arm ``{side}``: inputs ``{side}.X_WTool`` (7, [p; quaternion wxyz]) and
``{side}.gripper_state`` (4, [q_l, q_r, v_l, v_r]); output ``{side}.stylus`` (STYLUS_PORT_SIZE).
Input ``body_poses`` (the plant's). Output ``progress`` (4): [steps done, retries, drops, 1 when the
plan is over (done or given up)].
"""

from __future__ import annotations

import copy

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.math import RigidTransform
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_baxter.devices.operator_mind import Observation, OperatorMind
from drake_baxter.numerics.kinematics import pose_from_vector
from drake_baxter.systems.stylus_port import STYLUS_PORT_SIZE, stylus_vector

__all__ = ["OPERATOR_RATE_HZ", "SimulatedOperator"]

#: How often the person looks and adjusts their hands [Hz] (the Omni reads the held stylus at 1 kHz).
OPERATOR_RATE_HZ = 100.0


class SimulatedOperator(LeafSystem):
    """See the module docstring. ``mind`` is copied into the default state; ``object_bodies``
    maps an object's name to its plant body index (the objects the mind sees)."""

    def __init__(self, mind: OperatorMind, object_bodies: dict, rate_hz: float = OPERATOR_RATE_HZ):
        super().__init__()
        self._sides = list(mind.hands)
        self._objects = dict(object_bodies)
        self._tools = {side: self.DeclareVectorInputPort(f"{side}.X_WTool", 7) for side in self._sides}
        self._fingers = {side: self.DeclareVectorInputPort(f"{side}.gripper_state", 4) for side in self._sides}
        self._poses = self.DeclareAbstractInputPort("body_poses", AbstractValue.Make([RigidTransform()]))
        self._mind = self.DeclareAbstractState(AbstractValue.Make(copy.deepcopy(mind)))
        self.DeclarePeriodicUnrestrictedUpdateEvent(1.0 / rate_hz, 0.0, self._look_and_act)
        for side in self._sides:
            self.DeclareVectorOutputPort(
                f"{side}.stylus",
                BasicVector(STYLUS_PORT_SIZE),
                lambda context, output, side=side: self._calc_stylus(context, output, side),
                prerequisites_of_calc={self.all_state_ticket()},
            )
        self.DeclareVectorOutputPort(
            "progress", BasicVector(4), self._calc_progress, prerequisites_of_calc={self.all_state_ticket()}
        )

    def mind(self, context) -> OperatorMind:
        """The mind in ``context`` (read only: a copy is what the next update changes)."""
        return context.get_abstract_state(0).get_value()

    def _observe(self, context) -> Observation:
        poses = self._poses.Eval(context)
        return Observation(
            t=context.get_time(),
            tools={side: pose_from_vector(port.Eval(context)) for side, port in self._tools.items()},
            objects={name: poses[int(index)].GetAsMatrix4() for name, index in self._objects.items()},
            openings={side: float(-np.diff(port.Eval(context)[:2])[0]) for side, port in self._fingers.items()},
        )

    def _look_and_act(self, context, state):
        mind = copy.deepcopy(self.mind(context))
        mind.update(context.get_time(), self._observe(context))
        state.get_mutable_abstract_state(0).set_value(mind)

    def _calc_stylus(self, context, output, side):
        mind = self.mind(context)  # the hand as the last look left it, tremor included (held to the next)
        p, R, b1, b2 = mind.stylus(side, mind.updated_t)
        output.SetFromVector(stylus_vector(p, R, b1, b2))

    def _calc_progress(self, context, output):
        mind = self.mind(context)
        output.SetFromVector([mind.index, mind.retries, mind.drops, 1.0 if mind.done else 0.0])
