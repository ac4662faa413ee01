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

from dataclasses import dataclass, field

import numpy as np

from drake_baxter.devices.operator_mind import DROP_DISTANCE_M, PlanView, Step
from drake_baxter.errors import ConfigurationError

__all__ = ["CLEARANCE_M", "DOOR_GOAL_RAD", "HANDOVER_P_W", "SceneFacts", "grip_a_bottle_plan", "open_a_cabinet_plan"]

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
#: How high the lift takes a bottle's bottom above the table at least [m].
LIFT_CLEARANCE_M = 0.13
#: How far what is carried clears the top of what it passes over [m] (the red bottles, a shelf top, a rim).
CLEARANCE_M = 0.05


@dataclass(frozen=True)
class SceneFacts:
    """What the plans read of the built scene (tasks/catalog.py makes it from the plant):
    ``X_ToolTip`` (side -> 4x4, the fingertips' centre in the tool frame), ``frames`` (name -> X_W,
    4x4, the scene's named frames), ``half_lengths`` (object -> half its length along its z [m]) and
    ``handles`` (watched part -> the centre of its handle bar in the part's frame [m])."""

    X_ToolTip: dict
    frames: dict
    half_lengths: dict
    handles: dict = field(default_factory=dict)


def _pose(R: np.ndarray, p) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R, p
    return X


def _rotation_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return _pose(np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.zeros(3))


def _heading_frame(R: np.ndarray, z) -> np.ndarray:
    """A frame with its z along ``z`` (vertical) and its x as near R's x heading as can be."""
    x = R[:, 0].copy()
    x[2] = 0.0
    if np.linalg.norm(x) < 1e-6:
        x = np.array([1.0, 0.0, 0.0])
    x /= np.linalg.norm(x)
    z = np.asarray(z, dtype=float)
    return np.column_stack([x, np.cross(z, x), z])


def pointing_down(R_WTool: np.ndarray) -> np.ndarray:
    """The tool pointing down (its z along -z_W), its heading kept."""
    return _heading_frame(R_WTool, [0.0, 0.0, -1.0])


#: A left gripper pointing at the object from the robot's left (its z along -y_W), fingers closing
#: along x_W (horizontal, across a standing bottle).
_R_FROM_THE_LEFT = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def tip_at(facts: SceneFacts, arm: str, R_WTool: np.ndarray, p_WTip) -> np.ndarray:
    """The tool pose with orientation R_WTool that puts the fingertips' centre at p_WTip."""
    X_TT = facts.X_ToolTip[arm]
    return _pose(R_WTool, np.asarray(p_WTip, dtype=float) - R_WTool @ X_TT[:3, 3])


def upright_at(X_WO: np.ndarray, p, turn_rad: float = 0.0) -> np.ndarray:
    """The object standing upright at p (its z along z_W), its heading turned by ``turn_rad`` about z_W."""
    return _pose(_rotation_z(turn_rad)[:3, :3] @ _heading_frame(X_WO[:3, :3], [0.0, 0.0, 1.0]), p)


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
        return pointing_down(view.start.tools["right"][:3, :3])

    def above_bottle(view):
        return tip_at(facts, "right", right_down(view), seen(view)[:3, 3] + APPROACH_M * z)

    def around_bottle(view):
        return tip_at(facts, "right", right_down(view), seen(view)[:3, 3])

    def lift(view):  # the bottom over the table and CLEARANCE_M over every other object's top (seen upright):
        X_WO = view.start.objects[bottle]  # the way to the hand-over passes over the red bottles
        p = X_WO[:3, 3].copy()
        tops = [X[2, 3] + facts.half_lengths.get(name, 0.0) for name, X in view.start.objects.items() if name != bottle]
        p[2] = max([circle[2] + LIFT_CLEARANCE_M] + [top + CLEARANCE_M for top in tops]) + half
        return view.carried_to("right", bottle, upright_at(X_WO, p))

    def to_handover(view):
        return view.carried_to("right", bottle, upright_at(view.start.objects[bottle], HANDOVER_P_W))

    def left_beside(view):
        return tip_at(
            facts, "left", _R_FROM_THE_LEFT, seen(view)[:3, 3] + side_grasp + APPROACH_M * np.array([0, 1.0, 0])
        )

    def left_around(view):
        return tip_at(facts, "left", _R_FROM_THE_LEFT, seen(view)[:3, 3] + side_grasp)

    def right_away(view):
        X = view.start.tools["right"].copy()
        X[2, 3] += APPROACH_M
        return X

    def above_circle(view):  # turning the bottle a quarter turn: the left gripper then points forward, not sideways
        return view.carried_to(
            "left", bottle, upright_at(view.start.objects[bottle], circle + (half + APPROACH_M) * z, CARRY_TURN_RAD)
        )

    def into_circle(view):
        return view.carried_to(
            "left", bottle, upright_at(view.start.objects[bottle], circle + (half + RELEASE_HEIGHT_M) * z)
        )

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
        Step("left: into the circle", "left", "move", into_circle, holding=bottle, retry_from=retry, tolerance_m=0.005),
        Step("left: open", "left", "open"),
        Step("left: away", "left", "move", left_away),
    ]


#: How far the door is opened [rad] (the detector wants 60 deg; the arm reaching in for the bottle
#: clears a door at 90 deg by 0.1 m, one at 72 deg not at all), and by how much at a time: each pull is a
#: straight reach, so short pulls keep the hand within 1.1 mm of the handle's arc (a chord's sagitta
#: r (1 - cos(step / 2)) at r = 0.30 m). Each pull aims at its own angle, so lag does not add up.
DOOR_GOAL_RAD, PULL_STEP_RAD = np.radians(90.0), np.radians(10.0)
#: The fingertips' centre stops this far past the handle bar's axis [m], so the pads (37 mm long,
#: 3.5 mm past the tip) cover the 16 mm bar.
HANDLE_DEPTH_M = 0.012
#: The hand comes to the handle from this far in front of it [m].
HANDLE_APPROACH_M = 0.25
#: The hand backs off the handle this far before going round the door's free edge [m].
BACK_OFF_M = 0.10
#: The bottle is drawn out until its centre is this far in front of the hinge line [m]: clear of the
#: cabinet by 3 cm, and as far from the body as that allows (drawn out 5 cm further, nearer the body,
#: the raise took the arm to the limits of s0 and e1).
OUT_M = 0.05
#: How high the bottle is lifted off the compartment's floor [m] (0.1 m below the shelf above it), and
#: how far its bottom clears the shelf on the way in [m].
LIFT_IN_CABINET_M, SHELF_CLEARANCE_M = 0.02, 0.03
#: The right gripper pointing into the cabinet (+x_W), fingers closing horizontally (along y_W).
_R_FORWARD = np.array([[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]])


def door_angle(X_WClosed: np.ndarray, X_WDoor: np.ndarray) -> float:
    """The door's angle about its hinge (the closed frame's z) [rad], from its pose."""
    R = X_WClosed[:3, :3].T @ X_WDoor[:3, :3]
    return float(np.arctan2(R[1, 0], R[0, 0]))


def open_a_cabinet_plan(facts: SceneFacts, bottle: str = "white_bottle") -> list[Step]:
    """Thesis 6.1, open-a-cabinet, with the right arm: open the door by its handle to DOOR_GOAL_RAD,
    then take the bottle from the lower compartment to the higher shelf's marked square.

    Assumed choreography (the thesis gives the task, not the moves; its hook becomes the fingers
    closing on the round handle bar): the gripper points into the cabinet throughout. It comes in front
    of the handle, closes on it, and pulls it round the hinge in PULL_STEP_RAD steps, each to its own
    angle from the door's as seen (the bar turns between the pads); it lets go, backs off past the door's
    free edge, slides across in front of the opening and reaches in for the bottle (a side grasp at its
    middle); it lifts the bottle clear of the floor, draws it out just clear of the cabinet, raises it
    to the shelf, pushes it in over the marked square, sets it down, lets go and draws back."""
    for name in ("door_closed", "shelf_target"):
        if name not in facts.frames:
            raise ConfigurationError(f"open-a-cabinet needs a scene frame named {name} (models/scenes/cabinet.sdf)")
    if "door" not in facts.handles:
        raise ConfigurationError(
            "open-a-cabinet needs the cabinet's door as a scene target with a handle bar "
            "(models/scenes/cabinet.sdf, targets: [door])"
        )
    if bottle not in facts.half_lengths:
        raise ConfigurationError(f"open-a-cabinet needs a free object named {bottle!r}")
    half, closed, shelf = facts.half_lengths[bottle], facts.frames["door_closed"], facts.frames["shelf_target"]
    p_DoorHandle = np.append(facts.handles["door"], 1.0)
    x, z = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])

    def tip(view, arm="right"):
        return (view.start.tools[arm] @ facts.X_ToolTip[arm])[:3, 3]

    def handle(view):
        return (view.now.objects["door"] @ p_DoorHandle)[:3]

    def before_handle(view):  # far enough in front that the way there does not sweep the door's face
        return tip_at(facts, "right", _R_FORWARD, handle(view) + (HANDLE_DEPTH_M - HANDLE_APPROACH_M) * x)

    def around_handle(view):
        return tip_at(facts, "right", _R_FORWARD, handle(view) + HANDLE_DEPTH_M * x)

    def pull_to(angle):
        def pull(view):
            # The door turned from where it was seen at this step's start to ``angle`` (never back), the
            # fingertips carried round the hinge as they sat on the door when the gripper closed.
            X_WDoor = view.start.objects["door"]
            seen = door_angle(closed, X_WDoor)
            turn = closed @ _rotation_z(max(angle, seen) - seen) @ np.linalg.inv(closed)
            p_DoorTip = np.linalg.inv(view.grasps[("right", "door")]) @ facts.X_ToolTip["right"][:, 3]
            return tip_at(facts, "right", _R_FORWARD, (turn @ X_WDoor @ p_DoorTip)[:3])

        return pull

    def off_handle(view):
        return tip_at(facts, "right", _R_FORWARD, tip(view) - BACK_OFF_M * x)

    def in_front_of_opening(view):
        p = tip(view)
        p[1] = view.now.objects[bottle][1, 3]
        return tip_at(facts, "right", _R_FORWARD, p)

    def before_bottle(view):
        return tip_at(facts, "right", _R_FORWARD, view.now.objects[bottle][:3, 3] - APPROACH_M * x)

    def around_bottle(view):
        return tip_at(facts, "right", _R_FORWARD, view.now.objects[bottle][:3, 3])

    def carried(view, p):
        return view.carried_to("right", bottle, upright_at(view.start.objects[bottle], p))

    def lift(view):
        return carried(view, view.start.objects[bottle][:3, 3] + LIFT_IN_CABINET_M * z)

    def out_of_cabinet(view):
        p = view.start.objects[bottle][:3, 3].copy()
        p[0] = closed[0, 3] - OUT_M
        return carried(view, p)

    def up_to_shelf(view):
        p = view.start.objects[bottle][:3, 3].copy()
        p[2] = shelf[2, 3] + half + SHELF_CLEARANCE_M
        return carried(view, p)

    def over_square(view):
        return carried(view, np.append(shelf[:2, 3], view.start.objects[bottle][2, 3]))

    def onto_square(view):
        return carried(view, shelf[:3, 3] + (half + RELEASE_HEIGHT_M) * z)

    def draw_back(view):
        return tip_at(facts, "right", _R_FORWARD, tip(view) - (APPROACH_M + 0.05) * x)

    door, take = "right: before the handle", "right: before the bottle"

    def handle_lost(view):  # the bar no longer between the fingertips
        p_tip = (view.now.tools["right"] @ facts.X_ToolTip["right"])[:3, 3]
        return float(np.linalg.norm(p_tip - HANDLE_DEPTH_M * _R_FORWARD[:, 2] - handle(view))) > DROP_DISTANCE_M

    angles = np.append(np.arange(PULL_STEP_RAD, DOOR_GOAL_RAD - 1e-9, PULL_STEP_RAD), DOOR_GOAL_RAD)
    pulls = [
        Step(
            f"right: pull the door to {np.degrees(angle):.0f} deg",
            "right",
            "move",
            pull_to(angle),
            holding="door",
            retry_from=door,
            lost=handle_lost,
        )
        for angle in angles
    ]
    return [
        Step(door, "right", "move", before_handle),
        Step("right: around the handle", "right", "move", around_handle, retry_from=door, tolerance_m=0.005),
        Step("right: close on the handle", "right", "close"),
        *pulls,
        Step("right: let go of the handle", "right", "open"),
        Step("right: off the handle", "right", "move", off_handle),
        Step("right: in front of the opening", "right", "move", in_front_of_opening),
        Step(take, "right", "move", before_bottle),
        Step("right: around the bottle", "right", "move", around_bottle, retry_from=take, tolerance_m=0.005),
        Step("right: close on the bottle", "right", "close"),
        Step("right: lift", "right", "move", lift, holding=bottle, retry_from=take),
        Step("right: out of the cabinet", "right", "move", out_of_cabinet, holding=bottle, retry_from=take),
        Step("right: up to the shelf", "right", "move", up_to_shelf, holding=bottle, retry_from=take),
        Step("right: over the square", "right", "move", over_square, holding=bottle, retry_from=take),
        Step(
            "right: onto the square", "right", "move", onto_square, holding=bottle, retry_from=take, tolerance_m=0.005
        ),
        Step("right: let go of the bottle", "right", "open"),
        Step("right: draw back", "right", "move", draw_back),
    ]
