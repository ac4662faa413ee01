"""WristRangeSensor: one arm's wrist IR range sensor, a ray cast against the scene's geometry.

The ray starts at the hand's ``{side}_hand_range`` frame and runs along the gripper's approach axis
(numerics/ir_range.py: pose, range and reading convention, with their sources). SceneGraph in Drake
1.51 has no ray cast, so each obstacle's shape and pose are taken from SceneGraph (its inspector at
construction, ``QueryObject.GetPoseInWorld`` per evaluation: free objects move; a geometry anchored
in the world is read once) and the hit is the closed form of numerics/ray_cast.py. Obstacles are
every proximity geometry that is not the robot's: the scenario's boxes and the scene's models and
objects, targets included (the real sensor sees the bottle it approaches). The robot's own links are
left out (ours: its capsules and meshes are not what the real sensor sees, and the fingers would
block the ray).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import Box, Cylinder, QueryObject, Role, SceneGraphInspector, Sphere
from pydrake.systems.framework import BasicVector, Context, LeafSystem

from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.ir_range import (
    IR_MAX_RANGE_M,
    IR_MIN_RANGE_M,
    first_hit,
    nearest_box_hit,
    range_reading,
    ray_in_world,
)
from drake_baxter.numerics.ray_cast import SHAPE_KINDS

__all__ = ["WristRangeSensor", "ray_shapes"]


def _shape_parameters(shape) -> tuple[str, tuple] | None:
    if isinstance(shape, Box):
        return "box", (shape.width() / 2, shape.depth() / 2, shape.height() / 2)
    if isinstance(shape, Sphere):
        return "sphere", (shape.radius(),)
    if isinstance(shape, Cylinder):
        return "cylinder", (shape.radius(), shape.length())
    return None


def ray_shapes(inspector: SceneGraphInspector, ignored: Iterable) -> list[tuple]:
    """[(GeometryId, kind, parameters, anchored)] of every proximity geometry not in ``ignored``
    (``anchored``: fixed in the world frame, so its pose never changes); a shape the ray cast has no
    closed form for (not one of SHAPE_KINDS) is a ConfigurationError naming it."""
    ignored = frozenset(ignored)
    shapes = []
    for geometry in inspector.GetAllGeometryIds(Role.kProximity):
        if geometry in ignored:
            continue
        shape = inspector.GetShape(geometry)
        parameters = _shape_parameters(shape)
        if parameters is None:
            raise ConfigurationError(
                f"the wrist range sensor casts rays against {SHAPE_KINDS} only; geometry "
                f"{inspector.GetName(geometry)!r} is a {type(shape).__name__}"
            )
        shapes.append((geometry, *parameters, inspector.GetFrameId(geometry) == inspector.world_frame_id()))
    return shapes


class WristRangeSensor(LeafSystem):
    """The reading of one wrist IR range sensor [m] (REP 117: +inf no return, -inf too close).

    Stateless, direct feedthrough from the query object, like the collision-feedback estimators.

    .. pydrake_system::

        name: WristRangeSensor
        input_ports:
        - query_object
        output_ports:
        - range
    """

    def __init__(
        self,
        hand_frame_id,
        shapes: list[tuple],
        min_range_m: float = IR_MIN_RANGE_M,
        max_range_m: float = IR_MAX_RANGE_M,
    ):
        """``hand_frame_id``: SceneGraph's FrameId of the ``{side}_hand`` body; ``shapes``: the
        obstacles as :func:`ray_shapes` gives them (the anchored ones' poses are read from the first
        query and kept)."""
        super().__init__()
        if not 0.0 <= min_range_m < max_range_m:
            raise ConfigurationError(
                f"range sensor: need 0 <= min_range_m < max_range_m, got {min_range_m!r}, {max_range_m!r}"
            )
        self._hand, self._shapes = hand_frame_id, list(shapes)
        self._min, self._max = float(min_range_m), float(max_range_m)
        self._anchored: dict | None = None  # X_WG (4x4) of the anchored shapes, from the first query
        # Only anchored boxes (a scene of fixed obstacles): their poses stacked once, first_hit's box test.
        self._fixed_boxes = None
        self._all_fixed_boxes = bool(self._shapes) and all(
            kind == "box" and fixed for _, kind, _, fixed in self._shapes
        )
        self._query_port = self.DeclareAbstractInputPort("query_object", AbstractValue.Make(QueryObject()))
        self.DeclareVectorOutputPort("range", 1, self._calc_range, prerequisites_of_calc={self._query_port.ticket()})

    def _calc_range(self, context: Context, output: BasicVector) -> None:
        query = self._query_port.Eval(context)
        p_WS, u_W = ray_in_world(query.GetPoseInWorld(self._hand).GetAsMatrix4())
        if not (np.isfinite(p_WS).all() and np.isfinite(u_W).all()):
            output.SetAtIndex(0, range_reading(float("nan"), self._min, self._max))
            return
        if self._anchored is None:
            self._anchored = {g: query.GetPoseInWorld(g).GetAsMatrix4() for g, _, _, fixed in self._shapes if fixed}
            if self._all_fixed_boxes:  # as first_hit stacks them
                self._fixed_boxes = (
                    np.array([self._anchored[g] for g, _, _, _ in self._shapes]),
                    np.array([parameters for _, _, parameters, _ in self._shapes]),
                )
        if self._fixed_boxes is not None:
            distance = min(math.inf, nearest_box_hit(p_WS, u_W, *self._fixed_boxes))
        else:
            anchored = self._anchored
            distance = first_hit(
                p_WS,
                u_W,
                (
                    (kind, parameters, anchored[g] if fixed else query.GetPoseInWorld(g).GetAsMatrix4())
                    for g, kind, parameters, fixed in self._shapes
                ),
            )
        output.SetAtIndex(0, range_reading(distance, self._min, self._max))
