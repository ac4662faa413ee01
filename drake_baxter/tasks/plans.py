"""The simulated operator's plans for the chapter 6 tasks: steps whose goals come from the scene.

No joint path and no fixed tool pose is written here: each goal is a pose of the tool computed, at
every operator tick, from what the operator sees (an object's pose now, or at the step's start) and
from the scene's named frames (the target circle), with the grasp as it actually happened
(:meth:`PlanView.carried_to`). Orientations: a top grasp points the gripper down and keeps the tool's
own heading; a side grasp points it horizontally at the object.

Assumed choreography for grip-a-bottle (the thesis gives the task, not the moves): the right gripper
takes the standing bottle from above by its upper half, lifts it clear of anything on the table and
brings it to a hand-over point between the arms; the left gripper comes in horizontally from the left
and takes the lower half; the right lets go and moves up; the left carries the bottle over the target
circle, turning it a quarter turn about the vertical on the way, lowers it upright into the circle,
lets go and moves away.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from drake_baxter.devices.operator_mind import PlanView, Step
from drake_baxter.errors import ConfigurationError

__all__ = ["HANDOVER_P_W", "SceneFacts", "grip_a_bottle_plan"]

#: Where the bottle's centre is handed over [m]: in front of the robot between the arms, high enough
#: that the bottle's bottom clears every bottle standing on the table.
HANDOVER_P_W = np.array([0.70, -0.05, 0.20])
#: Clearance of a reach's approach [m]: above an object before a top grasp, beside it before a side
#: grasp, above a place before lowering.
APPROACH_M = 0.10
#: How far above its resting height an object is let go [m].
RELEASE_HEIGHT_M = 0.005
#: A side grasp holds the bottle this far below its centre [m] (below the top grasp's fingertips).
SIDE_GRASP_BELOW_M = 0.06
#: The left arm turns the bottle about the vertical while carrying it to the circle [rad]: its side grasp
#: (gripper pointing along -y_W) then points along +x_W, a forward reach; pointing sideways at the circle,
#: on the robot's left, the wrist (w1) reaches its limit.
CARRY_TURN_RAD = np.pi / 2
#: How high the lift takes a bottle's bottom above the table [m].
LIFT_CLEARANCE_M = 0.13


@dataclass(frozen=True)
class SceneFacts:
    """What the plans read of the built scene (tasks/catalog.py makes it from the plant):
    ``X_ToolTip`` (side -> 4x4, the fingertips' centre in the tool frame), ``frames`` (name -> X_W,
    4x4, the scene's named frames) and ``half_lengths`` (object -> half its length along its z [m])."""

    X_ToolTip: dict
    frames: dict
    half_lengths: dict


def _pose(R: np.ndarray, p) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R, p
    return X


def _heading_frame(R: np.ndarray, z) -> np.ndarray:
    """A frame with its z along ``z`` (vertical) and its x as near R's x heading as can be."""
    x = R[:, 0].copy()
    x[2] = 0.0
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    z = np.asarray(z, dtype=float)
    return np.column_stack([x, np.cross(z, x), z])


def _down(R_WTool: np.ndarray) -> np.ndarray:
    """The tool pointing down (its z along -z_W), its heading kept."""
    return _heading_frame(R_WTool, [0.0, 0.0, -1.0])


#: A left gripper pointing at the object from the robot's left (its z along -y_W), fingers closing
#: along x_W (horizontal, across a standing bottle).
_R_FROM_THE_LEFT = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def _tip_at(facts: SceneFacts, arm: str, R_WTool: np.ndarray, p_WTip) -> np.ndarray:
    """The tool pose with orientation R_WTool that puts the fingertips' centre at p_WTip."""
    X_TT = facts.X_ToolTip[arm]
    return _pose(R_WTool, np.asarray(p_WTip, dtype=float) - R_WTool @ X_TT[:3, 3])


def _upright_at(X_WO: np.ndarray, p, turn_rad: float = 0.0) -> np.ndarray:
    """The object standing upright at p (its z along z_W), its heading turned by ``turn_rad`` about z_W."""
    c, s = np.cos(turn_rad), np.sin(turn_rad)
    return _pose(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]) @ _heading_frame(X_WO[:3, :3], [0.0, 0.0, 1.0]), p)


def grip_a_bottle_plan(facts: SceneFacts, bottle: str = "white_bottle") -> list[Step]:
    """Thesis 6.1 (and its obstacle version): the right arm grasps ``bottle``, hands it to the left,
    which places it in the scene's ``target_circle`` (see the module docstring)."""
    if "target_circle" not in facts.frames:
        raise ConfigurationError("grip-a-bottle needs a scene frame named target_circle (models/scenes/table.sdf)")
    if bottle not in facts.half_lengths:
        raise ConfigurationError(f"grip-a-bottle needs a free object named {bottle!r}")
    half = facts.half_lengths[bottle]
    circle = facts.frames["target_circle"][:3, 3]
    z = np.array([0.0, 0.0, 1.0])
    side_grasp = -SIDE_GRASP_BELOW_M * z

    def seen(view: PlanView) -> np.ndarray:
        return view.now.objects[bottle]

    def right_down(view: PlanView) -> np.ndarray:
        return _down(view.start.tools["right"][:3, :3])

    def above_bottle(view):
        return _tip_at(facts, "right", right_down(view), seen(view)[:3, 3] + APPROACH_M * z)

    def around_bottle(view):
        return _tip_at(facts, "right", right_down(view), seen(view)[:3, 3])

    def lift(view):
        X_WO = view.start.objects[bottle]
        p = X_WO[:3, 3].copy()
        p[2] = circle[2] + half + LIFT_CLEARANCE_M
        return view.carried_to("right", bottle, _upright_at(X_WO, p))

    def to_handover(view):
        return view.carried_to("right", bottle, _upright_at(view.start.objects[bottle], HANDOVER_P_W))

    def left_beside(view):
        return _tip_at(facts, "left", _R_FROM_THE_LEFT, seen(view)[:3, 3] + side_grasp + APPROACH_M * np.array([0, 1.0, 0]))

    def left_around(view):
        return _tip_at(facts, "left", _R_FROM_THE_LEFT, seen(view)[:3, 3] + side_grasp)

    def right_away(view):
        X = view.start.tools["right"].copy()
        X[2, 3] += APPROACH_M
        return X

    def above_circle(view):  # turning the bottle a quarter turn: the left gripper then points forward, not sideways
        return view.carried_to("left", bottle, _upright_at(view.start.objects[bottle], circle + (half + APPROACH_M) * z,
                                                           CARRY_TURN_RAD))

    def into_circle(view):
        return view.carried_to("left", bottle, _upright_at(view.start.objects[bottle], circle + (half + RELEASE_HEIGHT_M) * z))

    def left_away(view):
        X = view.start.tools["left"].copy()  # back along the gripper and up
        X[:3, 3] += APPROACH_M * (0.5 * z - X[:3, 2])
        return X

    retry = "right: above the bottle"
    return [
        Step(retry, "right", "move", above_bottle),
        Step("right: around the bottle", "right", "move", around_bottle, retry_from=retry, tolerance_m=0.005),
        Step("right: close", "right", "close"),
        Step("right: lift", "right", "move", lift, holding=bottle, retry_from=retry),
        Step("right: to the hand-over", "right", "move", to_handover, holding=bottle, retry_from=retry),
        Step("left: beside the bottle", "left", "move", left_beside, retry_from=retry),
        Step("left: around the bottle", "left", "move", left_around, retry_from=retry, tolerance_m=0.005),
        Step("left: close", "left", "close"),
        Step("right: open", "right", "open"),
        Step("right: away", "right", "move", right_away),
        Step("left: above the circle", "left", "move", above_circle, holding=bottle, retry_from=retry),
        Step("left: into the circle", "left", "move", into_circle, holding=bottle, retry_from=retry,
             tolerance_m=0.005),
        Step("left: open", "left", "open"),
        Step("left: away", "left", "move", left_away),
    ]
