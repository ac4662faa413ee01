"""When a chapter 6 task is done: success detectors on a state of the scene (plain functions).

A detector reads a :class:`TaskState`: the free objects' poses and speeds, the fingertips'
positions, the scene's named frames and the door's angle. Every task ends with its objects let go
and still, so each detector also asks that no fingertip centre is within ``RELEASED_M`` of where the
placed object is held (its centre; the basket's handles) and that it moves slower than ``STILL_M_S``. Thresholds are
stated assumptions (the
thesis's observers judged by eye):

- grip-a-bottle (both versions): the bottle stands (its axis within ``UPRIGHT_DEG`` of vertical) with
  its bottom centre inside the target circle (``models/scenes/table.sdf``: radius 0.08 m) and on the
  table (within ``RESTING_M``).
- open-a-cabinet: the door is open at least ``DOOR_OPEN_RAD`` and the bottle stands on the higher
  shelf's marked square (its bottom centre within ``SHELF_HALF_M`` of the frame ``shelf_target``).
- place-a-basket-on-bookshelf: the bottle is inside the basket (its centre within the basket's inner
  half-extents, above its floor) and the basket's floor rests on the top shelf (``top``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drake_baxter.errors import ConfigurationError

__all__ = [
    "DOOR_OPEN_RAD",
    "RELEASED_M",
    "STILL_M_S",
    "TaskState",
    "UPRIGHT_DEG",
    "basket_on_bookshelf",
    "bottle_in_circle",
    "bottle_on_shelf",
    "released_and_still",
]

UPRIGHT_DEG = 20.0
RESTING_M = 0.01
RELEASED_M = 0.06
STILL_M_S = 0.02
DOOR_OPEN_RAD = math.radians(60.0)
#: The target circle's radius (table.sdf's visual) [m].
CIRCLE_RADIUS_M = 0.08
#: The half-extents of the higher shelf's marked target square around shelf_target, x and y (cabinet.sdf) [m].
SHELF_HALF_M = np.array([0.08, 0.08])
#: The bookshelf's top surface half-extents around ``top`` (bookshelf.sdf: 0.3 x 0.9 m) [m].
TOP_HALF_M = np.array([0.15, 0.45])
#: The basket's inner half-extents, x and y, and its wall height (basket.sdf) [m].
BASKET_INNER_HALF_M, BASKET_HEIGHT_M = np.array([0.12, 0.17]), 0.15
#: Its handle bars' centres in its frame (basket.sdf), right then left [m]: where it is held, so where
#: "released" is measured.
BASKET_HANDLES_B = np.array([[0.0, -0.145, 0.216], [0.0, 0.145, 0.216]])


@dataclass(frozen=True)
class TaskState:
    """The scene at one instant: ``objects`` (name -> X_WO, 4x4), ``speeds`` (name -> |v| [m/s]),
    ``tips`` (side -> p_WTip [m]), ``frames`` (name -> X_W, 4x4), ``half_lengths`` (object -> [m]),
    ``door_angle`` [rad] (None without a door)."""

    objects: dict
    speeds: dict
    tips: dict
    frames: dict
    half_lengths: dict
    door_angle: float | None = None

    def object(self, name: str) -> np.ndarray:
        if name not in self.objects:
            raise ConfigurationError(f"the scene has no object named {name!r}")
        return np.asarray(self.objects[name], dtype=float)

    def frame(self, name: str) -> np.ndarray:
        if name not in self.frames:
            raise ConfigurationError(f"the scene has no frame named {name!r}")
        return np.asarray(self.frames[name], dtype=float)


def _upright(X_WO: np.ndarray) -> bool:
    return float(X_WO[2, 2]) >= math.cos(math.radians(UPRIGHT_DEG))


def _bottom(state: TaskState, name: str) -> np.ndarray:
    X = state.object(name)
    return X[:3, 3] - state.half_lengths[name] * X[:3, 2]


def released_and_still(state: TaskState, name: str, held_at_O=None) -> bool:
    """No fingertip within RELEASED_M of where the object is held (``held_at_O``: points in its frame;
    default its origin), and it moves slower than STILL_M_S."""
    X = state.object(name)
    points = [X[:3, 3]] if held_at_O is None else [X[:3, :3] @ p + X[:3, 3] for p in np.asarray(held_at_O)]
    return state.speeds[name] < STILL_M_S and all(
        np.linalg.norm(np.asarray(tip) - p) > RELEASED_M for tip in state.tips.values() for p in points
    )


def bottle_in_circle(state: TaskState, bottle: str = "white_bottle") -> bool:
    """grip-a-bottle's goal (module docstring)."""
    circle = state.frame("target_circle")
    bottom = _bottom(state, bottle)
    offset = circle[:3, :3].T @ (bottom - circle[:3, 3])
    return (
        _upright(state.object(bottle))
        and float(np.hypot(offset[0], offset[1])) <= CIRCLE_RADIUS_M
        and abs(offset[2]) <= RESTING_M
        and released_and_still(state, bottle)
    )


def bottle_on_shelf(state: TaskState, bottle: str = "white_bottle") -> bool:
    """open-a-cabinet's goal (module docstring)."""
    if state.door_angle is None:
        raise ConfigurationError("open-a-cabinet needs the door's angle (a scene with cabinet.sdf)")
    shelf = state.frame("shelf_target")
    offset = shelf[:3, :3].T @ (_bottom(state, bottle) - shelf[:3, 3])
    return (
        state.door_angle >= DOOR_OPEN_RAD
        and _upright(state.object(bottle))
        and bool(np.all(np.abs(offset[:2]) <= SHELF_HALF_M))
        and abs(offset[2]) <= RESTING_M
        and released_and_still(state, bottle)
    )


def basket_on_bookshelf(state: TaskState, bottle: str = "white_bottle", basket: str = "basket") -> bool:
    """place-a-basket-on-bookshelf's goal (module docstring); the basket's origin is its floor's underside."""
    X_WB = state.object(basket)
    inside = X_WB[:3, :3].T @ (state.object(bottle)[:3, 3] - X_WB[:3, 3])
    top = state.frame("top")
    on_top = top[:3, :3].T @ (X_WB[:3, 3] - top[:3, 3])
    return (
        bool(np.all(np.abs(inside[:2]) <= BASKET_INNER_HALF_M))
        and 0.0 <= inside[2] <= BASKET_HEIGHT_M
        and _upright(X_WB)
        and bool(np.all(np.abs(on_top[:2]) <= TOP_HALF_M))
        and abs(on_top[2]) <= RESTING_M
        and released_and_still(state, basket, BASKET_HANDLES_B)
        and state.speeds[bottle] < STILL_M_S
    )
