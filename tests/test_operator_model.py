"""The simulated operator's numerics and its decisions, against closed forms and the Omni's own maths."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.math import RollPitchYaw, RotationMatrix

from drake_baxter.devices.operator_mind import (
    BOTH,
    DROP_DISTANCE_M,
    MAX_RETRIES,
    PRESS_S,
    Observation,
    OperatorMind,
    Step,
)
from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.haptics import HapticParams, HapticState, process_sample
from drake_baxter.numerics.operator_model import (
    OMNI_WORKSPACE_HALF_M,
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

R_WD = RollPitchYaw([0.3, -0.2, 1.1]).ToRotationMatrix().matrix()
angles = st.floats(-3.0, 3.0)


def test_minimum_jerk_is_the_quintic_of_flash_and_hogan():
    """10 s^3 - 15 s^4 + 6 s^5: from 0 to 1 with zero speed at both ends, peak speed 15/8 at the middle,
    its derivative the finite difference of its position, clipped outside [0, 1]."""
    assert minimum_jerk(0.0) == (0.0, 0.0) and minimum_jerk(1.0) == (1.0, 0.0)
    assert minimum_jerk(0.5) == (0.5, 1.875)
    assert minimum_jerk(-1.0) == (0.0, 0.0) and minimum_jerk(2.0) == (1.0, 0.0)
    for s in np.linspace(0.05, 0.95, 19):
        h = 1e-6
        assert minimum_jerk(s)[1] == pytest.approx(
            (minimum_jerk(s + h)[0] - minimum_jerk(s - h)[0]) / (2 * h), rel=1e-6
        )
        assert minimum_jerk(s)[0] + minimum_jerk(1 - s)[0] == pytest.approx(1.0)  # symmetric


@settings(max_examples=60, deadline=None)
@given(st.tuples(angles, angles, angles), st.tuples(angles, angles, angles), st.floats(0.0, 1.0))
def test_interpolated_pose_turns_about_one_axis(rpy0, rpy1, fraction):
    """The pose a fraction of the way: the position on the line, the rotation a fraction of the turn
    (Drake's angle-axis of R_goal R_start^T), the ends exact."""
    X0, X1 = np.eye(4), np.eye(4)
    X0[:3, :3], X1[:3, :3] = (RollPitchYaw(list(r)).ToRotationMatrix().matrix() for r in (rpy0, rpy1))
    X0[:3, 3], X1[:3, 3] = [0.1, -0.2, 0.3], [0.4, 0.1, -0.1]
    X = interpolate_pose(X0, X1, fraction)
    assert np.allclose(X[:3, 3], X0[:3, 3] + fraction * (X1[:3, 3] - X0[:3, 3]))
    aa = RotationMatrix(X1[:3, :3] @ X0[:3, :3].T).ToAngleAxis()
    if aa.angle() < math.pi - 1e-3:  # a half turn has two axes
        expected = rotation_exp(fraction * aa.angle() * aa.axis()) @ X0[:3, :3]
        assert np.allclose(X[:3, :3], expected, atol=1e-9)
        assert np.allclose(interpolate_pose(X0, X1, 1.0)[:3, :3], X1[:3, :3], atol=1e-9)
        assert np.allclose(turn(X0[:3, :3], X1[:3, :3]), aa.angle() * aa.axis(), atol=1e-9)


def test_a_reach_near_an_obstacle_is_slower_by_its_clearance():
    """The segment's distance to a point (closed form: the perpendicular inside, the ends outside); the
    reach takes up to twice as long at no clearance, unchanged beyond caution_m."""
    assert segment_clearance([0, 0, 0], [1, 0, 0], [[0.5, 0.3, 0.0]]) == pytest.approx(0.3)
    assert segment_clearance([0, 0, 0], [1, 0, 0], [[2.0, 0.0, 0.0], [-0.5, 0.0, 0.0]]) == pytest.approx(0.5)
    assert segment_clearance([0, 0, 0], [0, 0, 0], [[0.0, 0.4, 0.0]]) == pytest.approx(0.4)
    assert segment_clearance([0, 0, 0], [1, 0, 0], []) == math.inf
    params = OperatorParams()
    X0, X1 = np.eye(4), np.eye(4)
    X1[:3, 3] = [0.3, 0.0, 0.0]
    free = reach_duration(X0, X1, params)
    assert reach_duration(X0, X1, params, params.caution_m) == free
    assert reach_duration(X0, X1, params, 0.0) == pytest.approx(2 * free)
    assert reach_duration(X0, X1, params, params.caution_m / 2) == pytest.approx(1.5 * free)


def test_reach_duration_is_the_slower_of_distance_and_turn():
    params = OperatorParams()
    X0, X1 = np.eye(4), np.eye(4)
    X1[:3, 3] = [0.3, 0.0, 0.0]
    assert reach_duration(X0, X1, params) == pytest.approx(0.3 / params.mean_speed_m_s)
    X1[:3, :3] = rotation_exp(np.array([0.0, 0.0, 3.0]))
    assert reach_duration(X0, X1, params) == pytest.approx(3.0 / params.mean_rate_rad_s)
    assert reach_duration(X0, X0, params) == params.min_reach_s


@settings(max_examples=60, deadline=None)
@given(st.tuples(*[st.floats(-0.3, 0.3)] * 3), st.tuples(*[st.floats(-1.0, 1.0)] * 3))
def test_the_stylus_commands_the_wanted_twist_through_the_omnis_own_maths(v, w):
    """The stylus stylus_for_twist gives, read by the Omni's command recursion (process_sample) after a
    clutch press at the centre, commands the wanted twist whenever no limit clips it; clipped, it stays
    inside the workspace and the wrist limit."""
    params = OperatorParams()
    haptic = HapticParams(max_linear_speed=10.0, max_angular_speed=10.0, R_out_D=R_WD)
    p, theta = stylus_for_twist(v, w, R_WD, haptic.linear_gain, haptic.angular_gain, params)
    assert np.all(np.abs(p) <= OMNI_WORKSPACE_HALF_M - params.workspace_margin_m + 1e-15)
    assert np.linalg.norm(theta) <= params.stylus_limit_rad + 1e-12
    _, pressed = process_sample(HapticState.initial(), 0.0, np.zeros(3), np.eye(3), True, False, haptic)
    command, _ = process_sample(pressed, 0.001, p, rotation_exp(theta), True, False, haptic)
    unclipped_p = np.allclose(p, R_WD.T @ np.asarray(v) / haptic.linear_gain)
    unclipped_w = np.allclose(theta, R_WD.T @ np.asarray(w) / haptic.angular_gain)
    if unclipped_p:
        assert np.allclose(command[:3], v, atol=1e-12)
    if unclipped_w:
        assert np.allclose(command[3:6], w, atol=1e-9)


def test_tremor_is_seeded_in_band_and_of_the_stated_size():
    """Same seed, same tremor; its RMS per axis is amplitude / sqrt(2) within 15 % over 20 s, and its
    spectrum's peak lies in 8 to 12 Hz."""
    params = OperatorParams(tremor_m=1e-3, tremor_rad=1e-2)
    a, b = Tremor(np.random.default_rng(3), params), Tremor(np.random.default_rng(3), params)
    t = np.arange(0.0, 20.0, 0.001)
    p = np.array([a(ti)[0] for ti in t])
    assert np.array_equal(p[:50], np.array([b(ti)[0] for ti in t[:50]]))
    rms = np.sqrt(np.mean(p**2, axis=0))
    assert np.allclose(rms, 1e-3 / math.sqrt(2), rtol=0.15)
    spectrum = np.abs(np.fft.rfft(p[:, 0]))
    peak_hz = np.fft.rfftfreq(len(t), 0.001)[np.argmax(spectrum)]
    assert 8.0 <= peak_hz <= 12.0


@pytest.mark.parametrize(
    "field, value",
    [("reaction_delay_s", -0.1), ("mean_speed_m_s", 0.0), ("correction_gain", math.nan), ("workspace_margin_m", 0.05)],
)
def test_bad_operator_params_are_refused(field, value):
    with pytest.raises(ConfigurationError):
        OperatorParams(**{field: value})


# -- the mind, in a kinematic world: the tool integrates what the Omni commands -------------------------------


class _World:
    """One arm: the Omni's command recursion on the mind's stylus, the tool integrating the twist; a
    gripper that closes/opens at 1/s; an object that sits in the closed gripper unless dropped."""

    def __init__(self, mind, dt=0.01):
        self.mind, self.dt, self.t = mind, dt, 0.0
        self.X = np.eye(4)
        self.X[:3, 3] = [0.6, -0.3, 0.2]
        self.haptic = HapticParams(R_out_D=R_WD)
        self.state = HapticState.initial()
        self.opening, self.gripper = 0.04, False
        self.X_obj = np.eye(4)
        self.X_obj[:3, 3] = [0.6, -0.3, 0.0]
        self.attached, self.slipped, self.presses = None, False, 0

    def observe(self):
        return Observation(self.t, {"right": self.X.copy()}, {"thing": self.X_obj.copy()}, {"right": self.opening})

    def step(self):
        self.mind.update(self.t, self.observe())
        p, R, b1, b2 = self.mind.stylus("right", self.t)
        was = self.state.gripper
        command, self.state = process_sample(self.state, self.t, p, R, b1, b2, self.haptic)
        self.presses += int(self.state.gripper != was)
        self.X[:3, 3] += command[:3] * self.dt
        self.X[:3, :3] = rotation_exp(command[3:6] * self.dt) @ self.X[:3, :3]
        target = 0.0 if self.state.gripper else 0.04
        self.opening += float(np.clip(target - self.opening, -0.04 * self.dt, 0.04 * self.dt))
        if self.state.gripper and self.opening < 0.001 and self.attached is None and not self.slipped:
            self.attached = np.linalg.inv(self.X) @ self.X_obj
        if not self.state.gripper:
            self.attached, self.slipped = None, False
        if self.attached is not None:
            self.X_obj = self.X @ self.attached
        self.t += self.dt


def _mind(plan, params=None, seed=0):
    return OperatorMind(plan, ["right"], R_WD, 5.0, 2.0, params or OperatorParams(), np.random.default_rng(seed))


def _goal(p, R=None):
    X = np.eye(4)
    X[:3, 3] = p
    X[:3, :3] = np.eye(3) if R is None else R

    def goal(view):
        return X

    return goal


def test_a_reach_ends_within_its_tolerance_with_the_clutch_released():
    R_goal = rotation_exp(np.array([0.0, 0.0, 0.8]))
    world = _World(_mind([Step("go", "right", "move", _goal([0.7, -0.1, 0.3], R_goal), tolerance_m=0.005)]))
    clutched = []
    while not world.mind.done and world.t < 20.0:
        world.step()
        clutched.append(world.mind.hands["right"].clutch)
    assert world.mind.done and not world.mind.gave_up
    assert np.linalg.norm(world.X[:3, 3] - [0.7, -0.1, 0.3]) <= 0.005
    assert np.linalg.norm(turn(world.X[:3, :3], R_goal)) <= 0.08
    assert any(clutched) and not clutched[-1]


def test_the_operator_reacts_only_to_what_it_saw_a_reaction_delay_ago():
    """Two worlds identical until the object jumps at t = 1 s: the styluses stay equal for the reaction delay."""

    def plan():
        def follow(view):
            X = view.now.objects["thing"].copy()
            X[2, 3] += 0.2
            return X

        return [Step("follow", "right", "move", follow, tolerance_m=1e-4)]

    a, b = _World(_mind(plan())), _World(_mind(plan()))
    delay = OperatorParams().reaction_delay_s
    while a.t < 1.0 + delay + 0.05:
        if abs(a.t - 1.0) < 1e-9:
            b.X_obj[:3, 3] += [0.0, 0.1, 0.0]
        a.step()
        b.step()
        same = np.allclose(a.mind.hands["right"].p, b.mind.hands["right"].p)
        if a.t <= 1.0 + delay - 0.011:
            assert same, a.t
    assert not same


def test_a_grasp_carry_and_a_drop_is_retried_then_given_up():
    """close (one press of button 2, held PRESS_S), carry (checked), a drop -> open, retry from the named
    step; after MAX_RETRIES drops the operator gives up."""
    plan = [
        Step("above", "right", "move", _goal([0.6, -0.3, 0.0])),
        Step("close", "right", "close"),
        Step("carry", "right", "move", _goal([0.6, -0.1, 0.2]), holding="thing", retry_from="above"),
    ]
    world = _World(_mind(plan))

    def run_until(condition):
        while not condition():
            world.step()
            assert world.t < 600

    run_until(lambda: world.mind.step is not None and world.mind.step.name == "carry")
    assert world.presses == 1 and world.state.gripper
    for drop in range(1, MAX_RETRIES + 2):
        for _ in range(30):
            world.step()
        world.attached, world.slipped = None, True  # it slips out and falls back where it was
        world.X_obj[:3, 3] = [0.6, -0.3, 0.0]
        run_until(lambda: world.mind.drops == drop)
        if drop <= MAX_RETRIES:
            assert world.mind.retries == drop and not world.mind.gave_up
            run_until(lambda: world.mind.step.name == "carry")
            assert not world.mind.hands["right"].button2  # each press lasts PRESS_S, then lets go
    assert world.mind.gave_up and world.mind.retries == MAX_RETRIES and world.mind.done
    assert world.presses == 2 * MAX_RETRIES + 1  # a close, then an open and a close per retry
    assert DROP_DISTANCE_M < 0.2 and PRESS_S > 0


def test_bad_plans_are_refused():
    with pytest.raises(ConfigurationError, match="distinct"):
        _mind([Step("a", "right", "close"), Step("a", "right", "open")])
    with pytest.raises(ConfigurationError, match="not driven"):
        _mind([Step("a", "left", "close")])
    with pytest.raises(ConfigurationError, match="unknown step"):
        _mind([Step("a", "right", "close", retry_from="b")])
    with pytest.raises(ConfigurationError, match="needs a goal"):
        Step("a", "right", "move")
    with pytest.raises(ConfigurationError, match="action"):
        Step("a", "right", "wave")
    world = _World(_mind([Step("carry", "right", "move", _goal([0.6, -0.1, 0.2]), holding="thing")]))
    with pytest.raises(ConfigurationError, match="no earlier step grasped"):
        world.step()


# -- both arms at once ---------------------------------------------------------------------------------------


class _TwoArmWorld:
    """Both arms, each tool integrating what its Omni commands; grippers close/open at 0.04 /s; the object
    rides on the right tool once both grippers are closed on it (a rigid object held by both hands)."""

    def __init__(self, mind, dt=0.01):
        self.mind, self.dt, self.t = mind, dt, 0.0
        self.X = {side: np.eye(4) for side in ("right", "left")}
        self.X["right"][:3, 3], self.X["left"][:3, 3] = [0.6, -0.15, 0.2], [0.6, 0.15, 0.2]
        self.X["left"][:3, :3] = rotation_exp(np.array([0.0, 0.0, 0.5]))
        self.haptic = HapticParams(R_out_D=R_WD)
        self.state = {side: HapticState.initial() for side in self.X}
        self.opening = {side: 0.04 for side in self.X}
        self.X_obj = np.eye(4)
        self.X_obj[:3, 3] = [0.6, 0.0, 0.15]
        self.attached, self.presses = None, []

    def step(self):
        tools = {side: X.copy() for side, X in self.X.items()}
        self.mind.update(self.t, Observation(self.t, tools, {"thing": self.X_obj.copy()}, dict(self.opening)))
        for side in self.X:
            p, R, b1, b2 = self.mind.stylus(side, self.t)
            was = self.state[side].gripper
            command, self.state[side] = process_sample(self.state[side], self.t, p, R, b1, b2, self.haptic)
            if self.state[side].gripper != was:
                self.presses.append((self.t, side))
            self.X[side][:3, 3] += command[:3] * self.dt
            self.X[side][:3, :3] = rotation_exp(command[3:6] * self.dt) @ self.X[side][:3, :3]
            target = 0.0 if self.state[side].gripper else 0.04
            self.opening[side] += float(np.clip(target - self.opening[side], -0.04 * self.dt, 0.04 * self.dt))
        closed = all(self.state[side].gripper and self.opening[side] < 0.001 for side in self.X)
        if closed and self.attached is None:
            self.attached = np.linalg.inv(self.X["right"]) @ self.X_obj
        if self.attached is not None:
            self.X_obj = self.X["right"] @ self.attached
        self.t += self.dt


def _two_arm_mind(plan, params=None):
    return OperatorMind(plan, ["right", "left"], R_WD, 5.0, 2.0, params or OperatorParams(), np.random.default_rng(0))


def test_a_move_of_both_arms_is_one_reach_at_the_slower_arms_pace():
    """Goals 0.30 m and 0.06 m away: both clutches engage and release on the same ticks, the reach lasts the
    longer one's 0.30 m at the mean speed (pace 1: no spread), and at every tick both hands have covered the
    same fraction of their own way (one minimum-jerk timing), ending within tolerance."""
    params = OperatorParams(pace_spread=0.0)
    start = {"right": np.array([0.6, -0.15, 0.2]), "left": np.array([0.6, 0.15, 0.2])}
    way = {"right": np.array([0.0, -0.18, 0.24]), "left": np.array([0.06, 0.0, 0.0])}
    R_left = rotation_exp(np.array([0.0, 0.0, 0.5]))
    goals = {
        "right": _goal(start["right"] + way["right"])(None),
        "left": _goal(start["left"] + way["left"], R_left)(None),
    }
    world = _TwoArmWorld(_two_arm_mind([Step("both go", BOTH, "move", lambda view: goals)], params))
    clutch, fractions = [], []
    while not world.mind.done and world.t < 20.0:
        world.step()
        clutch.append((world.t, world.mind.hands["right"].clutch, world.mind.hands["left"].clutch))
        fractions.append(
            [
                np.dot(world.X[side][:3, 3] - start[side], way[side]) / np.dot(way[side], way[side])
                for side in ("right", "left")
            ]
        )
    assert world.mind.done and not world.mind.gave_up
    assert all(right == left for _, right, left in clutch)
    engaged = [t for t, right, _ in clutch if right]
    duration = 0.30 / params.mean_speed_m_s
    held = engaged[-1] - engaged[0] + world.dt  # released on the tick after the last engaged one
    assert duration + params.reaction_delay_s - 1e-9 <= held < duration + params.reaction_delay_s + 1.0
    fractions = np.array(fractions)
    assert fractions[:, 0].max() > 0.99 and np.abs(fractions[:, 0] - fractions[:, 1]).max() < 0.03
    for side in ("right", "left"):
        assert np.linalg.norm(world.X[side][:3, 3] - goals[side][:3, 3]) <= 0.01


def test_both_hands_close_carry_one_object_together_and_a_slip_of_one_hand_is_a_drop():
    """A close of both arms presses both buttons on one tick, once each; carrying the object to one goal
    through each hand's grasp (carried_to) keeps the hands' relative pose within 2 mm over a 0.33 m carry,
    and the carry ends without a drop. Then, the left hand alone displaced from the object by 5 cm, the
    step's check of every holding arm sees the drop and goes back to the named step."""

    def carried(view):
        X_goal = view.start.objects["thing"].copy()
        X_goal[:3, 3] += [0.1, 0.2, 0.25]
        return {arm: view.carried_to(arm, "thing", X_goal) for arm in ("right", "left")}

    def back(view):
        return {arm: view.carried_to(arm, "thing", view.start.objects["thing"]) for arm in ("right", "left")}

    plan = [
        Step("both close", BOTH, "close"),
        Step("both carry", BOTH, "move", carried, holding="thing"),
        Step("both back", BOTH, "move", back, holding="thing", retry_from="both carry"),
    ]
    world = _TwoArmWorld(_two_arm_mind(plan))
    X_RL = np.linalg.inv(world.X["right"]) @ world.X["left"]
    while world.mind.step.name != "both back":
        world.step()
        assert np.linalg.norm((np.linalg.inv(world.X["right"]) @ world.X["left"] - X_RL)[:3, 3]) < 0.002
        assert world.t < 30.0
    assert [side for _, side in world.presses] == ["right", "left"] and world.presses[0][0] == world.presses[1][0]
    assert world.mind.drops == 0 and np.linalg.norm(world.X_obj[:3, 3] - [0.7, 0.2, 0.4]) < 0.01
    for _ in range(50):
        world.step()
    world.X["left"][:3, 3] += [0.0, 0.05, 0.0]  # the left hand slides off
    while world.mind.drops == 0:
        world.step()
        assert world.t < 40.0
    assert world.mind.retries == 1 and "drop in both back" in [what for _, what in world.mind.events]
    upcoming = [step.name for step in world.mind.plan[world.mind.index :]]
    assert sorted(upcoming[:2]) == ["both back: release left (1)", "both back: release right (1)"]
    assert upcoming[2] == "both carry"


def test_bad_plans_of_both_arms_are_refused():
    with pytest.raises(ConfigurationError, match="not driven"):
        _mind([Step("a", BOTH, "close")])
    world = _TwoArmWorld(_two_arm_mind([Step("a", BOTH, "move", _goal([0.6, 0.0, 0.3]))]))
    with pytest.raises(ConfigurationError, match="a goal for each"):
        for _ in range(30):
            world.step()


def test_a_turning_grip_is_judged_by_its_own_lost_check_not_the_rigid_one():
    """A carry whose object turns in the hand (a door's handle): with ``lost`` given, the object's frame
    wandering 0.25 m in the tool is no drop while ``lost`` says the grip holds, and a drop once it says not."""
    holding = {"lost": False}
    plan = [
        Step("above", "right", "move", _goal([0.6, -0.3, 0.0])),
        Step("close", "right", "close"),
        Step(
            "carry",
            "right",
            "move",
            _goal([0.6, -0.1, 0.2]),
            holding="thing",
            retry_from="above",
            lost=lambda view: holding["lost"],
        ),
    ]
    world = _World(_mind(plan))
    while world.mind.step is None or world.mind.step.name != "carry":
        world.step()
        assert world.t < 60
    world.attached = world.attached @ np.array([[1.0, 0, 0, 0.25], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    for _ in range(50):
        world.step()
    assert world.mind.drops == 0 and world.mind.step.name == "carry"
    holding["lost"] = True
    world.step()
    assert world.mind.drops == 1 and world.mind.retries == 1
