"""What the scene's real geometry gives back: the operator's collision force from SceneGraph's
signed distances (SceneGraphFeedbackEstimator, beside the thesis's sphere-box one) and the record
of the plant's contacts for counting collisions (ContactRecorder).

The estimator keeps the thesis's end effector, a sphere of radius r at the tool point p_WEo_W, and
measures it against every geometry of the scene that is not the robot's nor a target object's:
``QueryObject.ComputeSignedDistanceToPoint`` gives, per geometry, the point's signed distance phi
and its gradient n (the outward normal at the nearest point); the sphere's signed distance is
phi - r, and each geometry it touches adds the thesis's force (``numerics/collision.py``
FORCE_MODELS: constant F, or k x penetration) along n. On a box this is exactly the sphere-box
estimator's distance and force (face, edge, corner and inside regions alike); on a cylinder, a
sphere or a cabinet of several boxes it is what the box approximation cannot give. Shapes:
SceneGraph's point query takes every primitive (box, cylinder, sphere, capsule, ellipsoid, half
space); the scene models use only those.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import QueryObject
from pydrake.multibody.plant import ContactResults, MultibodyPlant
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.framework import BasicVector, Context, LeafSystem, ValueProducer

from drake_baxter.errors import CommandError, ConfigurationError
from drake_baxter.numerics.collision import CollisionFeedback, validate_feedback_parameters
from drake_baxter.numerics.contact_episodes import ROLES, colliding_pairs
from drake_baxter.validation import finite_vector, positive_finite

__all__ = ["ContactRecorder", "SceneGraphFeedbackEstimator", "body_roles", "feedback_from_point_distances"]

#: The estimator first asks for the geometries within this beyond the last nearest obstacle [m].
NEAR_FIRST_M = 0.05


def feedback_from_point_distances(
    distances: Iterable[tuple[float, np.ndarray, str]],
    radius: float,
    *,
    model: str,
    constant_force_N: float,
    stiffness_N_per_m: float,
    max_force_N: float,
    no_obstacle_distance: float,
) -> CollisionFeedback:
    """The collision feedback of a sphere of ``radius`` whose centre has signed distance ``phi`` [m] and
    gradient ``n_W`` (unit) to each named geometry of ``distances`` [(phi, n_W, name)]: as
    :func:`drake_baxter.numerics.collision.feedback_force` does for boxes (per geometry in contact,
    constant_force_N or stiffness x penetration along n_W; the sum saturated to max_force_N)."""
    force_W, nearest, nearest_name, in_contact = np.zeros(3), float(no_obstacle_distance), None, False
    for phi, n_W, name in distances:
        signed_distance = float(phi) - radius
        if nearest_name is None or signed_distance < nearest:
            nearest, nearest_name = signed_distance, name
        if signed_distance <= 0.0:
            in_contact = True
            force_W += (constant_force_N if model == "constant" else -stiffness_N_per_m * signed_distance) * np.asarray(
                n_W
            )
    norm = float(np.linalg.norm(force_W))
    if norm > max_force_N:
        force_W *= max_force_N / norm
    return CollisionFeedback(force_W, nearest, in_contact, nearest_name)


class SceneGraphFeedbackEstimator(LeafSystem):
    """Force feedback for one end-effector sphere against the scene's geometry, by SceneGraph.

    Direct feedthrough, stateless, like CollisionFeedbackEstimator (same output ports, same meaning);
    one cache entry per input value feeds all outputs. A non-finite position gives the safe outputs
    (zero force, distance 0, contact 0).

    .. pydrake_system::

        name: SceneGraphFeedbackEstimator
        input_ports:
        - p_WEo_W
        - query_object
        output_ports:
        - force_W
        - distance
        - contact
        - feedback
    """

    def __init__(
        self,
        ignored_geometries: Iterable,
        radius: float,
        model: str,
        constant_force_N: float = 0.88,
        stiffness_N_per_m: float = 200.0,
        max_force_N: float = 3.3,
        no_obstacle_distance: float = 10.0,
    ):
        """``ignored_geometries``: GeometryIds that are no obstacle (the robot's, the targets'); the
        force parameters as CollisionFeedbackEstimator's (ConfigurationError when bad)."""
        super().__init__()
        validate_feedback_parameters(
            radius, (), model, constant_force_N, stiffness_N_per_m, max_force_N, no_obstacle_distance
        )
        self._ignored = frozenset(ignored_geometries)
        self._guess_m = 0.0  # the last nearest obstacle's signed distance [m] (_calc)
        self._parameters = dict(
            radius=float(radius),
            model=model,
            constant_force_N=constant_force_N,
            stiffness_N_per_m=stiffness_N_per_m,
            max_force_N=max_force_N,
            no_obstacle_distance=no_obstacle_distance,
        )
        self._position_port = self.DeclareVectorInputPort("p_WEo_W", 3)
        self._query_port = self.DeclareAbstractInputPort("query_object", AbstractValue.Make(QueryObject()))
        self._cache = self.DeclareCacheEntry(
            "scene feedback",
            ValueProducer(allocate=AbstractValue.Make(self._unknown()).Clone, calc=self._calc),
            prerequisites_of_calc={self.all_input_ports_ticket()},
        )
        ticket = {self._cache.ticket()}
        self.DeclareVectorOutputPort(
            "force_W", 3, lambda c, out: out.SetFromVector(self._cache.Eval(c).force_W), prerequisites_of_calc=ticket
        )
        self.DeclareVectorOutputPort(
            "distance",
            1,
            lambda c, out: out.SetAtIndex(0, self._cache.Eval(c).min_signed_distance),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort(
            "contact",
            1,
            lambda c, out: out.SetAtIndex(0, float(self._cache.Eval(c).in_contact)),
            prerequisites_of_calc=ticket,
        )
        self.DeclareVectorOutputPort("feedback", 5, self._calc_stacked, prerequisites_of_calc=ticket)

    @property
    def ignored_geometries(self) -> frozenset:
        """The GeometryIds that are no obstacle."""
        return self._ignored

    @staticmethod
    def _unknown() -> CollisionFeedback:
        return CollisionFeedback(np.zeros(3), 0.0, False, None)

    def _calc(self, context: Context, value: AbstractValue) -> None:
        try:
            p_WE = finite_vector(self._position_port.Eval(context), "p_WEo_W", error=CommandError)
        except CommandError:
            value.set_value(self._unknown())
            return
        query = self._query_port.Eval(context)
        # First only the geometries within a little more than the last nearest obstacle's distance: when
        # one is there, it is the nearest, and only those can touch the sphere, so the result is the one
        # asking for all would give (most geometries are the robot's). Else all. The guess is a cost
        # only, never a result: any context gives the same outputs.
        radius, far = self._parameters["radius"], self._parameters["no_obstacle_distance"]
        distances = self._obstacle_distances(query, p_WE, min(far, radius + self._guess_m + NEAR_FIRST_M))
        if not distances:
            distances = self._obstacle_distances(query, p_WE, far)
        feedback = feedback_from_point_distances(distances, **self._parameters)
        self._guess_m = max(feedback.min_signed_distance, 0.0)
        value.set_value(feedback)

    def _obstacle_distances(self, query, p_WE: np.ndarray, threshold: float) -> list:
        inspector = query.inspector()
        # A gradient Drake cannot define (a point on a medial axis of some shapes) pushes nowhere.
        return [
            (d.distance, d.grad_W if np.all(np.isfinite(d.grad_W)) else np.zeros(3), inspector.GetName(d.id_G))
            for d in query.ComputeSignedDistanceToPoint(p_WE, threshold)
            if d.id_G not in self._ignored and math.isfinite(d.distance)
        ]

    def _calc_stacked(self, context: Context, output: BasicVector) -> None:
        feedback = self._cache.Eval(context)
        output.SetFromVector(
            np.concatenate([feedback.force_W, [feedback.min_signed_distance, float(feedback.in_contact)]])
        )


def body_roles(
    plant: MultibodyPlant,
    robot_instances: Iterable,
    objects: dict,
    targets: Iterable[str],
    target_parts: dict | None = None,
) -> dict:
    """Body index -> (role, name) for the contact counter (numerics/contact_episodes.py's roles): the
    robot's bodies by instance name, objects by entry name (``target`` for the targets), the static
    models' ``target_parts`` (name -> body: a door to open) ``target`` by name, everything else
    ``static`` (the world, obstacle boxes, welded scene models) by instance name."""
    robot, targets = set(robot_instances), set(targets)
    instance_of_object = {instance: name for name, instance in objects.items()}
    part_of_body = {body.index(): name for name, body in (target_parts or {}).items()}
    roles = {}
    for index in range(plant.num_bodies()):
        body = plant.get_body(BodyIndex(index))
        instance = body.model_instance()
        if body.index() in part_of_body:
            roles[body.index()] = ("target", part_of_body[body.index()])
        elif instance in robot:
            roles[body.index()] = ("robot", plant.GetModelInstanceName(instance))
        elif instance in instance_of_object:
            name = instance_of_object[instance]
            roles[body.index()] = ("target" if name in targets else "object", name)
        else:
            roles[body.index()] = ("static", plant.GetModelInstanceName(instance))
    return roles


class ContactRecorder(LeafSystem):
    """Records, at ``rate_hz``, which contacts of the plant are collisions (contact_episodes' rule).

    Input ``contact_results`` (the plant's). After a run, :meth:`samples` gives the sample times and
    per sample the sorted colliding (name, name) pairs; ``analysis.run_metrics.collision_metrics``
    counts them. Point and hydroelastic contacts both count. The record lives in this object, not in
    the context (a growing list in abstract state would be copied every step): one run per diagram.
    """

    def __init__(self, plant: MultibodyPlant, roles: dict, rate_hz: float):
        super().__init__()
        positive_finite(rate_hz, "rate_hz")
        for role, _ in roles.values():
            if role not in ROLES:
                raise ConfigurationError(f"role must be one of {ROLES}, got {role!r}")
        self._roles = dict(roles)
        # Hydroelastic contacts name geometries, point contacts bodies: map geometries to their bodies.
        self._body_of_geometry = {
            geometry: index
            for index in roles
            for geometry in plant.GetCollisionGeometriesForBody(plant.get_body(index))
        }
        self._port = self.DeclareAbstractInputPort("contact_results", AbstractValue.Make(ContactResults()))
        self._t: list[float] = []
        self._pairs: list[list[tuple[str, str]]] = []
        self.DeclarePeriodicPublishEvent(1.0 / rate_hz, 0.0, self._record)

    def _record(self, context: Context) -> None:
        results = self._port.Eval(context)
        bodies = [
            (results.point_pair_contact_info(i).bodyA_index(), results.point_pair_contact_info(i).bodyB_index())
            for i in range(results.num_point_pair_contacts())
        ]
        for i in range(results.num_hydroelastic_contacts()):
            surface = results.hydroelastic_contact_info(i).contact_surface()
            bodies.append((self._body_of_geometry[surface.id_M()], self._body_of_geometry[surface.id_N()]))
        self._t.append(context.get_time())
        self._pairs.append(colliding_pairs((self._roles[a], self._roles[b]) for a, b in bodies))

    def samples(self) -> tuple[np.ndarray, list[list[tuple[str, str]]]]:
        """(t [s], colliding pairs per sample) recorded so far."""
        return np.asarray(self._t), list(self._pairs)
