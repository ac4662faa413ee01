"""The simulated operator's plan for place-a-basket-on-bookshelf (thesis 6.1), in the style of plans.py.

Assumed choreography (the thesis gives the task, not the moves): while the right gripper, pointing
down, goes above the bottle standing on the bookshelf's top (its open fingers CLEARANCE_M over the
bottle's top: the hand starts lower and rises there), the left one goes above the basket's
left handle and waits there. The right takes the bottle from above by its upper half, lifts it clear
of the shelf top and the basket's rim, lowers it upright onto the basket's floor, lets go and rises
out of the basket to above the right handle. Then both hands move at once (one shared minimum-jerk
reach, devices/operator_mind.py): down around the handles, both grippers close, the basket goes
straight up until its floor clears the shelf top, forward over the frame ``top``, down onto it, both
grippers open and rise.

Handles from above (top grasps): the fingers straddle each bar across the basket (closing along its
y), the bar in the middle of the fingertip pads, the tool's x along the basket's -x (towards the
robot). The approach is straight down and the release straight up, over open space, and the fingers
open to 46 mm around the 12 mm bar, so a 5 mm miss still closes on it; friction holds the load (about
27 N per hand, 2 x 20 N grip at the fingertip-bar friction 0.67, against 3.2 N). A side grasp (pointing
along y_W at the bar, the fingers closing vertically) would carry the load on the lower finger and is
reachable too, with somewhat larger joint margins (Drake's IK at the grasp, lifted and carried poses:
0.47 to 0.75 rad to the nearest limit, against 0.28 to 0.56 rad), but its fingers pass over the wall
into the 6 cm between the wall's top and the bar, and it leaves sideways: the alternative if a
friction grasp slips.

Each hand's goal while both hold the basket is carried_to(arm, "basket", X_WBasket_goal) of one
shared basket goal, a pure translation of the basket from where it was at the step's start (upright,
its heading kept): two straight-line reaches of one timing are then one rigid motion, so the hands
keep the basket level and do not pull at it.
"""

from __future__ import annotations

import numpy as np

from drake_baxter.devices.operator_mind import BOTH, PlanView, Step
from drake_baxter.errors import ConfigurationError
from drake_baxter.tasks.plans import (
    APPROACH_M,
    CLEARANCE_M,
    RELEASE_HEIGHT_M,
    SceneFacts,
    pointing_down,
    tip_at,
    upright_at,
)
from drake_baxter.tasks.success import BASKET_HANDLES_B, BASKET_HEIGHT_M

__all__ = ["BASKET_FLOOR_M", "HANDLE_GRASP_DEPTH_M", "HANDLE_HEIGHT_M", "HANDLE_Y_M", "place_a_basket_plan"]

#: basket.sdf: the handle bars' centres at y = -/+ HANDLE_Y_M (right, left) and HANDLE_HEIGHT_M above the
#: basket's origin (its floor's underside; the detector's BASKET_HANDLES_B); the floor is BASKET_FLOOR_M thick [m].
HANDLE_Y_M, HANDLE_HEIGHT_M, BASKET_FLOOR_M = BASKET_HANDLES_B[1, 1], BASKET_HANDLES_B[1, 2], 0.005
#: The tip frame this far below a bar's centre: the 12 mm bar in the middle of the fingertip pads
#: (37 mm long, centred 15 mm above the tip frame: models/baxter_*_gripper.urdf) [m].
HANDLE_GRASP_DEPTH_M = 0.015
_Z = np.array([0.0, 0.0, 1.0])
_SIGN = {"right": -1.0, "left": 1.0}


def _handle_tool(facts: SceneFacts, arm: str, X_WB: np.ndarray, above_m: float = 0.0) -> np.ndarray:
    """The ``arm`` tool pose grasping its handle of the basket at X_WB from above (``above_m`` higher)."""
    p_BH = np.array([0.0, _SIGN[arm] * HANDLE_Y_M, HANDLE_HEIGHT_M - HANDLE_GRASP_DEPTH_M])
    R_WTool = pointing_down(-X_WB[:3, :3])  # pointing down, its x along the basket's -x
    return tip_at(facts, arm, R_WTool, X_WB[:3, :3] @ p_BH + X_WB[:3, 3] + above_m * _Z)


def place_a_basket_plan(facts: SceneFacts, bottle: str = "white_bottle", basket: str = "basket") -> list[Step]:
    """Thesis 6.1's place-a-basket-on-bookshelf: the right arm puts ``bottle`` from the bookshelf's top into
    ``basket``; both arms lift the basket by its handles onto the top (frame ``top``; module docstring)."""
    if "top" not in facts.frames:
        raise ConfigurationError(
            "place-a-basket-on-bookshelf needs a scene frame named top (models/scenes/bookshelf.sdf)"
        )
    for name in (bottle, basket):
        if name not in facts.half_lengths:
            raise ConfigurationError(f"place-a-basket-on-bookshelf needs a free object named {name!r}")
    half = facts.half_lengths[bottle]
    top = facts.frames["top"][:3, 3]

    def seen(view: PlanView, name: str) -> np.ndarray:
        return view.now.objects[name]

    def right_down(view: PlanView) -> np.ndarray:
        return pointing_down(view.start.tools["right"][:3, :3])

    def carry_z(view: PlanView) -> float:  # the bottle's centre when its bottom clears the top and the rim
        rim = seen(view, basket)[2, 3] + BASKET_HEIGHT_M
        return max(top[2], rim) + CLEARANCE_M + half

    def above_bottle_and_handle(view):  # the fingertips CLEARANCE_M over the bottle's top: the reach there rises
        above = seen(view, bottle)[:3, 3] + (half + CLEARANCE_M) * _Z  # from below it, and would sweep its cap
        return {
            "right": tip_at(facts, "right", right_down(view), above),
            "left": _handle_tool(facts, "left", seen(view, basket), APPROACH_M),
        }

    def around_bottle(view):
        return tip_at(facts, "right", right_down(view), seen(view, bottle)[:3, 3])

    def lift_bottle(view):
        X_WO = view.start.objects[bottle]
        p = X_WO[:3, 3].copy()
        p[2] = carry_z(view)
        return view.carried_to("right", bottle, upright_at(X_WO, p))

    def over_basket(view):
        p = seen(view, basket)[:3, 3].copy()
        p[2] = carry_z(view)
        return view.carried_to("right", bottle, upright_at(view.start.objects[bottle], p))

    def into_basket(view):
        X_WB = seen(view, basket)
        p = X_WB[:3, 3] + (BASKET_FLOOR_M + half + RELEASE_HEIGHT_M) * X_WB[:3, 2]
        return view.carried_to("right", bottle, upright_at(view.start.objects[bottle], p))

    def right_out(view):  # straight up until the open fingers clear the bottle's top
        X = view.start.tools["right"].copy()
        X[2, 3] += half + CLEARANCE_M
        return X

    def above_handles(view):
        return {arm: _handle_tool(facts, arm, seen(view, basket), APPROACH_M) for arm in ("right", "left")}

    def around_handles(view):
        return {arm: _handle_tool(facts, arm, seen(view, basket)) for arm in ("right", "left")}

    def basket_at(p):
        def goal(view):
            X_WB = upright_at(view.start.objects[basket], p(view))
            return {arm: view.carried_to(arm, basket, X_WB) for arm in ("right", "left")}

        return goal

    def lifted(view):
        p = view.start.objects[basket][:3, 3].copy()
        p[2] = top[2] + CLEARANCE_M
        return p

    def hands_away(view):
        goals = {}
        for arm in ("right", "left"):
            X = view.start.tools[arm].copy()
            X[2, 3] += APPROACH_M
            goals[arm] = X
        return goals

    retry, retry_basket = "both: above the bottle and the left handle", "both: above the handles"
    return [
        Step(retry, BOTH, "move", above_bottle_and_handle),
        Step("right: around the bottle", "right", "move", around_bottle, retry_from=retry, tolerance_m=0.005),
        Step("right: close", "right", "close"),
        Step("right: lift the bottle", "right", "move", lift_bottle, holding=bottle, retry_from=retry),
        Step("right: over the basket", "right", "move", over_basket, holding=bottle, retry_from=retry),
        Step(
            "right: into the basket", "right", "move", into_basket, holding=bottle, retry_from=retry, tolerance_m=0.005
        ),
        Step("right: open", "right", "open"),
        Step("right: out of the basket", "right", "move", right_out),
        Step(retry_basket, BOTH, "move", above_handles),
        Step("both: around the handles", BOTH, "move", around_handles, retry_from=retry_basket, tolerance_m=0.005),
        Step("both: close", BOTH, "close"),
        Step("both: lift the basket", BOTH, "move", basket_at(lifted), holding=basket, retry_from=retry_basket),
        Step(
            "both: over the top",
            BOTH,
            "move",
            basket_at(lambda view: top + CLEARANCE_M * _Z),
            holding=basket,
            retry_from=retry_basket,
        ),
        Step(
            "both: onto the top",
            BOTH,
            "move",
            basket_at(lambda view: top + RELEASE_HEIGHT_M * _Z),
            holding=basket,
            retry_from=retry_basket,
            tolerance_m=0.005,
        ),
        Step("both: open", BOTH, "open"),
        Step("both: away", BOTH, "move", hands_away),
    ]
