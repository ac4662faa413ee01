"""Baxter's self-collision avoidance: the arms stop short of each other and of the body.

Between each arm's SafetySaturation and the plant's PD servo, at the robot's command rate. Each
tick it reads the signed distances of the checked capsule pairs (robot.collision_geometry) from
SceneGraph at the measured state, predicts them at the current command (d + g . (q_cmd - q_meas)),
and for the pairs within ``margin + influence`` limits the requested step (numerics.self_collision_step):
no pair closer than ``margin``; a pair already inside may only part. What the limit holds back is
held (the arm stays where the limit stopped it, sliding along the other body where the
request allows). Every step stays inside the joint limits and below velocity limit x period.

As on Baxter (``/robot/limb/{side}/collision_avoidance_state``, CollisionAvoidanceState) each arm
reports whether it is held, whether the other arm is among the objects, and their names; a
suppressed arm (scenario ``safety.suppress_{side}``, or its ``{side}.suppress_collision_avoidance``
input above 0.5) passes its request through, and contacts (a checked pair at negative distance)
are then counted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import QueryObject
from pydrake.multibody.tree import JacobianWrtVariable
from pydrake.systems.framework import LeafSystem

from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.capsule_pairs import capsule_pair_distances
from drake_baxter.numerics.self_collision_step import (
    distance_constraint_bounds,
    limit_step,
)
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.baxter_spec import ArmLimits
from drake_baxter.robot.collision_geometry import SelfCollisionPair, broad_phase_capsule

__all__ = ["AVOIDANCE_STATE_FIELDS", "CLOSEST_PAIR_FIELDS", "NOT_MEASURED_M", "AvoidanceTick", "SelfCollisionAvoidance"]

#: Pairs the broad phase puts this much past the watched band still get SceneGraph's query [m]
#: (the two computations agree to rounding; this keeps a pair at the edge from flickering).
_BROAD_PHASE_SLACK_M = 1e-3

#: The min_distance_m reported before the first tick or with nothing checked [m] (finite, for the
#: logs; farther than two of Baxter's links can be).
NOT_MEASURED_M = 1000.0

#: The entries of the ``closest_pair`` output: the signed distance [m] and the two witness points in W [m].
CLOSEST_PAIR_FIELDS = ("distance_m", "p_WCa_x", "p_WCa_y", "p_WCa_z", "p_WCb_x", "p_WCb_y", "p_WCb_z")

#: The entries of ``{side}.avoidance_state``.
AVOIDANCE_STATE_FIELDS = ("held", "other_arm", "min_distance_m", "held_ticks", "contacts")


@dataclass(frozen=True)
class AvoidanceTick:
    """One side's outcome of a tick: the position to send [rad], whether the request passed
    unchanged (the guard's command is then sent as it is), the bodies that held it, and the
    smallest signed distance of its checked pairs [m]."""

    q_next: np.ndarray
    passes: bool
    held_by: tuple
    min_distance: float


class SelfCollisionAvoidance(LeafSystem):
    """Limits the driven arms' desired states so no checked robot pair comes closer than a margin.

    .. pydrake_system::

        name: SelfCollisionAvoidance
        input_ports:
        - query_object
        - plant_state
        - <side>.desired_state_in
        - <side>.suppress_collision_avoidance
        output_ports:
        - <side>.desired_state
        - <side>.avoidance_state
        - <side>.collision_objects
        - closest_pair

    ``{side}.desired_state_in`` (14) is the SafetySaturation's [q; v]; ``plant_state`` the plant's
    full state (for the Jacobians); ``{side}.suppress_collision_avoidance`` (1, unconnected: the
    scenario's setting) suppresses the side above 0.5. ``{side}.desired_state`` (14) is [q; v] for
    the servo, ``{side}.avoidance_state`` the AVOIDANCE_STATE_FIELDS, ``{side}.collision_objects``
    (abstract, tuple of str) the other bodies holding the arm this tick; ``closest_pair`` the
    CLOSEST_PAIR_FIELDS of the closest checked pair at the query's poses (for a display).

    Args:
        plant: the finalized plant (its own context is made here for the Jacobians).
        inspector: SceneGraph's model inspector.
        pairs: the checked pairs (collision_geometry.self_collision_pairs).
        q0: {side: initial command} for the driven sides [rad].
        limits: the arm's limits.
        rate_hz, offset_s: the command rate [Hz] and phase [s] (those of SafetySaturation).
        time_step: the plant step [s] (this system ticks one plant step after the guard).
        margin_m: the closest a pair may come [m]; influence_m: pairs this much further are watched [m].
        approach_time_s: the time constant of the approach onto the margin [s]: each tick may close
            period / approach_time_s of a pair's remaining gap (a velocity damper).
        suppressed: the sides whose avoidance is suppressed by the scenario.
    """

    def __init__(
        self,
        plant,
        inspector,
        pairs: list[SelfCollisionPair],
        q0: dict,
        limits: ArmLimits,
        *,
        rate_hz: float,
        offset_s: float,
        time_step: float,
        margin_m: float,
        influence_m: float,
        approach_time_s: float,
        suppressed: tuple[str, ...] = (),
    ):
        super().__init__()
        if not (np.isfinite(margin_m) and margin_m >= 0.0):
            raise ConfigurationError(f"SelfCollisionAvoidance margin_m must be finite and >= 0, got {margin_m!r}")
        if not (np.isfinite(influence_m) and influence_m > 0.0):
            raise ConfigurationError(f"SelfCollisionAvoidance influence_m must be finite and > 0, got {influence_m!r}")
        self._plant, self._plant_context = plant, plant.CreateDefaultContext()
        self._sides = tuple(side for side in spec.SIDES if side in q0)
        self._suppressed = {side: side in suppressed for side in self._sides}
        self._period, self._margin, self._watch = 1.0 / rate_hz, float(margin_m), float(margin_m + influence_m)
        if not (np.isfinite(approach_time_s) and approach_time_s > 0.0):
            raise ConfigurationError(
                f"SelfCollisionAvoidance approach_time_s must be finite and > 0, got {approach_time_s!r}"
            )
        self._fraction = min(1.0, self._period / approach_time_s)
        self._lower, self._upper = limits.lower.copy(), limits.upper.copy()
        self._max_step = limits.velocity * self._period
        self._pairs = [(pair, a, b) for pair in pairs for a in pair.geometries_a for b in pair.geometries_b]
        # Each geometry's body frame and pose in it, for the witness points' Jacobians.
        self._frames = {}
        for _, a, b in self._pairs:
            for geometry_id in (a, b):
                body = plant.GetBodyFromFrameId(inspector.GetFrameId(geometry_id))
                self._frames[geometry_id] = (body, inspector.GetPoseInFrame(geometry_id))
        # Broad phase: each geometry's enclosing capsule (its pose in the geometry's frame G, None for a
        # capsule itself; its segment along that frame's z and radius), and the pairs' rows.
        self._ids = sorted({g for _, a, b in self._pairs for g in (a, b)}, key=lambda g: g.get_value())
        row = {g: i for i, g in enumerate(self._ids)}
        capsules = [broad_phase_capsule(inspector, g) for g in self._ids]
        self._X_GC = [X_GC for X_GC, _, _ in capsules]
        self._half = np.array([half for _, half, _ in capsules])
        self._radius = np.array([radius for _, _, radius in capsules])
        self._rows_a = np.array([row[a] for _, a, _ in self._pairs], dtype=int)
        self._rows_b = np.array([row[b] for _, _, b in self._pairs], dtype=int)
        self._radius_a, self._radius_b = self._radius[self._rows_a], self._radius[self._rows_b]
        # Compiled (or loaded from numba's cache) now, not at the first tick of a paced run.
        capsule_pair_distances(
            np.zeros((1, 3)), np.zeros((1, 3)), np.zeros(1, int), np.zeros(1, int), np.zeros(1), np.zeros(1)
        )
        self._of_side = {
            side: np.array([side in (_side(pair.body_a), _side(pair.body_b)) for pair, _, _ in self._pairs], dtype=bool)
            for side in spec.SIDES
        }
        self._v_index = {
            side: np.array([plant.GetJointByName(name).velocity_start() for name in spec.arm_joint_names(side)])
            for side in spec.SIDES
        }
        self._q_index = {
            side: np.array([plant.GetJointByName(name).position_start() for name in spec.arm_joint_names(side)])
            for side in spec.SIDES
        }
        self._query_port = self.DeclareAbstractInputPort("query_object", AbstractValue.Make(QueryObject()))
        self._state_port = self.DeclareVectorInputPort("plant_state", plant.num_multibody_states())
        self._in, self._suppress, self._latched, self._mode, self._report, self._objects = {}, {}, {}, {}, {}, {}
        for side in self._sides:
            self._in[side] = self.DeclareVectorInputPort(f"{side}.desired_state_in", 14)
            self._suppress[side] = self.DeclareVectorInputPort(f"{side}.suppress_collision_avoidance", 1)
            self._latched[side] = self.DeclareDiscreteState(np.concatenate([np.asarray(q0[side], float), np.zeros(7)]))
            self._mode[side] = self.DeclareDiscreteState(1)  # 1: the latched step is sent, 0: the input passes
            self._report[side] = self.DeclareDiscreteState(np.array([0.0, 0.0, NOT_MEASURED_M, 0.0, 0.0]))
            self._objects[side] = self.DeclareAbstractState(AbstractValue.Make(()))
            self.DeclareVectorOutputPort(
                f"{side}.desired_state",
                14,
                lambda context, output, side=side: self._calc_desired(context, output, side),
                prerequisites_of_calc={
                    self._in[side].ticket(),
                    self.discrete_state_ticket(self._latched[side]),
                    self.discrete_state_ticket(self._mode[side]),
                },
            )
            self.DeclareStateOutputPort(f"{side}.avoidance_state", self._report[side])
            self.DeclareStateOutputPort(f"{side}.collision_objects", self._objects[side])
        # For a display: the closest checked pair now (computed only when read; no state).
        self.DeclareVectorOutputPort(
            "closest_pair",
            len(CLOSEST_PAIR_FIELDS),
            self._calc_closest,
            prerequisites_of_calc={self._query_port.ticket()},
        )
        # One plant step after the guard ticks, so it reads the guard's fresh command: while nothing is
        # near, the guard's desired state passes unchanged (no extra tick of delay).
        self.DeclarePeriodicUnrestrictedUpdateEvent(self._period, (offset_s + time_step) % self._period, self._update)

    @property
    def pair_count(self) -> int:
        """Capsule pairs queried each tick."""
        return len(self._pairs)

    def suppressed(self, context, side: str) -> bool:
        """Whether ``side``'s avoidance is suppressed this tick."""
        port = self._suppress[side]
        return bool(port.Eval(context)[0] > 0.5) if port.HasValue(context) else self._suppressed[side]

    def _calc_desired(self, context, output, side):
        if context.get_discrete_state(self._mode[side]).GetAtIndex(0) > 0.5:
            output.SetFromVector(context.get_discrete_state(self._latched[side]).get_value())
        else:
            output.SetFromVector(self._in[side].Eval(context))

    def _update(self, context, state):
        inputs = {side: self._in[side].Eval(context) for side in self._sides}
        # What the servo was sent over the last tick: the latched step, or the guard's command (also latched).
        current = {side: context.get_discrete_state(self._latched[side]).get_value()[:7].copy() for side in self._sides}
        free = [side for side in self._sides if not self.suppressed(context, side)]
        ticks = self.step(
            self._query_port.Eval(context),
            self._state_port.Eval(context),
            {side: inputs[side][:7] for side in self._sides},
            current,
            free,
        )
        for side, tick in ticks.items():
            latched = state.get_mutable_discrete_state(self._latched[side])
            if tick.passes:  # the guard's command goes to the servo as it is
                latched.SetFromVector(inputs[side])
            else:
                latched.SetFromVector(np.concatenate([tick.q_next, (tick.q_next - current[side]) / self._period]))
            state.get_mutable_discrete_state(self._mode[side]).SetAtIndex(0, 0.0 if tick.passes else 1.0)
            report = state.get_mutable_discrete_state(self._report[side])
            old = report.get_value().copy()
            held = bool(tick.held_by)
            report.SetFromVector(
                [
                    float(held),
                    float(any(_side(name) not in (None, side) for name in tick.held_by)),
                    tick.min_distance,
                    old[3] + float(held),
                    old[4] + float(tick.min_distance < 0.0 and not old[2] < 0.0),
                ]
            )
            state.get_mutable_abstract_state(self._objects[side]).set_value(tick.held_by)

    def step(self, query, plant_state, requests: dict, current: dict, free) -> dict:
        """One tick, without a Drake context of this system: ``query`` SceneGraph's QueryObject at the
        measured ``plant_state``, ``requests``/``current`` each driven side's requested and last sent
        positions [rad], ``free`` the sides not suppressed. Returns {side: AvoidanceTick}."""
        self._plant.SetPositionsAndVelocities(self._plant_context, plant_state)
        q_meas = self._plant.GetPositions(self._plant_context)
        columns = np.concatenate([self._v_index[side] for side in free]) if free else np.zeros(0, int)
        ahead = np.zeros(self._plant.num_velocities())  # command minus measurement, per joint velocity index
        for side in self._sides:
            ahead[self._v_index[side]] = current[side] - q_meas[self._q_index[side]]
        rows, predicted, owners = [], [], []
        distances = self._broad_phase(query)
        for k in np.flatnonzero(distances <= self._watch + _BROAD_PHASE_SLACK_M):
            pair, a, b = self._pairs[k]
            result = query.ComputeSignedDistancePairClosestPoints(a, b)
            distances[k] = result.distance
            if result.distance > self._watch or not free:
                continue
            gradient = self._distance_gradient(result)
            d = result.distance + gradient @ ahead
            if d > self._watch:
                continue
            rows.append(gradient[columns])
            predicted.append(d)
            owners.append(pair)
        step, binding, request = np.zeros(0), np.zeros(0, bool), np.zeros(0)
        if free:
            request = np.concatenate([requests[side] - current[side] for side in free])
            lower = np.concatenate(
                [np.maximum(-self._max_step, np.minimum(self._lower - current[s], 0.0)) for s in free]
            )
            upper = np.concatenate(
                [np.minimum(self._max_step, np.maximum(self._upper - current[s], 0.0)) for s in free]
            )
            if rows:
                step, binding = limit_step(
                    request,
                    np.array(rows),
                    distance_constraint_bounds(predicted, self._margin, self._fraction),
                    lower,
                    upper,
                )
            else:
                step = np.clip(request, lower, upper)
        ticks = {}
        for side in self._sides:
            min_distance = float(distances[self._of_side[side]].min(initial=NOT_MEASURED_M))
            if side not in free:
                ticks[side] = AvoidanceTick(requests[side], True, (), min_distance)
                continue
            k = free.index(side)
            own = step[7 * k : 7 * k + 7]
            held_by = tuple(
                sorted(
                    {
                        _other(pair, side)
                        for pair, bind, row in zip(owners, binding, rows)
                        if bind and np.any(row[7 * k : 7 * k + 7] != 0.0)
                    }
                )
            )
            ticks[side] = AvoidanceTick(
                current[side] + own, bool(np.array_equal(own, request[7 * k : 7 * k + 7])), held_by, min_distance
            )
        return ticks

    def _calc_closest(self, context, output):
        output.SetFromVector(self.closest_pair(self._query_port.Eval(context)))

    def closest_pair(self, query) -> np.ndarray:
        """CLOSEST_PAIR_FIELDS of the checked pair closest in ``query`` (distance NOT_MEASURED_M and the
        points at the origin when nothing is checked)."""
        if not self._pairs:
            return np.array([NOT_MEASURED_M, 0, 0, 0, 0, 0, 0], dtype=float)
        broad = self._broad_phase(query)
        near = np.flatnonzero(broad <= self._watch + _BROAD_PHASE_SLACK_M)  # a hull's may be nearer than its bound
        results = [query.ComputeSignedDistancePairClosestPoints(*self._pairs[k][1:]) for k in near] or [
            query.ComputeSignedDistancePairClosestPoints(*self._pairs[int(np.argmin(broad))][1:])
        ]
        result = min(results, key=lambda r: r.distance)
        p_WCa = query.GetPoseInWorld(result.id_A).multiply(result.p_ACa)
        p_WCb = query.GetPoseInWorld(result.id_B).multiply(result.p_BCb)
        return np.concatenate([[result.distance], p_WCa, p_WCb])

    def _broad_phase(self, query) -> np.ndarray:
        """Every pair's capsule distance from the capsules' poses (exact for two capsules, at most the
        hulls' distance for a hull; SceneGraph's pair query then gives the near ones' distance and witness
        points) [m]."""
        poses = [
            query.GetPoseInWorld(g) if X_GC is None else query.GetPoseInWorld(g).multiply(X_GC)
            for g, X_GC in zip(self._ids, self._X_GC)
        ]
        if not poses:
            return np.zeros(0)
        X_WC = np.array([X.GetAsMatrix34() for X in poses])  # one call per pose: [R | p]
        centre, axis = X_WC[:, :, 3], X_WC[:, :, 2] * self._half[:, None]
        # segment_pair_distances minus the radii, compiled (bit for bit the same, tests/test_self_collision.py)
        return capsule_pair_distances(
            centre - axis, centre + axis, self._rows_a, self._rows_b, self._radius_a, self._radius_b
        )

    def _distance_gradient(self, result) -> np.ndarray:
        """dd/dv of one signed-distance pair (the witness points' Jacobians along its normal)."""
        plant, context = self._plant, self._plant_context
        world = plant.world_frame()
        gradient = np.zeros(plant.num_velocities())
        for geometry_id, p_GC, sign in ((result.id_A, result.p_ACa, 1.0), (result.id_B, result.p_BCb, -1.0)):
            body, X_BG = self._frames[geometry_id]
            J = plant.CalcJacobianTranslationalVelocity(
                context, JacobianWrtVariable.kV, body.body_frame(), X_BG.multiply(p_GC), world, world
            )
            gradient += sign * (result.nhat_BA_W @ J)
        return gradient


def _side(body: str) -> str | None:
    """The arm a body belongs to (None: the torso, pedestal or head)."""
    if body.startswith(("right_", "r_gripper")):
        return "right"
    if body.startswith(("left_", "l_gripper")):
        return "left"
    return None


def _other(pair: SelfCollisionPair, side: str) -> str | None:
    """The body of ``pair`` that is not ``side``'s own (None when both are)."""
    if _side(pair.body_a) != side:
        return pair.body_a
    if _side(pair.body_b) != side:
        return pair.body_b
    return pair.body_b  # the arm's own link (a within-arm pair)
