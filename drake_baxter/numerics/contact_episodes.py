"""Collisions as a human observer counts them, from the plant's contact pairs (thesis chapter 6
notes "the number of collisions" per task).

Each body of the scene has a role: ``robot`` (Baxter's links and grippers), ``static`` (the world,
obstacle boxes and welded scene models), ``object`` (a free object) or ``target`` (a free object the
task grasps). At one instant a contact pair is a **collision** when

- the robot touches a static model or a non-target object (touching a target is the grasp), or
- a *held* target (one the robot touches at that instant) touches a non-target object (knocking
  over a red bottle with the white one); setting it down on a table or shelf is not a collision.

**Episodes**: a run's collision count is the number of onsets, an onset being a colliding sample
after at least ``min_gap_s`` (default 0.3 s, about a human's reaction time) without any collision,
the gap measured from the last colliding sample before it; the first colliding sample is an onset. A
grazing contact that flickers on and off within 0.3 s is one collision, as an observer would say.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from drake_baxter.errors import ConfigurationError
from drake_baxter.validation import positive_finite

__all__ = ["EPISODE_GAP_S", "ROLES", "colliding_pairs", "collision_metrics", "episode_onsets", "episode_summary"]

ROLES = ("robot", "static", "object", "target")
#: Contact-free time that separates two collision episodes [s].
EPISODE_GAP_S = 0.3

Party = tuple[str, str]  # (role, name)


def colliding_pairs(pairs: Iterable[tuple[Party, Party]]) -> list[tuple[str, str]]:
    """The (name, name) pairs of one instant's contact ``pairs`` that are collisions (module rule),
    sorted, each once, the robot's or the held target's name first."""
    pairs = [tuple(pair) for pair in pairs]
    for pair in pairs:
        for role, _ in pair:
            if role not in ROLES:
                raise ConfigurationError(f"contact role must be one of {ROLES}, got {role!r}")
    held = {
        name for a, b in pairs for (role, name), (other, _) in ((a, b), (b, a)) if role == "target" and other == "robot"
    }
    found = set()
    for a, b in pairs:
        for (role, name), (other_role, other) in ((a, b), (b, a)):
            if role == "robot" and other_role in ("static", "object"):
                found.add((name, other))
            elif role == "target" and name in held and other_role == "object":
                found.add((name, other))
    return sorted(found)


def episode_onsets(t, colliding, min_gap_s: float = EPISODE_GAP_S) -> np.ndarray:
    """Times of the collision onsets of a sampled run: ``t`` increasing [s], ``colliding`` one bool per
    sample; the first sample of a run of colliding samples is an onset when the last colliding sample
    before it is at least ``min_gap_s`` earlier, or there is none."""
    t = np.asarray(t, dtype=float)
    colliding = np.asarray(colliding, dtype=bool)
    positive_finite(min_gap_s, "min_gap_s")
    if t.ndim != 1 or colliding.shape != t.shape:
        raise ConfigurationError(
            f"t and colliding must be 1-D of one length, got shapes {t.shape} and {colliding.shape}"
        )
    if not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise ConfigurationError("t must be finite and strictly increasing")
    previous = np.concatenate([[False], colliding[:-1]])
    rising = np.flatnonzero(colliding & ~previous)  # the first sample of each run of colliding samples
    if rising.size == 0:
        return t[rising]
    last_before = np.flatnonzero(colliding)  # per rising edge, the colliding sample just before it
    gaps = t[rising[1:]] - t[last_before[np.searchsorted(last_before, rising[1:]) - 1]]
    return t[rising[np.concatenate([[True], gaps >= min_gap_s])]]


def episode_summary(t, colliding, min_gap_s: float = EPISODE_GAP_S) -> dict:
    """Run-metrics fields: ``collision_episodes`` (count), ``collision_onsets_s`` (their times) and
    ``collision_time_s`` (sampled time in collision: colliding samples x the median sample step)."""
    onsets = episode_onsets(t, colliding, min_gap_s)
    t = np.asarray(t, dtype=float)
    step = float(np.median(np.diff(t))) if t.size > 1 else 0.0
    return {
        "collision_episodes": int(onsets.size),
        "collision_onsets_s": [float(x) for x in onsets],
        "collision_time_s": float(np.count_nonzero(colliding) * step),
    }


def collision_metrics(t, pairs, min_gap_s: float = EPISODE_GAP_S) -> dict:
    """The ``collisions`` section of a task scene's summary, from the robot station's ContactRecorder
    (``samples()``: times and colliding pairs per sample): episodes as :func:`episode_summary`
    counts them, their onsets, the time in collision and which pairs collided."""
    metrics = episode_summary(t, [bool(sample) for sample in pairs], min_gap_s)
    metrics["episode_gap_s"] = float(min_gap_s)
    metrics["colliding_pairs"] = sorted({f"{a} / {b}" for sample in pairs for a, b in sample})
    return metrics
