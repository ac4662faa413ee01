"""When a person's task attempt has failed: a task object fell (plain functions on a TaskState).

The thesis's last test (6.2): "if either the bottle or the basket falls, then the user fails the task,
and the task has to be restarted". A person cannot stand a fallen bottle up again with Baxter's
grippers, so the live study (jobs/study_live.py) restarts the scene whenever a task object (a scene
object with ``target: true``) has fallen, in any task, and counts a failure. Fallen, our definition
(the thesis's observers judged by eye): let go and still (success.released_and_still) and either
tipped more than ``FALLEN_TILT_DEG`` from how it stood at the start, or lying more than ``FALLEN_DROP_M``
below where it stood (it fell off the table or the shelf).
"""

from __future__ import annotations

import math

import numpy as np

from drake_baxter.tasks.success import TaskState, released_and_still

__all__ = ["FALLEN_DROP_M", "FALLEN_TILT_DEG", "fallen_objects"]

#: Tipped this far from its start orientation's vertical axis, it lies: fallen [deg] (ours).
FALLEN_TILT_DEG = 60.0
#: Lying this far below its start height, it fell off what it stood on [m] (ours: tables and shelves
#: here are 0.3 m and more above what lies under them).
FALLEN_DROP_M = 0.15


def fallen_objects(state: TaskState, start: TaskState, names) -> list[str]:
    """The objects of ``names`` that have fallen in ``state`` since ``start`` (module docstring)."""
    fallen = []
    for name in names:
        X, X0 = state.object(name), start.object(name)
        cos_tilt = float(np.clip(X[:3, 2] @ X0[:3, 2], -1.0, 1.0))
        tipped = cos_tilt < math.cos(math.radians(FALLEN_TILT_DEG))
        dropped = float(X0[2, 3] - X[2, 3]) > FALLEN_DROP_M
        if (tipped or dropped) and released_and_still(state, name):
            fallen.append(name)
    return fallen
