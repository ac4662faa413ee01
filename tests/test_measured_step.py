"""The measured_step wiring (thesis 4.2, 5.2.5 read literally): command = measured angles + step."""

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_baxter.jobs.fixes import DEFAULT_FIXES, FIXES, sweep_scenario
from drake_baxter.numerics.kinematics import BaxterArm, pose_from_vector
from drake_baxter.numerics.planner import PlannerSettings, PlannerState, planner_update, pose_error
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import READY_POSE
from drake_baxter.scenario import SCENARIO_DIR, load_scenario
from drake_baxter.systems.forecast_wln_diff_ik import ForecastWLNDiffIK

LIMITS = spec.arm_limits()
Q0 = READY_POSE["right"]
ARM = BaxterArm("right", tool="gripper")
DT = 0.01


def _rotation_vector(R):
    """The rotation vector of a small rotation matrix (log map, away from pi)."""
    angle = np.arccos(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    return axis * (0.5 if angle < 1e-12 else angle / (2.0 * np.sin(angle)))


def _jacobian_by_differences(q, h=1e-6):
    """The tool's geometric Jacobian in base by central differences of the forward kinematics."""
    J = np.empty((6, 7))
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = h
        X_plus, X_minus = ARM.fk(q + dq), ARM.fk(q - dq)
        J[:3, i] = (X_plus[:3, 3] - X_minus[:3, 3]) / (2 * h)
        J[3:, i] = _rotation_vector(X_plus[:3, :3] @ X_minus[:3, :3].T) / (2 * h)
    return J


def test_command_is_measured_plus_the_hand_computed_step_every_tick():
    """Each tick's command equals the measured angles plus the SR-inverse step of the pose error from
    their pose, computed here by hand (finite-difference Jacobian, the tick's reported damping k)."""
    settings = PlannerSettings(method="pinv", joint_feedback="measured_step", correction_rate=0.0)
    state = PlannerState.initial(ARM, Q0)
    twist = np.array([0.04, -0.03, 0.02, 0.0, 0.1, -0.05])
    q_measured = Q0.copy()
    for k in range(40):
        if k > 0:  # a lagging arm: it covers a third of the way to the last command each tick
            q_measured = q_measured + (state.q_command - q_measured) / 3.0
        X_target_before = state.target.copy()
        planner_update(
            ARM, LIMITS, settings, state, twist=twist, stamp=k * DT, q_measured=q_measured, t=k * DT, dt=DT, timeout=0.2
        )
        assert not np.array_equal(state.target, X_target_before)  # the target moved this tick
        error = pose_error(ARM.fk(q_measured), pose_from_vector(state.target))
        J, damping = _jacobian_by_differences(q_measured), state.diagnostics[1]
        step = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(6), error)
        np.testing.assert_allclose(state.q_command, q_measured + step, atol=2e-8, rtol=0)


#: The held-back arm: Q0 with s1 lowered by 0.02 rad (its tool 1.9 cm from Q0's, within the target's lead).
Q_HELD = Q0 - 0.02 * np.eye(7)[1]


def _held_back_run(feedback: str, until: float):
    """ForecastWLNDiffIK at 100 Hz, started at Q0 (its target Q0's tool pose, a zero twist that stays
    fresh), with the arm held at Q_HELD (the measurement never moves): its q_command at ``until``."""
    settings = PlannerSettings(method="pinv", joint_feedback=feedback, correction_rate=0.0)
    builder = DiagramBuilder()
    planner = builder.AddSystem(ForecastWLNDiffIK("right", Q0, LIMITS, rate_hz=100.0, settings=settings))
    for name, value in (("twist_command", np.zeros(6)), ("command_stamp", [1e9]), ("q_measured", Q_HELD)):
        source = builder.AddSystem(ConstantVectorSource(np.asarray(value, dtype=float)))
        builder.Connect(source.get_output_port(), planner.GetInputPort(name))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(until)
    return planner.GetOutputPort("q_command").Eval(planner.GetMyContextFromRoot(simulator.get_context()))


def test_held_back_arm_does_not_make_the_command_drift():
    """The arm held back for 0.5 s: measured_step sends the same command at 0.05 s and at 0.5 s (the
    held angles plus one step to the target), while the measured wiring (the thesis's as modelled)
    adds that step again every tick and winds up."""
    gap = np.linalg.norm(ARM.fk(Q0)[:3, 3] - ARM.fk(Q_HELD)[:3, 3])
    assert 0.015 < gap < 0.05
    early, late = _held_back_run("measured_step", 0.05), _held_back_run("measured_step", 0.5)
    np.testing.assert_allclose(late, early, atol=1e-12, rtol=0)
    assert np.linalg.norm(ARM.fk(late)[:3, 3] - ARM.fk(Q0)[:3, 3]) < 0.02 * gap  # one step reaches the target
    wound = [np.linalg.norm(_held_back_run("measured", t) - Q_HELD) for t in (0.05, 0.5)]
    assert wound[1] > 5 * wound[0] > 5 * np.linalg.norm(late - Q_HELD)  # 6, then 51 ticks of the same step


def test_measured_step_is_a_named_wiring_not_in_the_default_list():
    """sweep_scenario's measured_step sets planner.joint_feedback: measured_step at the haptic rate, and the
    default --fix list is unchanged."""
    assert "measured_step" in FIXES and "measured_step" not in DEFAULT_FIXES
    base = load_scenario(SCENARIO_DIR / "rate_mismatch.yaml")
    scenario = sweep_scenario(base, 1000.0, 100.0, 10.0, "measured_step")
    assert scenario.planner.joint_feedback == "measured_step"
    assert scenario.planner.rate_hz is None and scenario.planner.link_phase == base.planner.link_phase
