"""CoupledTwist: one operator twist moving both arms' targets as one rigid body (``teleop --mode coupled``)."""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, LeafSystem

from drake_baxter.numerics.coupled_motion import coupled_twists
from drake_baxter.validation import positive_finite

__all__ = ["CoupledTwist"]


class CoupledTwist(LeafSystem):
    """Maps the driving arm's twist to both arms' twists (:func:`coupled_twists`).

    .. pydrake_system::

        name: CoupledTwist
        input_ports:
        - twist_command
        - {side}.target_pose
        output_ports:
        - {side}.twist_command

    ``twist_command`` (6, base frame) is the driving device's; each ``{side}.target_pose`` (7,
    [p; quaternion wxyz]) is that arm's planner target. Direct feedthrough from every input: the
    targets are planner state (no loop). A non-finite twist passes through (the planner rejects it).
    """

    def __init__(self, sides, planner_rate_hz: float):
        super().__init__()
        self._sides = list(sides)
        self._dt = 1.0 / positive_finite(planner_rate_hz, "planner_rate_hz")
        self._twist = self.DeclareVectorInputPort("twist_command", 6)
        self._targets = [self.DeclareVectorInputPort(f"{side}.target_pose", 7) for side in self._sides]
        for i, side in enumerate(self._sides):  # each output recomputes both (two 3x3 products)
            self.DeclareVectorOutputPort(
                f"{side}.twist_command",
                BasicVector(6),
                lambda context, output, i=i: output.SetFromVector(self._calc(context)[i]),
            )

    def _calc(self, context) -> np.ndarray:
        twist = self._twist.Eval(context)
        p = np.array([port.Eval(context)[:3] for port in self._targets])
        return coupled_twists(twist, p, self._dt)
