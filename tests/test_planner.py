"""The planner tick (pure numerics) and the ForecastWLNDiffIK system around it."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.systems.analysis import Simulator

from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.kinematics import BaxterArm
from drake_baxter.numerics.methods import COMPILED_METHODS
from drake_baxter.numerics.planner import (
    PlannerSettings,
    advance_target,
    clamp_target_lead,
    planner_tick,
    pose_error,
    rotation_exp,
)
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import READY_POSE
from drake_baxter.systems.arm_kinematics import ArmForwardKinematics
from drake_baxter.systems.forecast_wln_diff_ik import ForecastWLNDiffIK, SplitRateForecastWLNDiffIK

LIMITS = spec.arm_limits()
Q0 = READY_POSE["right"]


def test_rotation_exp_closed_form():
    """Rodrigues' formula gives the rotation about z by the vector's norm."""
    R = rotation_exp(np.array([0.0, 0.0, 0.7]))
    np.testing.assert_allclose(
        R, [[np.cos(0.7), -np.sin(0.7), 0], [np.sin(0.7), np.cos(0.7), 0], [0, 0, 1]], atol=1e-15
    )
    np.testing.assert_array_equal(rotation_exp(np.zeros(3)), np.eye(3))


def test_advance_target_frames():
    """A base-frame twist moves the target along base axes; an end-effector twist along the target's axes."""
    X = np.eye(4)
    X[:3, :3] = rotation_exp(np.array([0.0, 0.0, np.pi / 2]))
    moved = advance_target(X, np.array([1.0, 0, 0, 0, 0, 0]), 0.1, "base")
    np.testing.assert_allclose(moved[:3, 3], [0.1, 0, 0], atol=1e-15)
    moved = advance_target(X, np.array([1.0, 0, 0, 0, 0, 0]), 0.1, "end_effector")
    np.testing.assert_allclose(moved[:3, 3], [0.0, 0.1, 0], atol=1e-15)


def test_clamp_target_lead_bounds_distance_and_angle():
    """Anti-windup keeps the target within max_lead of the reference, in position and angle."""
    X_ref = np.eye(4)
    X_t = np.eye(4)
    X_t[:3, 3] = [0.3, 0.0, 0.0]
    X_t[:3, :3] = rotation_exp(np.array([0.0, 1.0, 0.0]))
    X = clamp_target_lead(X_t, X_ref, 0.05, 0.25)
    assert np.linalg.norm(X[:3, 3]) == pytest.approx(0.05)
    angle = np.arccos((np.trace(X[:3, :3]) - 1) / 2)
    assert angle == pytest.approx(0.25)


@pytest.mark.parametrize("feedback", ["measured", "own_command"])
def test_tick_moves_along_commanded_twist(feedback):
    """One tick with a small twist moves the tool by twist x dt (first order), from either reference."""
    arm = BaxterArm("right", tool="gripper")
    settings = PlannerSettings(joint_feedback=feedback, correction_rate=0.0)
    twist = np.array([0.05, -0.02, 0.03, 0.0, 0.1, 0.0])
    X0 = arm.fk(Q0)
    tick = planner_tick(
        arm, LIMITS, settings, q_command=Q0, q_measured=Q0, q_prev_reference=Q0, X_target=X0, twist=twist, dt=0.01
    )
    np.testing.assert_allclose(
        pose_error(X0, arm.fk(tick.q_command)), twist * 0.01, atol=1e-5
    )  # second-order terms ~ |step|^2


def test_measured_feedback_adds_step_to_previous_command():
    """The thesis's wiring: with a lagging measurement the same error is added to the command again."""
    arm = BaxterArm("right", tool="gripper")
    settings = PlannerSettings(joint_feedback="measured", method="pinv")
    X_target = arm.fk(Q0)
    X_target[2, 3] += 0.01
    q_cmd = Q0
    for _ in range(3):  # the measurement stays at Q0 (the robot has not moved yet)
        q_cmd = planner_tick(
            arm,
            LIMITS,
            settings,
            q_command=q_cmd,
            q_measured=Q0,
            q_prev_reference=Q0,
            X_target=X_target,
            twist=np.zeros(6),
            dt=0.001,
        ).q_command
    # Three ticks added the 1 cm correction three times: the command now overshoots to about 3 cm.
    assert arm.fk(q_cmd)[2, 3] - arm.fk(Q0)[2, 3] == pytest.approx(0.03, rel=0.05)


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**31 - 1))
def test_tick_is_finite_everywhere(seed):
    """At random valid states and twists, every method's next command is finite."""
    rng = np.random.default_rng(seed)
    arm = BaxterArm("right")
    q = rng.uniform(LIMITS.lower, LIMITS.upper)
    twist = rng.normal(scale=[0.2, 0.2, 0.2, 1, 1, 1])
    for method in COMPILED_METHODS:
        tick = planner_tick(
            arm,
            LIMITS,
            PlannerSettings(method=method),
            q_command=q,
            q_measured=q,
            q_prev_reference=q,
            X_target=arm.fk(q),
            twist=twist,
            dt=0.01,
        )
        assert np.all(np.isfinite(tick.q_command))


def _planner(**kwargs):
    """ForecastWLNDiffIK, or with ``solve_rate_hz`` SplitRateForecastWLNDiffIK."""
    settings = PlannerSettings(**kwargs.pop("settings", {}))
    cls = SplitRateForecastWLNDiffIK if "solve_rate_hz" in kwargs else ForecastWLNDiffIK
    return cls("right", Q0, LIMITS, rate_hz=kwargs.pop("rate_hz", 100.0), settings=settings, **kwargs)


def _run(system, twist, stamp, until, q_measured=Q0):
    simulator = Simulator(system)
    context = simulator.get_mutable_context()
    system.GetInputPort("twist_command").FixValue(context, twist)
    system.GetInputPort("command_stamp").FixValue(context, [stamp])
    system.GetInputPort("q_measured").FixValue(context, q_measured)
    simulator.AdvanceTo(until)
    return context


def test_system_ports_and_rate():
    """Named ports with the documented sizes, periodic at its rate, no direct feedthrough."""
    system = _planner(rate_hz=250.0)
    assert [system.get_input_port(i).get_name() for i in range(3)] == ["twist_command", "command_stamp", "q_measured"]
    assert system.GetOutputPort("diagnostics").size() == 16
    assert system.GetUniquePeriodicDiscreteUpdateAttribute().period_sec() == pytest.approx(0.004)
    assert not system.HasAnyDirectFeedthrough()


def test_system_tracks_twist_and_stops_on_stale_command():
    """A fresh twist moves the target at twist speed; a stamp older than the timeout freezes the command."""
    system = _planner(settings={"correction_rate": 0.0}, command_timeout_s=0.2)
    twist = np.array([0.0, 0.0, 0.05, 0, 0, 0])
    context = _run(system, twist, stamp=1e9, until=0.5)  # stamp in the future: always fresh
    target = system.GetOutputPort("target_pose").Eval(context)
    X0 = system.arm.fk(Q0)
    assert target[2] - X0[2, 3] == pytest.approx(0.05 * 0.5, abs=0.05 * 0.011)
    stale_system = _planner()
    stale = _run(stale_system, twist, stamp=-1.0, until=0.5)
    np.testing.assert_array_equal(stale_system.GetOutputPort("q_command").Eval(stale), Q0)


def test_system_rejects_nan_twist():
    """A NaN twist is counted and the command holds; diagnostics stay finite."""
    system = _planner()
    context = _run(system, np.full(6, np.nan), stamp=0.0, until=0.055)
    assert system.GetOutputPort("rejected_commands").Eval(context)[0] == 6
    np.testing.assert_array_equal(system.GetOutputPort("q_command").Eval(context), Q0)
    assert np.all(np.isfinite(system.GetOutputPort("diagnostics").Eval(context)))


def test_system_bad_parameters():
    """Bad rates, methods, wiring names and initial angles raise ConfigurationError."""
    with pytest.raises(ConfigurationError, match="rate_hz"):
        _planner(rate_hz=-5.0)
    with pytest.raises(ConfigurationError, match="method"):
        _planner(settings={"method": "magic"})
    with pytest.raises(ConfigurationError, match="joint_feedback"):
        _planner(settings={"joint_feedback": "psychic"})
    with pytest.raises(ConfigurationError, match="outside"):
        ForecastWLNDiffIK("right", LIMITS.upper + 1, LIMITS, rate_hz=100.0, settings=PlannerSettings())


def test_forward_kinematics_system_matches_arm():
    """ArmForwardKinematics outputs the DH pose of the tool; a NaN input keeps outputs finite."""
    system = ArmForwardKinematics("left", tool="hand")
    context = system.CreateDefaultContext()
    q = READY_POSE["left"] + 0.1
    system.GetInputPort("q").FixValue(context, q)
    np.testing.assert_allclose(
        system.GetOutputPort("p_WToolo_W").Eval(context), BaxterArm("left", tool="hand").fk(q)[:3, 3]
    )
    system.GetInputPort("q").FixValue(context, np.full(7, np.nan))
    assert np.all(np.isfinite(system.GetOutputPort("X_WTool").Eval(context)))


def test_phased_solve_follows_at_full_rate_and_steps_at_solve_rate():
    """Split mode: the target advances every tick, the command changes only at the phased solve ticks."""
    system = _planner(rate_hz=1000.0, settings={"correction_rate": 0.0}, solve_rate_hz=100.0, solve_offset_s=0.009)
    twist = np.array([0.0, 0.0, 0.05, 0, 0, 0])
    context = _run(system, twist, stamp=1e9, until=0.0085)  # ticks 0..8 ms: no solve yet
    np.testing.assert_array_equal(system.GetOutputPort("q_command").Eval(context), Q0)
    target = system.GetOutputPort("target_pose").Eval(context)
    assert target[2] - system.arm.fk(Q0)[2, 3] == pytest.approx(0.05 * 0.009, rel=1e-9)
    context = _run(system, twist, stamp=1e9, until=0.0095)  # the 9 ms solve reaches the 8 ms target
    q = system.GetOutputPort("q_command").Eval(context)
    assert system.arm.fk(q)[2, 3] - system.arm.fk(Q0)[2, 3] == pytest.approx(0.05 * 0.009, rel=0.02)


def test_phased_solve_matches_every_tick_at_send_instants():
    """Sampled just after each solve, the split mode's commands track the every-tick planner's within 0.1 mm."""
    every = _planner(rate_hz=1000.0, settings={"correction_rate": 0.0})
    split = _planner(rate_hz=1000.0, settings={"correction_rate": 0.0}, solve_rate_hz=100.0, solve_offset_s=0.009)
    twist = np.array([0.03, -0.02, 0.05, 0.1, 0.0, -0.2])
    for k in range(1, 6):
        t = 0.0095 + 0.01 * (k - 1)
        q_every = every.GetOutputPort("q_command").Eval(_run(every, twist, 1e9, t))
        q_split = split.GetOutputPort("q_command").Eval(_run(split, twist, 1e9, t))
        arm = every.arm
        assert np.linalg.norm(arm.fk(q_every)[:3, 3] - arm.fk(q_split)[:3, 3]) < 1e-4


def test_phased_solve_validation():
    """A solve rate that does not divide the planner rate, or a phase outside its period, is refused."""
    with pytest.raises(ConfigurationError, match="solve_rate_hz"):
        _planner(rate_hz=1000.0, solve_rate_hz=300.0)
    with pytest.raises(ConfigurationError, match="solve_offset_s"):
        _planner(rate_hz=1000.0, solve_rate_hz=100.0, solve_offset_s=0.01)
