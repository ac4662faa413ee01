"""The chapter 6 success detectors on constructed scene states, and the task catalogue's refusals."""

import math

import numpy as np
import pytest

from drake_baxter.errors import ConfigurationError
from drake_baxter.tasks.catalog import TASKS, task_named
from drake_baxter.tasks.success import (
    BASKET_HANDLES_B,
    BASKET_HEIGHT_M,
    CIRCLE_RADIUS_M,
    DOOR_OPEN_RAD,
    RELEASED_M,
    STILL_M_S,
    UPRIGHT_DEG,
    TaskState,
    basket_on_bookshelf,
    bottle_in_circle,
    bottle_on_shelf,
)

HALF = 0.1  # the bottle's half length (bottle_white.sdf)


def _pose(p, tilt_rad=0.0):
    X = np.eye(4)
    c, s = math.cos(tilt_rad), math.sin(tilt_rad)
    X[:3, :3] = [[1, 0, 0], [0, c, -s], [0, s, c]]
    X[:3, 3] = p
    return X


CIRCLE = _pose([0.65, 0.35, -0.10])
FAR_TIPS = {"right": np.array([0.6, -0.8, 0.3]), "left": np.array([0.6, 0.8, 0.3])}


def _circle_state(p_bottle, tilt=0.0, speed=0.0, tips=None):
    return TaskState(
        objects={"white_bottle": _pose(p_bottle, tilt)},
        speeds={"white_bottle": speed},
        tips=FAR_TIPS if tips is None else tips,
        frames={"target_circle": CIRCLE},
        half_lengths={"white_bottle": HALF},
    )


def test_a_bottle_standing_in_the_circle_is_done_and_each_condition_matters():
    centre = np.array([0.65, 0.35, -0.10 + HALF])
    assert bottle_in_circle(_circle_state(centre))
    assert bottle_in_circle(_circle_state(centre + [CIRCLE_RADIUS_M * 0.99, 0, 0]))
    assert not bottle_in_circle(_circle_state(centre + [CIRCLE_RADIUS_M * 1.01, 0, 0]))  # outside
    assert not bottle_in_circle(_circle_state(centre + [0, 0, 0.05]))  # held above the table
    assert not bottle_in_circle(_circle_state(centre, tilt=math.radians(UPRIGHT_DEG + 1)))  # leaning over
    assert bottle_in_circle(_circle_state(centre, tilt=math.radians(UPRIGHT_DEG - 1)))  # leaning a little
    assert not bottle_in_circle(_circle_state(centre, speed=2 * STILL_M_S))  # still moving
    near = dict(FAR_TIPS, left=centre + [0, RELEASED_M * 0.9, 0])
    assert not bottle_in_circle(_circle_state(centre, tips=near))  # still in the gripper


def test_a_fallen_bottle_whose_centre_is_over_the_circle_is_not_done():
    """Lying down, its 'bottom' (centre minus half its axis) is not on the table where it lies."""
    lying = np.array([0.65, 0.35, -0.10 + 0.02])
    assert not bottle_in_circle(_circle_state(lying, tilt=math.pi / 2))


def _shelf_state(door, p_bottle):
    shelf = _pose([0.8, -0.3, -0.01])
    return TaskState(
        objects={"white_bottle": _pose(p_bottle)},
        speeds={"white_bottle": 0.0},
        tips=FAR_TIPS,
        frames={"shelf_target": shelf},
        half_lengths={"white_bottle": HALF},
        door_angle=door,
    )


def test_the_cabinet_is_done_with_the_door_open_and_the_bottle_on_the_higher_shelf():
    on_shelf = [0.8, -0.25, -0.01 + HALF]
    assert bottle_on_shelf(_shelf_state(DOOR_OPEN_RAD + 0.1, on_shelf))
    assert not bottle_on_shelf(_shelf_state(DOOR_OPEN_RAD - 0.1, on_shelf))  # door left shut
    assert not bottle_on_shelf(_shelf_state(1.5, [0.8, -0.3, -0.23]))  # still in the lower compartment
    assert not bottle_on_shelf(_shelf_state(1.5, [0.8, 0.1, -0.01 + HALF]))  # beside the shelf
    assert not bottle_on_shelf(_shelf_state(1.5, [0.8 + 0.1, -0.3, -0.01 + HALF]))  # on it, off the marked square
    with pytest.raises(ConfigurationError, match="door"):
        bottle_on_shelf(_shelf_state(None, on_shelf))


def _basket_state(p_basket, p_bottle, basket_speed=0.0, tips=FAR_TIPS):
    return TaskState(
        objects={"white_bottle": _pose(p_bottle), "basket": _pose(p_basket)},
        speeds={"white_bottle": 0.0, "basket": basket_speed},
        tips=tips,
        frames={"top": _pose([1.05, 0.0, 0.12])},
        half_lengths={"white_bottle": HALF, "basket": 0.0},
    )


def test_the_basket_task_is_done_with_the_bottle_in_the_basket_on_the_top_shelf():
    basket = np.array([1.05, 0.0, 0.12])
    inside = basket + [0.0, 0.05, 0.03]
    assert basket_on_bookshelf(_basket_state(basket, inside))
    assert not basket_on_bookshelf(_basket_state(basket, basket + [0.0, 0.3, 0.03]))  # the bottle beside it
    assert not basket_on_bookshelf(_basket_state(basket, basket + [0.0, 0.0, BASKET_HEIGHT_M + 0.1]))  # above it
    assert not basket_on_bookshelf(_basket_state(basket - [0, 0, 0.2], inside - [0, 0, 0.2]))  # below the shelf
    assert not basket_on_bookshelf(_basket_state(basket, inside, basket_speed=0.1))  # still moving
    # Still held: fingertips on the handles are 0.26 m from the basket's origin, but at its handles.
    on_handles = {side: basket + handle for side, handle in zip(("right", "left"), BASKET_HANDLES_B)}
    assert not basket_on_bookshelf(_basket_state(basket, inside, tips=on_handles))


def test_the_catalogue_names_the_thesiss_tasks_and_refuses_others():
    assert list(TASKS) == ["grip-a-bottle", "grip-a-bottle-obstacles", "open-a-cabinet", "place-a-basket-on-bookshelf"]
    with pytest.raises(ConfigurationError, match="unknown task 'open-the-fridge'.*grip-a-bottle"):
        task_named("open-the-fridge")
    with pytest.raises(ConfigurationError, match="no object named"):
        bottle_in_circle(TaskState({}, {}, FAR_TIPS, {"target_circle": CIRCLE}, {}))
    with pytest.raises(ConfigurationError, match="no frame named"):
        bottle_in_circle(
            _circle_state([0, 0, 0]).__class__(
                {"white_bottle": np.eye(4)}, {"white_bottle": 0.0}, FAR_TIPS, {}, {"white_bottle": HALF}
            )
        )
