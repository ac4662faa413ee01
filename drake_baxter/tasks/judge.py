"""TaskJudge: a task's success detector watching a running teleoperation diagram (the simulated
operator's runs and a person's live ones alike)."""

from __future__ import annotations

import numpy as np

from drake_baxter.robot.scene import watched_bodies
from drake_baxter.tasks.catalog import scene_facts, task_named, task_state

__all__ = ["CHECK_S", "SUCCESS_HOLD_S", "TaskJudge", "diverged", "diverged_message"]

#: The detector must hold this long without a break for a success [s] (the object stays put).
SUCCESS_HOLD_S = 1.0
#: How often a run checks the detector [simulated s].
CHECK_S = 0.1
#: What Drake's refusals of a non-finite state say (SceneGraph on a pose, the contact solver on its cost).
DIVERGED_WORDS = ("non-finite", "NaN")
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

    def obstacles_moved(self, scenario) -> dict:
        """How far each free object the task does not grasp (``target: false``) is from where it stood, at
        the last check [m]: what a collision knocked over or pushed."""
        if not self.trace:
            return {}
        first, last = self.trace[0][2], self.trace[-1][2]
        return {entry.name: float(np.linalg.norm(last[entry.name] - first[entry.name]))
                for entry in scenario.scene.objects if not entry.target and entry.name in last}


def diverged(error: BaseException) -> bool:
    """Whether ``error`` is Drake refusing a non-finite state: the physics diverged (no input's fault)."""
    return isinstance(error, RuntimeError) and any(word in str(error) for word in DIVERGED_WORDS)


def diverged_message(t: float, trace: list) -> str:
    """What to say when the physics went non-finite at ``t``: which objects were, at the detector's last
    look (``trace``: a TaskJudge's, or none), far from where they started or already not finite."""
    far = []
    if trace:
        first, last = trace[0][2], trace[-1][2]
        for name, p in last.items():
            moved = float(np.linalg.norm(p - first[name]))
            if not np.isfinite(moved):
                far.append(f"{name} not finite")
            elif moved > FAR_M:
                far.append(f"{name} {moved:.0f} m from its start")
    seen = f" (at t = {trace[-1][0]:.1f} s: {', '.join(far)})" if far else ""
    return f"the simulation diverged at t = {t:.3f} s: a body's pose became non-finite{seen}"
