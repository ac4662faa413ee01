"""The simulated operator's decisions: which step of a task plan it is on, and its hands on the styluses.

A task plan (drake_baxter/tasks/plans.py) is a list of :class:`Step`: move one arm's tool to a pose
computed from what the operator sees (the objects' poses), close or open a gripper. The operator
does them in order, with one arm at a time or with both at once (``arm=BOTH``: a hand on each Omni),
only through the Omni (thesis 5.4):

- **move**: the stylus in the centre, the clutch pressed (that pose is the zero), then the stylus held
  off centre by the twist that drives the tool along a minimum-jerk reach to the goal
  (numerics/operator_model.py), the goal re-read from the seen objects at every tick, the error seen
  (with the reaction delay) corrected. Done when the reach is over and the seen error is within the
  step's tolerance; then the clutch is released and the stylus re-centred. A move of both arms (an
  object carried by both grippers) gives each arm its goal and both one shared reach: one duration
  (the slower arm's), one minimum-jerk timing, done when both are within tolerance, so that two
  goals computed from one goal of the object keep the hands together all the way.
- **close** / **open**: button 2 pressed for a tenth of a second if the gripper is not already so
  (the operator counts its own presses), then a wait until the fingers are seen to stop; with both
  arms, both buttons at once and a wait for both.

A step that holds an object checks the grasp of every arm it drives: the object seen more than
``DROP_DISTANCE_M`` from where it sat in a gripper is a drop. The operator then opens the gripper and
goes back to the step the plan names (``retry_from``), with the goals re-read from where the object
now is. A move that does not converge within ``STUCK_AFTER_S`` of its planned time is a failure,
retried the same way. After ``MAX_RETRIES`` the operator gives up. Everything random (tremor, each
reach's pace) is drawn from the seeded generator at construction.
"""

from __future__ import annotations

import copy
import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.operator_model import (
    OperatorParams,
    Tremor,
    interpolate_pose,
    minimum_jerk,
    reach_duration,
    segment_clearance,
    stylus_for_twist,
    turn,
)
from drake_baxter.numerics.planner import rotation_exp

__all__ = [
    "BOTH",
    "DROP_DISTANCE_M",
    "MAX_RETRIES",
    "Observation",
    "OperatorMind",
    "PlanView",
    "STUCK_AFTER_S",
    "Step",
    "StylusHand",
]

#: An object this far from where it sat in the gripper has been dropped [m].
DROP_DISTANCE_M = 0.03
#: A reach still off target this long after its planned end has failed [s].
STUCK_AFTER_S = 6.0
#: Retries (after drops or stuck reaches) before the operator gives up.
MAX_RETRIES = 3
#: The button press [s], the pause before pressing the clutch on a centred stylus [s].
PRESS_S, CLUTCH_PAUSE_S = 0.1, 0.15
#: A gripper is seen still when its opening changed less than this over the last FINGER_STILL_S [m, s].
FINGER_STILL_M, FINGER_STILL_S = 1e-4, 0.2
#: Reach paces drawn per operator (then reused in turn).
PACES = 256
#: The longest wait for the fingers after a press [s] (a full stroke is 1 s).
GRIPPER_WAIT_S = 2.0
#: A step's ``arm`` for both arms at once (its move's goal is then a dict side -> X_WTool).
BOTH = "both"


@dataclass(frozen=True)
class Observation:
    """What the operator sees at time t: each tool's pose X_WTool (4x4), each free object's pose
    (4x4, by name), each gripper's opening (the fingers' distance, [m])."""

    t: float
    tools: dict
    objects: dict
    openings: dict


@dataclass(frozen=True)
class PlanView:
    """What a step's goal is computed from: the observation now, the one at the step's start (an
    anchor: "straight up from where it was"), and the grasps (arm, object) -> the object's pose in
    the tool when that gripper closed (4x4)."""

    now: Observation
    start: Observation
    grasps: dict

    def carried_to(self, arm: str, name: str, X_WO_goal: np.ndarray) -> np.ndarray:
        """The tool pose that puts the object ``name``, as ``arm`` holds it, at X_WO_goal."""
        held = self.grasps.get((arm, name))
        if held is None:
            raise ConfigurationError(f"the {arm} gripper has not grasped {name!r}")
        return X_WO_goal @ np.linalg.inv(held)


@dataclass(frozen=True)
class Step:
    """One step of a task plan.

    ``arm``: a side, or BOTH. ``goal(view) -> X_WTool`` (4x4) for a move, from a :class:`PlanView`; for both
    arms ``-> {side: X_WTool}``. ``holding``: the object the step's arms hold during it (checked for a drop);
    ``retry_from``: the step name to go back to after a failure. ``lost(view) -> bool``: for a grip that
    turns on the object (fingers round a door's handle bar), how a lost grip is seen, in place of the
    rigid grasp's drop check."""

    name: str
    arm: str
    action: str
    goal: Callable | None = None
    holding: str | None = None
    retry_from: str | None = None
    tolerance_m: float = 0.01
    tolerance_rad: float = 0.08
    lost: Callable | None = None

    def __post_init__(self):
        if self.action not in ("move", "close", "open"):
            raise ConfigurationError(f"step {self.name!r}: action must be move, close or open, got {self.action!r}")
        if (self.action == "move") != (self.goal is not None):
            raise ConfigurationError(f"step {self.name!r}: a move needs a goal, and only a move has one")

    @property
    def arms(self) -> tuple[str, ...]:
        """The sides this step drives."""
        return ("right", "left") if self.arm == BOTH else (self.arm,)


@dataclass
class StylusHand:
    """One hand on one Omni: the stylus displacement from the centre, its rotation, the buttons."""

    p: np.ndarray = field(default_factory=lambda: np.zeros(3))
    theta: np.ndarray = field(default_factory=lambda: np.zeros(3))
    clutch: bool = False
    button2: bool = False
    closed: bool = False  # the gripper as the operator has toggled it


@dataclass
class _Reach:
    start_t: float
    X_start: dict  # side -> X_WTool when the reach began
    duration: float


class OperatorMind:
    """Runs a plan on the styluses of ``sides`` (see the module docstring). ``update(t, seen)`` at each
    operator tick with what the operator sees *now*; the reaction delay is applied here. ``obstacles``:
    the objects it is careful near (reach_duration's caution)."""

    def __init__(
        self,
        plan: list[Step],
        sides,
        R_WD: np.ndarray,
        linear_gain: float,
        angular_gain: float,
        params: OperatorParams,
        rng: np.random.Generator,
        obstacles=(),
    ):
        names = [step.name for step in plan]
        if len(set(names)) != len(names):
            raise ConfigurationError("a task plan's step names must be distinct")
        for step in plan:
            for arm in step.arms:
                if arm not in sides:
                    raise ConfigurationError(f"step {step.name!r} drives the {arm} arm, which is not driven")
            if step.retry_from is not None and step.retry_from not in names:
                raise ConfigurationError(f"step {step.name!r} retries from an unknown step {step.retry_from!r}")
        self.plan, self.params, self._obstacles = list(plan), params, tuple(obstacles)
        self._R_WD, self._gains = np.asarray(R_WD, dtype=float), (float(linear_gain), float(angular_gain))
        self.hands = {side: StylusHand() for side in sides}
        self._tremor = {side: Tremor(rng, params) for side in sides}
        self._paces = np.exp(rng.normal(0.0, params.pace_spread, size=PACES))  # drawn now: copies share nothing
        self._reaches = 0
        self._seen: list[Observation] = []
        self.index, self._step_t, self._reach, self._start = 0, None, None, None
        self.updated_t = 0.0  # the time of the last update [s]
        self._grasps: dict = {}  # (arm, object) -> the object's pose in the tool when grasped
        self._press_t, self._pressed = None, ()  # when the step pressed button 2, on which sides
        self.retries, self.drops, self.stuck, self.gave_up = 0, 0, 0, False
        self.events: list[tuple[float, str]] = []  # (time, what): step starts, drops, retries

    def __deepcopy__(self, memo) -> OperatorMind:
        # Drake copies an abstract state's value at every update: only what an update changes is copied
        # (observations, steps, poses and the tremor are never changed in place, so they are shared).
        mind = copy.copy(self)
        mind.plan, mind.hands = list(self.plan), {side: dataclasses.replace(h) for side, h in self.hands.items()}
        mind._seen, mind._grasps, mind.events = list(self._seen), dict(self._grasps), list(self.events)
        return mind

    @property
    def done(self) -> bool:
        """True when the plan is finished or given up."""
        return self.gave_up or self.index >= len(self.plan)

    @property
    def step(self) -> Step | None:
        return None if self.done else self.plan[self.index]

    def stylus(self, side: str, t: float) -> tuple[np.ndarray, np.ndarray, bool, bool]:
        """(p_DS_D [m], R_DS, button 1, button 2) of the ``side`` stylus: the hand's plus its tremor."""
        hand = self.hands[side]
        dp, dtheta = self._tremor[side](t)
        return hand.p + dp, rotation_exp(hand.theta + dtheta), hand.clutch, hand.button2

    def update(self, t: float, seen: Observation) -> None:
        self.updated_t = t
        self._seen.append(seen)
        seen_at = t - self.params.reaction_delay_s + 1e-9  # what the operator has reacted to by now
        while len(self._seen) > 1 and self._seen[1].t <= seen_at - FINGER_STILL_S:
            self._seen.pop(0)
        obs = next((o for o in reversed(self._seen) if o.t <= seen_at), self._seen[0])
        if self.done:
            self._rest_all()
            return
        step = self.plan[self.index]
        if self._step_t is None:
            self._step_t, self._start = t, obs
            self.events.append((t, f"start {step.name}"))
        if self._dropped(step, obs):
            self.drops += 1
            self._fail(t, f"drop in {step.name}")
            return
        getattr(self, f"_{step.action}")(t, step, obs)

    # -- the actions --------------------------------------------------------------------------------

    def _move(self, t: float, step: Step, obs: Observation) -> None:
        if self._reach is None:
            for arm in step.arms:
                self._rest(self.hands[arm])
            if t - self._step_t < CLUTCH_PAUSE_S:
                return
            for arm in step.arms:
                self.hands[arm].clutch = True
            pace = self._paces[self._reaches % PACES]
            self._reaches += 1
            goals = self._goals(step, obs)
            obstacles = [obs.objects[name][:3, 3] for name in self._obstacles]
            duration = max(
                reach_duration(
                    obs.tools[arm],
                    goals[arm],
                    self.params,
                    segment_clearance(obs.tools[arm][:3, 3], goals[arm][:3, 3], obstacles),
                )
                for arm in step.arms
            )  # the slower hand sets the shared pace
            self._reach = _Reach(t, {arm: obs.tools[arm] for arm in step.arms}, pace * duration)
            return
        reach, delay = self._reach, self.params.reaction_delay_s
        goals = self._goals(step, obs)
        tau = t - reach.start_t
        rate = minimum_jerk(tau / reach.duration)[1]
        then = minimum_jerk((tau - delay) / reach.duration)[0]
        k = self.params.correction_gain
        errors = {}
        for arm in step.arms:
            X_start, goal, X_seen = reach.X_start[arm], goals[arm], obs.tools[arm]
            X_then = interpolate_pose(X_start, goal, then)
            v_ff = rate / reach.duration * (goal[:3, 3] - X_start[:3, 3])
            w_ff = rate / reach.duration * turn(X_start[:3, :3], goal[:3, :3])
            v = v_ff + k * (X_then[:3, 3] - X_seen[:3, 3])
            w = w_ff + k * turn(X_seen[:3, :3], X_then[:3, :3])
            hand = self.hands[arm]
            hand.p, hand.theta = stylus_for_twist(v, w, self._R_WD, *self._gains, self.params)
            errors[arm] = (
                float(np.linalg.norm(goal[:3, 3] - X_seen[:3, 3])),
                float(np.linalg.norm(turn(X_seen[:3, :3], goal[:3, :3]))),
            )
        if tau >= reach.duration + delay and all(
            m <= step.tolerance_m and r <= step.tolerance_rad for m, r in errors.values()
        ):
            self._next(t)
        elif tau > reach.duration + delay + STUCK_AFTER_S:
            self.stuck += 1
            off = ", ".join(
                (f"{arm}: " if len(errors) > 1 else "") + f"{1e3 * m:.0f} mm, {np.degrees(r):.0f} deg off"
                for arm, (m, r) in errors.items()
            )
            self._fail(t, f"stuck in {step.name} ({off})")

    def _close(self, t: float, step: Step, obs: Observation) -> None:
        self._toggle_to(t, step, obs, closed=True)

    def _open(self, t: float, step: Step, obs: Observation) -> None:
        self._toggle_to(t, step, obs, closed=False)

    def _toggle_to(self, t: float, step: Step, obs: Observation, closed: bool) -> None:
        for arm in step.arms:
            self._rest(self.hands[arm])
        if self._press_t is None:
            self._pressed = tuple(arm for arm in step.arms if self.hands[arm].closed != closed)
            if self._pressed:
                self._press_t = t
                for arm in self._pressed:
                    self.hands[arm].closed = closed
        for arm in self._pressed:
            self.hands[arm].button2 = t - self._press_t < PRESS_S
        waited = t - (self._press_t if self._press_t is not None else self._step_t)
        if waited >= GRIPPER_WAIT_S or (
            waited >= PRESS_S + FINGER_STILL_S + self.params.reaction_delay_s
            and all(self._fingers_still(arm, obs.t) for arm in step.arms)
        ):
            for arm in step.arms:
                if closed:  # remember where every object within reach sits in this gripper
                    X_tool_inv = np.linalg.inv(obs.tools[arm])
                    for name, X_WO in obs.objects.items():
                        self._grasps[(arm, name)] = X_tool_inv @ X_WO
                else:
                    for key in [key for key in self._grasps if key[0] == arm]:
                        del self._grasps[key]
            self._next(t)

    def _goals(self, step: Step, obs: Observation) -> dict:
        """The step's goal of each arm it drives (side -> X_WTool)."""
        goal = step.goal(PlanView(obs, self._start, self._grasps))
        if step.arm != BOTH:
            goal = {step.arm: goal}
        elif not isinstance(goal, dict) or set(goal) != set(step.arms):
            raise ConfigurationError(
                f"step {step.name!r}: a move of both arms needs a goal for each, a dict right/left -> pose"
            )
        goals = {arm: np.asarray(X, dtype=float) for arm, X in goal.items()}
        if any(X.shape != (4, 4) or not np.all(np.isfinite(X)) for X in goals.values()):
            raise ConfigurationError(f"step {step.name!r}: its goal is not a finite 4x4 pose")
        return goals

    # -- bookkeeping --------------------------------------------------------------------------------

    def _fingers_still(self, side: str, seen_t: float) -> bool:
        recent = [o.openings[side] for o in self._seen if seen_t - FINGER_STILL_S <= o.t <= seen_t]
        return len(recent) > 1 and max(recent) - min(recent) < FINGER_STILL_M

    def _dropped(self, step: Step, obs: Observation) -> bool:
        if step.holding is None:
            return False
        if step.lost is not None:
            return bool(step.lost(PlanView(obs, self._start, self._grasps)))
        dropped = False
        for arm in step.arms:
            held = self._grasps.get((arm, step.holding))
            if held is None:  # it was never closed on: a plan error, not a drop
                raise ConfigurationError(
                    f"step {step.name!r} holds {step.holding!r}, which no earlier step grasped"
                    + (f" with the {arm} gripper" if step.arm == BOTH else "")
                )
            X_TO = np.linalg.inv(obs.tools[arm]) @ obs.objects[step.holding]
            dropped |= float(np.linalg.norm(X_TO[:3, 3] - held[:3, 3])) > DROP_DISTANCE_M
        return dropped

    def _next(self, t: float) -> None:
        self._rest_all()
        self.index, self._step_t, self._reach, self._press_t, self._pressed = self.index + 1, None, None, None, ()

    def _fail(self, t: float, what: str) -> None:
        step = self.plan[self.index]
        self.events.append((t, what))
        self._rest_all()
        self._reach, self._press_t, self._pressed, self._step_t = None, None, (), None
        if step.retry_from is None or self.retries >= MAX_RETRIES:
            self.gave_up = True
            self.events.append((t, "gave up"))
            return
        self.retries += 1
        self.events.append((t, f"retry from {step.retry_from}"))
        # Open every gripper holding something on the way back (a retry starts from open hands).
        self.index = next(i for i, s in enumerate(self.plan) if s.name == step.retry_from)
        for side, hand in self.hands.items():
            if hand.closed:
                self.plan.insert(self.index, Step(f"{step.name}: release {side} ({self.retries})", side, "open"))

    def _rest_all(self) -> None:
        for hand in self.hands.values():
            self._rest(hand)

    @staticmethod
    def _rest(hand: StylusHand) -> None:
        hand.p, hand.theta, hand.clutch, hand.button2 = np.zeros(3), np.zeros(3), False, False
