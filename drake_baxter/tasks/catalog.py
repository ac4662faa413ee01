"""The chapter 6 tasks by their thesis names: scenario, simulated operator's plan, success detector,
and what the plans and detectors read of a built plant."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from pydrake.geometry import Cylinder
from pydrake.multibody.tree import ModelInstanceIndex

from drake_baxter.errors import ConfigurationError
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.scene import scene_object_bodies, watched_bodies
from drake_baxter.scenario import SCENARIO_DIR
from drake_baxter.tasks.basket_plan import place_a_basket_plan
from drake_baxter.tasks.plans import SceneFacts, grip_a_bottle_plan, open_a_cabinet_plan
from drake_baxter.tasks.success import TaskState, basket_on_bookshelf, bottle_in_circle, bottle_on_shelf

__all__ = ["SCENE_FRAMES", "TASKS", "TaskSpec", "scene_facts", "task_named", "task_state"]

#: The scene frames the plans and detectors use (models/scenes/*.sdf).
SCENE_FRAMES = ("target_circle", "shelf_target", "door_closed", "top")


@dataclass(frozen=True)
class TaskSpec:
    """A task: its thesis name, its scenario in diagrams/, the simulated operator's plan (facts -> steps)
    and its success detector (TaskState -> bool)."""

    name: str
    scenario: str
    plan: Callable
    success: Callable

    @property
    def scenario_path(self) -> str:
        """Its scenario file, in diagrams/."""
        return str(SCENARIO_DIR / self.scenario)


TASKS = {
    spec_.name: spec_
    for spec_ in (
        TaskSpec("grip-a-bottle", "task_grip_bottle.yaml", grip_a_bottle_plan, bottle_in_circle),
        TaskSpec("grip-a-bottle-obstacles", "task_grip_bottle_obstacles.yaml", grip_a_bottle_plan, bottle_in_circle),
        TaskSpec("open-a-cabinet", "task_open_cabinet.yaml", open_a_cabinet_plan, bottle_on_shelf),
        TaskSpec("place-a-basket-on-bookshelf", "task_basket_bookshelf.yaml", place_a_basket_plan, basket_on_bookshelf),
    )
}


def task_named(name: str) -> TaskSpec:
    if name not in TASKS:
        raise ConfigurationError(f"unknown task {name!r}; the tasks are {', '.join(TASKS)}")
    return TASKS[name]


def _scene_frames(plant) -> dict:
    frames = {}
    for i in range(plant.num_model_instances()):
        instance = ModelInstanceIndex(i)
        for name in SCENE_FRAMES:
            if plant.HasFrameNamed(name, instance):
                frames[name] = plant.GetFrameByName(name, instance)
    return frames


def scene_facts(plant, scene_graph, context, scenario) -> SceneFacts:
    """The plans' view of the built scene: the fingertips in each tool, the named frames in world
    (welded: any context), each cylindrical object's half length (its collision cylinder), and each
    watched part's handle bar (a collision geometry named ``handle_bar``) in the part's frame."""
    inspector = scene_graph.model_inspector()
    half_lengths = {}
    for name, body in scene_object_bodies(plant, scenario.scene).items():
        shapes = [inspector.GetShape(g) for g in plant.GetCollisionGeometriesForBody(body)]
        cylinders = [shape for shape in shapes if isinstance(shape, Cylinder)]
        half_lengths[name] = cylinders[0].length() / 2 if len(cylinders) == 1 else 0.0
    handles = {}
    for name, body in watched_bodies(plant, scenario.scene).items():
        bars = [g for g in plant.GetCollisionGeometriesForBody(body) if inspector.GetName(g).endswith("handle_bar")]
        if len(bars) == 1:
            handles[name] = inspector.GetPoseInFrame(bars[0]).translation()
    X_ToolTip = {
        side: plant.GetFrameByName(f"{side}_gripper_tip")
        .CalcPose(context, plant.GetFrameByName(f"{side}_gripper"))
        .GetAsMatrix4()
        for side in spec.SIDES
    }
    frames = {name: frame.CalcPoseInWorld(context).GetAsMatrix4() for name, frame in _scene_frames(plant).items()}
    return SceneFacts(X_ToolTip=X_ToolTip, frames=frames, half_lengths=half_lengths, handles=handles)


def task_state(plant, context, bodies: dict, facts: SceneFacts) -> TaskState:
    """The detectors' view of the plant in ``context``; ``bodies``: watched_bodies'."""
    objects = {name: plant.EvalBodyPoseInWorld(context, body).GetAsMatrix4() for name, body in bodies.items()}
    speeds = {
        name: float(np.linalg.norm(plant.EvalBodySpatialVelocityInWorld(context, body).translational()))
        for name, body in bodies.items()
    }
    tips = {
        side: plant.GetFrameByName(f"{side}_gripper_tip").CalcPoseInWorld(context).translation() for side in spec.SIDES
    }
    door = plant.GetJointByName("door_hinge") if plant.HasJointNamed("door_hinge") else None
    return TaskState(
        objects=objects,
        speeds=speeds,
        tips=tips,
        frames=facts.frames,
        half_lengths=facts.half_lengths,
        door_angle=None if door is None else float(door.GetOnePosition(context)),
    )
