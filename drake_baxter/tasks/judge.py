"""TaskJudge: a task's success detector watching a running teleoperation diagram (the simulated
operator's runs and a person's live ones alike)."""

from __future__ import annotations

from drake_baxter.robot.scene import watched_bodies
from drake_baxter.tasks.catalog import scene_facts, task_named, task_state

__all__ = ["CHECK_S", "SUCCESS_HOLD_S", "TaskJudge"]

#: The detector must hold this long without a break for a success [s] (the object stays put).
SUCCESS_HOLD_S = 1.0
#: How often a run checks the detector [simulated s].
CHECK_S = 0.1


class TaskJudge:
    """Checks task ``name``'s detector on the plant (with its SceneGraph) of a built diagram whenever
    :meth:`check` is called; ``facts`` are the plant's SceneFacts, which the plans read too.

    ``success_t``: since when the detector has held without a break (None while it does not);
    ``trace``: per check (t, held, {object: p_WO}, door angle [rad] or None); ``done``: it has held SUCCESS_HOLD_S."""

    def __init__(self, name: str, scenario, plant, scene_graph):
        self.spec, self.plant = task_named(name), plant
        self.facts = scene_facts(plant, scene_graph, plant.CreateDefaultContext(), scenario)
        self.bodies = watched_bodies(plant, scenario.scene)
        self.success_t, self.last_t, self.trace = None, 0.0, []

    def check(self, root_context) -> bool:
        state = task_state(self.plant, self.plant.GetMyContextFromRoot(root_context), self.bodies, self.facts)
        held, t = bool(self.spec.success(state)), root_context.get_time()
        self.trace.append((t, held, {name: X[:3, 3].copy() for name, X in state.objects.items()}, state.door_angle))
        self.success_t = (self.success_t if self.success_t is not None else t) if held else None
        self.last_t = t
        return held

    @property
    def done(self) -> bool:
        return self.success_t is not None and self.last_t - self.success_t >= SUCCESS_HOLD_S - 1e-9
