"""The robot's plant: Baxter with its grippers, the obstacle boxes and a task scene, finalized.

Built from the scenario's parts (the plant's settings, the servo bandwidth, the obstacle boxes, the
scene), not from the scenario: the stations build it once per run and check its start there
(:func:`drake_baxter.robot.scene.check_scene_at_start`).
"""

from __future__ import annotations

import numpy as np
from pydrake.geometry import Box as BoxShape
from pydrake.geometry import CollisionFilterDeclaration, GeometrySet
from pydrake.multibody.plant import AddMultibodyPlant, CoulombFriction, MultibodyPlant
from pydrake.systems.framework import DiagramBuilder

from drake_baxter.robot.collision_geometry import filter_self_collision_capsules, register_self_collision_capsules
from drake_baxter.robot.model import BaxterInstances, add_baxter, filter_robot_self_collisions, set_servo_bandwidth
from drake_baxter.robot.scene import add_scene

__all__ = ["add_obstacles", "build_robot_plant"]

#: Coulomb friction of the obstacles (static, dynamic) [-].
_OBSTACLE_FRICTION = (0.5, 0.5)


def add_obstacles(plant: MultibodyPlant, boxes) -> None:
    """Welds each box (``name``, ``X_WB``, ``half_extents`` [m]: a numerics.collision.OrientedBox) to the
    world, for illustration and contact."""
    friction = CoulombFriction(*_OBSTACLE_FRICTION)
    for box in boxes:
        shape = BoxShape(*(2.0 * np.asarray(box.half_extents)))
        plant.RegisterVisualGeometry(
            plant.world_body(), box.X_WB, shape, f"obstacle_{box.name}", np.array([0.55, 0.45, 0.3, 1.0])
        )
        plant.RegisterCollisionGeometry(plant.world_body(), box.X_WB, shape, f"obstacle_{box.name}", friction)


def build_robot_plant(
    builder: DiagramBuilder, plant_config, *, servo_bandwidth_rad_s: float, boxes, scene, scene_where: str = "scene"
):
    """The finalized plant (``plant_config``: a MultibodyPlantConfig) in ``builder`` with Baxter, its
    grippers, the obstacle ``boxes`` (add_obstacles') and ``scene`` (a SceneConfig; its errors named
    from ``scene_where``, see add_scene). Returns (plant,
    scene_graph, Baxter's instances, the scene's instances)."""
    plant, scene_graph = AddMultibodyPlant(plant_config, builder)
    instances = add_baxter(plant, grippers=True)
    set_servo_bandwidth(plant, instances, servo_bandwidth_rad_s)
    add_obstacles(plant, boxes)
    added = add_scene(plant, scene, scene_where)
    register_self_collision_capsules(plant, instances)  # distance queries only: no contact (filtered below)
    plant.Finalize()
    filter_robot_self_collisions(plant, scene_graph, instances)
    filter_self_collision_capsules(plant, scene_graph)
    _filter_gripper_obstacle_contact(plant, scene_graph, instances)
    return plant, scene_graph, instances, added


def _filter_gripper_obstacle_contact(plant: MultibodyPlant, scene_graph, instances: BaxterInstances) -> None:
    """The grippers pass through the scenario's (world-welded) obstacles; free objects they do touch.

    The scenarios steer the ``{side}_gripper`` frame, the gripper's base, down to "just touching"
    an obstacle with the collision sphere, while the fingertips reach 0.1327 m further: until the
    planner's tool frame moves to the fingertips, fingers colliding with the table would stall the
    arm in every existing run."""
    fingers = GeometrySet()
    for instance in instances.grippers.values():
        for body_index in plant.GetBodyIndices(instance):
            fingers.Add(plant.GetCollisionGeometriesForBody(plant.get_body(body_index)))
    world = GeometrySet(plant.GetCollisionGeometriesForBody(plant.world_body()))
    scene_graph.collision_filter_manager().Apply(CollisionFilterDeclaration().ExcludeBetween(fingers, world))
