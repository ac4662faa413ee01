"""TaskJudge: a task's success detector watching a running teleoperation diagram (the simulated
operator's runs and a person's live ones alike)."""

from __future__ import annotations

import numpy as np

from drake_baxter.robot.scene import watched_bodies
from drake_baxter.tasks.catalog import scene_facts, task_named, task_state

__all__ = ["CHECK_S", "SUCCESS_HOLD_S", "TaskJudge"]

#: The detector must hold this long without a break for a success [s] (the object stays put).
SUCCESS_HOLD_S = 1.0
#: How often a run checks the detector [simulated s].
CHECK_S = 0.1
#: An object this far from its start when the physics diverges is named in the message (beyond any scene) [m].
FAR_M = 5.0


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

    def moved_m(self) -> dict:
        """How far each watched object is from where it stood, at the last check [m] (inf if not finite)."""
        if not self.trace:
            return {}
        first, last = self.trace[0][2], self.trace[-1][2]
        return {name: float(np.nan_to_num(np.linalg.norm(p - first[name]), nan=np.inf)) for name, p in last.items()}

    def obstacles_moved(self, scenario) -> dict:
        """moved_m of each free object the task does not grasp (``target: false``): what a collision
        knocked over or pushed."""
        moved = self.moved_m()
        return {
            entry.name: moved[entry.name]
            for entry in scenario.scene.objects
            if not entry.target and entry.name in moved
        }

    def far_objects(self) -> str:
        """The objects farther than FAR_M from their start, or not finite, at the last check (what a
        divergence message names), or ""."""
        far = [
            f"{name} not finite" if not np.isfinite(m) else f"{name} {m:.0f} m from its start"
            for name, m in self.moved_m().items()
            if m > FAR_M
        ]
        return f"at t = {self.trace[-1][0]:.1f} s: {', '.join(far)}" if far else ""
