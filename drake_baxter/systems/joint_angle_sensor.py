"""JointAngleSensor: one arm's measured joint angles with the specification's accuracy (numerics/joint_sensing.py).

At each state sample (``rate_hz``, phase ``offset_s``) a new error is drawn for each joint, its
bound set by how near the joint then is to a limit; between samples it holds. The output is the
true angle plus the held error. Seeded: the draws are those of (seed, stream, sample index).

.. pydrake_system::

    name: JointAngleSensor
    input_ports:
    - q
    output_ports:
    - q_measured
"""

from __future__ import annotations

import numpy as np
from pydrake.systems.framework import BasicVector, Context, DiscreteValues, LeafSystem

from drake_baxter.numerics.joint_sensing import accuracy_bounds, measurement_errors
from drake_baxter.validation import positive_finite, whole_number

__all__ = ["JointAngleSensor"]


class JointAngleSensor(LeafSystem):
    """q_measured (7) [rad] = q + the error drawn at the last state sample (zero before the first)."""

    def __init__(self, lower, upper, *, seed: int, stream: int, rate_hz: float, offset_s: float = 0.0):
        super().__init__()
        self._lower, self._upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
        self._seed = whole_number(seed, "seed", minimum=0)
        self._stream = whole_number(stream, "stream", minimum=0)
        self._q_port = self.DeclareVectorInputPort("q", 7)
        # The held error (7) and the number of samples drawn so far.
        self._state = self.DeclareDiscreteState(np.zeros(8))
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / positive_finite(rate_hz, "rate_hz"), offset_s, self._sample)
        self.DeclareVectorOutputPort("q_measured", 7, self._calc_measured)

    def _sample(self, context: Context, discrete_state: DiscreteValues) -> None:
        x = context.get_discrete_state(self._state).get_value()
        q = self._q_port.Eval(context)
        count = int(x[7]) + 1
        errors = measurement_errors(self._seed, self._stream, count, accuracy_bounds(q, self._lower, self._upper))
        discrete_state.get_mutable_vector(self._state).SetFromVector(np.concatenate([errors, [count]]))

    def _calc_measured(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._q_port.Eval(context) + context.get_discrete_state(self._state).get_value()[:7])
