"""LeafSystem wrapper of the sphere-against-box collision force feedback (thesis 5.2.4)."""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import BasicVector, Context, LeafSystem, ValueProducer

from drake_baxter.errors import CommandError
from drake_baxter.numerics.collision import CollisionFeedback, CompiledFeedback, OrientedBox

__all__ = ["CollisionFeedbackEstimator"]


class CollisionFeedbackEstimator(LeafSystem):
    """Force feedback for one end-effector sphere against box obstacles: a fixed set, or the boxes on the
    optional ``boxes`` input (the Kinect's estimate, or the true boxes: any source of OrientedBox tuples).

    Stateless and direct-feedthrough: every output is a function of the current input only, through
    :func:`drake_baxter.numerics.collision.feedback_force` (compiled: CompiledFeedback). That result is computed once
    per input value in a
    single cache entry that depends only on the input port; the three outputs read it, so evaluating
    all of them costs one box loop, not three.

    A non-finite input (NaN or inf, e.g. from a diverged upstream), or one so large that the distance
    overflows, never raises and never propagates: the outputs are zero force, contact 0 and distance
    0 [m] (an unknown position is treated as "as near as can be", so the operator's range display
    does not claim free space).

    .. pydrake_system::

        name: CollisionFeedbackEstimator
        input_ports:
        - p_WEo_W
        - boxes
        output_ports:
        - force_W
        - distance
        - contact

    Ports:
        p_WEo_W (3): end-effector sphere centre in world [m].
        boxes (abstract, optional): a tuple of OrientedBox, replacing the constructor's ``boxes`` while
            connected (unconnected: the fixed list, exactly as before the port existed). Re-compiled
            once per new value, in its own cache entry.
        force_W (3): feedback force in world [N], norm <= max_force_N.
        distance (1): smallest signed distance to any box [m] (the thesis's IR range display); <= 0 in
            contact, no_obstacle_distance without boxes.
        contact (1): 1.0 when the sphere touches or overlaps any box, else 0.0.
        feedback (5): [force_W, distance, contact] stacked (one port for a packet to read).
    """

    def __init__(
        self,
        boxes: Iterable[OrientedBox],
        radius: float,
        model: str,
        constant_force_N: float = 0.88,
        stiffness_N_per_m: float = 200.0,
        max_force_N: float = 3.3,
        no_obstacle_distance: float = 10.0,
    ):
        """Declares the ports; raises ConfigurationError on bad parameters.

        Args:
            boxes: the obstacles (copied into a tuple); may be empty.
            radius: sphere radius [m], finite and > 0.
            model: "constant" or "spring" (see :func:`drake_baxter.numerics.collision.feedback_force`).
            constant_force_N: force per box in contact, constant model [N].
            stiffness_N_per_m: stiffness, spring model [N/m].
            max_force_N: saturation of the force norm [N].
            no_obstacle_distance: distance reported when there is no box [m].
        """
        super().__init__()
        self._feedback_of = CompiledFeedback(
            radius,
            boxes,
            model=model,
            constant_force_N=constant_force_N,
            stiffness_N_per_m=stiffness_N_per_m,
            max_force_N=max_force_N,
            no_obstacle_distance=no_obstacle_distance,
        )
        self._boxes = self._feedback_of.boxes

        self._position_port = self.DeclareVectorInputPort("p_WEo_W", 3)
        self._boxes_port = self.DeclareAbstractInputPort("boxes", AbstractValue.Make(()))
        self._compile_args = (
            radius,
            dict(
                model=model,
                constant_force_N=constant_force_N,
                stiffness_N_per_m=stiffness_N_per_m,
                max_force_N=max_force_N,
                no_obstacle_distance=no_obstacle_distance,
            ),
        )
        self._compiled_cache = self.DeclareCacheEntry(
            "compiled boxes",
            ValueProducer(allocate=AbstractValue.Make(self._feedback_of).Clone, calc=self._calc_compiled),
            prerequisites_of_calc={self._boxes_port.ticket()},
        )
        self._feedback_cache = self.DeclareCacheEntry(
            "collision feedback",
            ValueProducer(
                allocate=AbstractValue.Make(self._unknown_position_feedback()).Clone, calc=self._calc_feedback
            ),
            prerequisites_of_calc={self._position_port.ticket(), self._compiled_cache.ticket()},
        )
        feedback_ticket = {self._feedback_cache.ticket()}
        self._force_port = self.DeclareVectorOutputPort(
            "force_W", 3, self._calc_force, prerequisites_of_calc=feedback_ticket
        )
        self._distance_port = self.DeclareVectorOutputPort(
            "distance", 1, self._calc_distance, prerequisites_of_calc=feedback_ticket
        )
        self._contact_port = self.DeclareVectorOutputPort(
            "contact", 1, self._calc_contact, prerequisites_of_calc=feedback_ticket
        )
        self.DeclareVectorOutputPort("feedback", 5, self._calc_stacked, prerequisites_of_calc=feedback_ticket)

    @property
    def boxes(self) -> tuple[OrientedBox, ...]:
        """The obstacles this system checks against."""
        return self._boxes

    def get_position_input_port(self):
        """The "p_WEo_W" input port."""
        return self._position_port

    def get_boxes_input_port(self):
        """The optional "boxes" input port."""
        return self._boxes_port

    def get_force_output_port(self):
        """The "force_W" output port."""
        return self._force_port

    def get_distance_output_port(self):
        """The "distance" output port."""
        return self._distance_port

    def get_contact_output_port(self):
        """The "contact" output port."""
        return self._contact_port

    @staticmethod
    def _unknown_position_feedback() -> CollisionFeedback:
        return CollisionFeedback(np.zeros(3), 0.0, False, None)

    def _calc_compiled(self, context: Context, value: AbstractValue) -> None:
        # The input's boxes were validated when each OrientedBox was made; the parameters at construction.
        value.set_value(
            CompiledFeedback(self._compile_args[0], self._boxes_port.Eval(context), **self._compile_args[1])
        )

    def _calc_feedback(self, context: Context, value: AbstractValue) -> None:
        p_WEo_W = self._position_port.Eval(context)
        feedback_of = self._compiled_cache.Eval(context) if self._boxes_port.HasValue(context) else self._feedback_of
        try:
            feedback = feedback_of(p_WEo_W)
        except CommandError:
            # Non-finite or overflowing position: the parameters were checked at construction, so
            # only the input can be at fault; fall back to the documented safe outputs.
            feedback = self._unknown_position_feedback()
        value.set_value(feedback)

    def _feedback(self, context: Context) -> CollisionFeedback:
        return self._feedback_cache.Eval(context)

    def _calc_force(self, context: Context, output: BasicVector) -> None:
        output.SetFromVector(self._feedback(context).force_W)

    def _calc_distance(self, context: Context, output: BasicVector) -> None:
        output.SetAtIndex(0, self._feedback(context).min_signed_distance)

    def _calc_contact(self, context: Context, output: BasicVector) -> None:
        output.SetAtIndex(0, 1.0 if self._feedback(context).in_contact else 0.0)

    def _calc_stacked(self, context: Context, output: BasicVector) -> None:
        feedback = self._feedback(context)
        output.SetFromVector(
            np.concatenate([feedback.force_W, [feedback.min_signed_distance, 1.0 if feedback.in_contact else 0.0]])
        )
