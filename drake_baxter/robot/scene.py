"""A task scene in the robot's plant: static models welded to the world and free objects.

A scenario's ``scene`` (:class:`drake_baxter.scenario.SceneConfig`) names model files of
``models/scenes/`` (SDFormat): ``models`` are welded to the world at ``X_WM`` by their model
frame, ``objects`` are single-body models left free, starting at ``X_WO`` (they fall, slide and are
grasped; nothing is welded to a gripper). Each model instance is named by the entry's ``name``
(``Parser(plant, name)`` scopes it: ``white_bottle::bottle_white``), so one file can appear twice.

:func:`check_scene_at_start` is the scene's check on the plant a run builds (the robot station runs
it): objects that overlap anything (each other, the static models, an obstacle box, the robot at its
start pose) and objects out of both arms' reach are each a ConfigurationError, as are files that do
not load in :func:`add_scene`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import ModelInstanceIndex, RigidBody

from drake_baxter.errors import ConfigurationError, PlantCheckError
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import READY_POSE, models_dir

__all__ = [
    "SCENE_SUFFIXES",
    "START_PENETRATION_TOLERANCE_M",
    "SceneInstances",
    "add_scene",
    "arm_reach_m",
    "check_obstacles_at_start",
    "check_scene_at_start",
    "scene_file",
    "scene_files",
    "scene_object_bodies",
    "watched_bodies",
]

#: Model files a scene may load (SDFormat: each model has its model frame ``__model__``).
SCENE_SUFFIXES = (".sdf",)
#: Deepest overlap at the start that still counts as "resting on" [m]: a bottle stands on a table
#: at zero distance, which the penetration query may report as a few micrometres either way.
START_PENETRATION_TOLERANCE_M = 1e-4


def scene_dir() -> Path:
    """The folder of the scene models, ``models/scenes/``."""
    return models_dir() / "scenes"


def scene_files() -> list[str]:
    """The model files a scene may name."""
    return sorted(path.name for path in scene_dir().iterdir() if path.suffix in SCENE_SUFFIXES)


def scene_file(name: str, where: str) -> Path:
    """The path of scene model ``name`` (a file name in models/scenes/); ConfigurationError naming
    ``where`` and the known files if there is none."""
    if not isinstance(name, str) or Path(name).name != name or name not in scene_files():
        raise ConfigurationError(f"{where}: unknown scene model file {name!r}; models/scenes/ has {scene_files()}")
    return scene_dir() / name


def X_from_pose(pose) -> RigidTransform:
    """A scenario PoseConfig (xyz [m], rpy [rad]) as a RigidTransform."""
    return RigidTransform(RollPitchYaw(np.asarray(pose.rpy, dtype=float)), np.asarray(pose.xyz, dtype=float))


@dataclass(frozen=True)
class SceneInstances:
    """What :func:`add_scene` added: entry name -> model instance, and each free object's body."""

    models: dict[str, ModelInstanceIndex]
    objects: dict[str, ModelInstanceIndex]
    object_bodies: dict[str, RigidBody]
    #: Names of the objects the task grasps (``target: true``): not obstacles, not collisions.
    targets: frozenset[str]
    #: The static models' bodies the task touches (``targets`` of a model entry), by body name.
    target_parts: dict[str, RigidBody]


def _parse(plant: MultibodyPlant, entry, where: str) -> ModelInstanceIndex:
    path = scene_file(entry.file, f"{where}.file")
    try:
        instances = Parser(plant, entry.name).AddModels(str(path))
    except RuntimeError as error:  # Drake's parser: malformed XML, a missing field, ...
        raise ConfigurationError(f"{where}.file: {entry.file} does not load: {str(error).splitlines()[0]}") from None
    if len(instances) != 1:
        raise ConfigurationError(f"{where}.file: {entry.file} holds {len(instances)} models; a scene entry is one")
    return instances[0]


def add_scene(plant: MultibodyPlant, scene, where: str = "scene") -> SceneInstances:
    """Adds ``scene`` (a SceneConfig) to ``plant`` (not finalized): each model welded at X_WM by its
    model frame, each object free with its default pose X_WO. An empty scene adds nothing. A bad
    entry is a ConfigurationError whose message starts with ``where``."""
    models, objects, bodies, parts = {}, {}, {}, {}
    for i, entry in enumerate(scene.models):
        instance = _parse(plant, entry, f"{where}.models[{i}]")
        plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("__model__", instance), X_from_pose(entry.X_WM))
        models[entry.name] = instance
        for name in entry.targets:
            if not plant.HasBodyNamed(name, instance):
                have = sorted(plant.get_body(index).name() for index in plant.GetBodyIndices(instance))
                raise ConfigurationError(
                    f"{where}.models[{i}].targets: {entry.file} has no body {name!r}; its bodies are {', '.join(have)}"
                )
            parts[name] = plant.GetBodyByName(name, instance)
    for i, entry in enumerate(scene.objects):
        instance = _parse(plant, entry, f"{where}.objects[{i}]")
        body_indices = plant.GetBodyIndices(instance)
        if len(body_indices) != 1:
            raise ConfigurationError(
                f"{where}.objects[{i}].file: {entry.file} has {len(body_indices)} bodies; "
                "a free object is one rigid body"
            )
        body = plant.get_body(body_indices[0])
        plant.SetDefaultFloatingBaseBodyPose(body, X_from_pose(entry.X_WO))
        objects[entry.name], bodies[entry.name] = instance, body
    targets = frozenset(entry.name for entry in scene.objects if entry.target)
    return SceneInstances(models=models, objects=objects, object_bodies=bodies, targets=targets, target_parts=parts)


def watched_bodies(plant: MultibodyPlant, scene) -> dict[str, RigidBody]:
    """What a task's operator and detector watch: each free object (by entry name) and each static
    model's target body (by body name)."""
    parts = {
        name: plant.GetBodyByName(name, _entry_instance(plant, entry))
        for entry in scene.models
        for name in entry.targets
    }
    return {**scene_object_bodies(plant, scene), **parts}


def check_obstacles_at_start(
    diagram,
    plant: MultibodyPlant,
    scene_graph,
    arms,
    q0: dict[str, np.ndarray],
    obstacles,
    where: str = "scenario field obstacles",
) -> None:
    """Refuses, as ConfigurationError (its message starting with ``where``), an obstacle box (of
    ``obstacles``, the scenario's) overlapping the robot (any of Baxter's collision geometry the box is
    not filtered against) deeper than START_PENETRATION_TOLERANCE_M with the arms at ``q0`` (side -> q
    [rad]; the others at the ready pose): the plant would report a collision from the first step and
    shove the arm out. ``plant`` and ``scene_graph`` are the run's, in ``diagram`` (checked in a context
    of its own). (The end-effector sphere of the collision feedback is checked by the scenario itself.)"""
    if not obstacles:
        return
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    for side in spec.SIDES:
        plant.SetPositions(plant_context, arms[side], q0.get(side, READY_POSE[side]))
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    inspector = query.inspector()
    boxes = {f"obstacle_{box.name}": i for i, box in enumerate(obstacles)}
    for pair in query.ComputePointPairPenetration():
        ids = (pair.id_A, pair.id_B)
        names = [inspector.GetName(geometry) for geometry in ids]
        owners = [_owner_names(plant, inspector, geometry) for geometry in ids]
        for k in (0, 1):
            if names[k] in boxes and owners[1 - k].startswith("baxter") and pair.depth > START_PENETRATION_TOLERANCE_M:
                i = boxes[names[k]]
                raise PlantCheckError(
                    f"{where}[{i}]: box {obstacles[i].name!r} overlaps {owners[1 - k]} by "
                    f"{pair.depth * 1000:.1f} mm at the start (arms at their q0); move the box or the arm's q0 so "
                    "they start apart"
                )


def scene_object_bodies(plant: MultibodyPlant, scene) -> dict[str, RigidBody]:
    """Each free object's body in a plant built with ``scene`` (by its entry name)."""
    bodies = {}
    for entry in scene.objects:
        (index,) = plant.GetBodyIndices(_entry_instance(plant, entry))
        bodies[entry.name] = plant.get_body(index)
    return bodies


def _entry_instance(plant: MultibodyPlant, entry) -> ModelInstanceIndex:
    """The model instance a scene entry added (scoped by the entry's name: ``name::model``)."""
    prefix = f"{entry.name}::"
    (instance,) = [
        ModelInstanceIndex(i)
        for i in range(plant.num_model_instances())
        if plant.GetModelInstanceName(ModelInstanceIndex(i)).startswith(prefix)
    ]
    return instance


def arm_reach_m(plant: MultibodyPlant, context, side: str) -> tuple[np.ndarray, float]:
    """(p_WS1, reach): one arm's s1 joint origin in world and the distance from it to the gripper tip
    with the arm stretched out (all joints 0, Baxter's arm straight) [m]. ``context`` is changed."""
    plant.SetPositions(context, plant.GetModelInstanceByName(f"baxter_{side}_arm"), np.zeros(7))
    p_WS1 = plant.GetJointByName(f"{side}_s1").frame_on_child().CalcPoseInWorld(context).translation()
    p_WTip = plant.GetFrameByName(f"{side}_gripper_tip").CalcPoseInWorld(context).translation()
    return p_WS1, float(np.linalg.norm(p_WTip - p_WS1))


def _owner_names(plant: MultibodyPlant, inspector, geometry_id) -> str:
    body = plant.GetBodyFromFrameId(inspector.GetFrameId(geometry_id))
    instance = plant.GetModelInstanceName(body.model_instance())
    return instance if body.index() != plant.world_body().index() else "an obstacle box"


def check_scene_at_start(
    diagram,
    plant: MultibodyPlant,
    scene_graph,
    scene,
    added: SceneInstances,
    arms,
    q0: dict[str, np.ndarray],
    where: str = "scene",
) -> None:
    """Refuses, as ConfigurationError (its message starting with ``where``): a free object of ``scene``
    farther from both arms' s1 joint than the arm reaches, and a scene model or object overlapping
    anything it can touch (deeper than START_PENETRATION_TOLERANCE_M) with the arms at ``q0`` (side ->
    q [rad]): another object, a static model, an obstacle box, the robot. ``plant`` and ``scene_graph``
    are the run's, built with ``scene`` (``added``: what add_scene added; ``arms``: Baxter's arm
    instances), in ``diagram`` (checked in a context of its own). (Static models,
    obstacle boxes and Baxter's torso are all welded to the world, so Drake filters the pairs among them.)"""
    if not scene.objects and not scene.models:
        return
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    shoulders = {side: arm_reach_m(plant, plant_context, side) for side in spec.SIDES}
    for i, entry in enumerate(scene.objects):
        p_WO = np.asarray(entry.X_WO.xyz, dtype=float)
        gaps = {side: float(np.linalg.norm(p_WO - p)) - reach for side, (p, reach) in shoulders.items()}
        if min(gaps.values()) > 0.0:
            raise PlantCheckError(
                f"{where}.objects[{i}]: {entry.name!r} at {p_WO.tolist()} is out of both arms' reach "
                f"({gaps['right'] * 1000:.0f} mm beyond the right arm's, "
                f"{gaps['left'] * 1000:.0f} mm beyond the left's, "
                f"{shoulders['right'][1]:.3f} m from the s1 joint to the gripper tip)"
            )

    for side, q in q0.items():
        plant.SetPositions(plant_context, arms[side], q)
    query = scene_graph.get_query_output_port().Eval(scene_graph.GetMyContextFromRoot(context))
    inspector = query.inspector()
    scene_names = set(added.objects) | set(added.models)
    for pair in query.ComputePointPairPenetration():
        names = [_owner_names(plant, inspector, pair.id_A), _owner_names(plant, inspector, pair.id_B)]
        entries = [name.split("::")[0] for name in names]
        if pair.depth > START_PENETRATION_TOLERANCE_M and scene_names & set(entries):
            mine = 0 if entries[0] in added.objects or entries[1] not in scene_names else 1  # an object first
            raise PlantCheckError(
                f"{where}: {entries[mine]!r} overlaps {names[1 - mine]} by {pair.depth * 1000:.1f} mm at the start "
                "(arms at their q0); move it so they start apart or resting on each other"
            )
