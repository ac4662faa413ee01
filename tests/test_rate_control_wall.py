"""The collision wall under rate control (analysis/rate_control_wall.py) and the local wall in the diagram
(collision.render_at): the lift against closed forms, the scenario field, the operator-side force against
the estimator and the one-axis wall, its lead over the robot path, and the diagram at the boundary."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.systems.analysis import Simulator

from drake_baxter.analysis.rate_control_wall import (
    choose_render_at,
    press_scenario_text,
    rate_control_max_stiffness,
    rate_control_spectral_radius,
    robot_path_ages,
    routh_max_stiffness,
    run_press,
    servo_follow,
)
from drake_baxter.analysis.run_metrics import tracking_lag
from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.collision import OrientedBox
from drake_baxter.numerics.haptic_device import held_stylus
from drake_baxter.numerics.passivity import local_wall_force
from drake_baxter.runs.scenario_run import run_scenario
from drake_baxter.scenario import load_scenario
from drake_baxter.stations.teleop import build_teleop_diagram
from drake_baxter.systems.collision_feedback import CollisionFeedbackEstimator

DEVICE = held_stylus()


def _continuous_max_stiffness(polynomial) -> float:
    """The smallest K at which ``polynomial(K)`` (coefficients, highest first) has a root with Re >= 0."""

    def stable(K):
        return np.max(np.roots(polynomial(K)).real) < 0.0

    lo, hi = 1.0, 2.0
    while stable(hi):
        lo, hi = hi, 2.0 * hi
    while hi / lo > 1.0 + 1e-6:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def test_routh_bound_is_the_closed_form_and_the_lift_tends_to_it():
    """K < b k_h / (m G) (656 N/m for the held stylus at 5 /s); the exact lift approaches it as the device
    rate grows (the sampling and the two ticks of lag cost 3 % at 1 kHz)."""
    m, b, k_h = DEVICE.mass_kg, DEVICE.damping_Ns_per_m, DEVICE.hand_stiffness_N_per_m
    routh = routh_max_stiffness(DEVICE, 5.0)
    assert routh == pytest.approx(b * k_h / (m * 5.0), rel=1e-12)
    assert routh == pytest.approx(_continuous_max_stiffness(lambda K: [m, b, k_h, K * 5.0]), rel=1e-5)
    at_1khz = rate_control_max_stiffness(DEVICE, "operator")
    assert 0.95 * routh < at_1khz < routh
    assert rate_control_max_stiffness(DEVICE, "operator", device_rate_hz=1e5) == pytest.approx(routh, rel=1e-3)
    # Without the hand's spring nothing is stable: the integrator and the mass.
    assert rate_control_spectral_radius(held_stylus(hand_stiffness_N_per_m=0.0), 1.0, "operator") > 1.0


@pytest.mark.parametrize("feedforward", [False, True])
def test_robot_path_lift_tends_to_the_continuous_loop(feedforward):
    """All rates fast, no delay, no guard latency: the robot path's bound is the continuous loop's,
    (m s^2 + b s + k_h) s (s + w)^2 + K G N(s), N = w^2 (plain lag) or 2 w s + w^2 (feed-forward)."""
    m, b, k_h, G, w = DEVICE.mass_kg, DEVICE.damping_Ns_per_m, DEVICE.hand_stiffness_N_per_m, 5.0, 25.0
    plant = np.polymul(np.polymul([m, b, k_h], [1.0, 0.0]), [1.0, 2.0 * w, w * w])
    servo = [2.0 * w, w * w] if feedforward else [w * w]
    continuous = _continuous_max_stiffness(lambda K: np.polyadd(plant, K * G * np.asarray(servo)))
    lift = rate_control_max_stiffness(
        DEVICE,
        "robot",
        device_rate_hz=20000.0,
        robot_rate_hz=20000.0,
        guard_latency_s=0.0,
        servo_bandwidth_rad_s=w,
        feedforward=feedforward,
    )
    assert lift == pytest.approx(continuous, rel=0.02)


def test_robot_path_schedule():
    """100 Hz robot, 10 ms each way, 2 ms guard: the servo holds a target 13 to 22 ticks old (the link's
    10 ms, the wait for the robot tick, the guard, the planner's output before its tick), the command before
    it one robot period older, and the force is 10 to 19 ticks old (the state sample sent strictly before)."""
    command, previous, force = robot_path_ages(1000.0, 100.0, 0.01)
    assert sorted(command) == list(range(13, 23))
    np.testing.assert_array_equal(previous, command + 10)
    assert list(force) == list(range(10, 20))
    with pytest.raises(ConfigurationError, match="divide"):
        robot_path_ages(1000.0, 300.0, 0.0)


def test_the_rule_chooses_the_local_wall_only_if_it_is_stable_everywhere():
    rows = [{"path": "operator", "max_stiffness_N_per_m": 636.0}, {"path": "robot", "max_stiffness_N_per_m": 250.0}]
    assert choose_render_at(rows) == "operator"
    assert choose_render_at(rows + [{"path": "operator", "max_stiffness_N_per_m": 90.0}]) == "robot"
    assert choose_render_at(rows, stiffness=700.0) == "robot"


def test_render_at_field():
    """Default: the local wall for sphere_box, the robot for scene_graph; bad values are one line."""
    assert load_scenario().collision.force_side() == "operator"
    assert load_scenario(overlay="collision: {render_at: robot}").collision.force_side() == "robot"
    assert load_scenario(overlay="collision: {estimator: scene_graph}").collision.force_side() == "robot"
    with pytest.raises(ConfigurationError, match="collision.render_at") as error:
        load_scenario(overlay="collision: {render_at: omni}")
    assert "\n" not in str(error.value)
    with pytest.raises(ConfigurationError, match="collision.render_at: operator needs collision.estimator: sphere_box"):
        load_scenario(overlay="collision: {render_at: operator, estimator: scene_graph}")


def test_operator_station_wiring():
    """The local wall feeds the Omni and the received force stays observable; the robot path has no local wall."""
    local = build_teleop_diagram(load_scenario(data=press_scenario_text("operator", 100.0)), log=False)
    operator = local.stations["operator"]
    assert operator.HasSubsystemNamed("right.local_wall") and operator.HasOutputPort("right.received_force_W")
    robot = build_teleop_diagram(load_scenario(data=press_scenario_text("robot", 100.0)), log=False)
    assert not robot.stations["operator"].HasSubsystemNamed("right.local_wall")


def test_local_force_is_the_estimators_on_the_target_position():
    """Pressed into the box (held stylus), the force the Omni is given equals a separate
    CollisionFeedbackEstimator on the planner's target position and the study's one-axis local wall on
    the sphere's penetration; the robot side's own force still comes back on received_force_W."""
    scenario = load_scenario(data=press_scenario_text("operator", 100.0, duration_s=1.5))
    handles = build_teleop_diagram(scenario, log=False)
    simulator = Simulator(handles.diagram)
    handles.set_initial_state(simulator.get_mutable_context())
    simulator.AdvanceTo(1.5)
    root = simulator.get_context()
    operator = handles.stations["operator"]
    haptic, planner = operator.GetSubsystemByName("right.haptic"), operator.GetSubsystemByName("right.planner")
    given = haptic.GetInputPort("force_W").Eval(haptic.GetMyContextFromRoot(root))
    p = planner.GetOutputPort("target_pose").Eval(planner.GetMyContextFromRoot(root))[:3]
    box = scenario.obstacles[0]
    cfg = scenario.collision
    boxes = [OrientedBox.from_xyz_rpy(box.name, box.p_WBo_W, box.rpy_WB, box.half_extents)]
    reference = CollisionFeedbackEstimator(
        boxes, cfg.radius_m, cfg.force_model, stiffness_N_per_m=cfg.stiffness_N_per_m, max_force_N=cfg.max_force_N
    )
    context = reference.CreateDefaultContext()
    reference.get_position_input_port().FixValue(context, p)
    np.testing.assert_allclose(given, reference.get_force_output_port().Eval(context), atol=1e-12)
    top = box.p_WBo_W[2] + box.half_extents[2]  # down is into the wall: x = -(sphere bottom)
    one_axis = -local_wall_force(-(p[2] - cfg.radius_m), -top, cfg.stiffness_N_per_m, cfg.max_force_N)
    assert given[2] == pytest.approx(one_axis, abs=1e-12) and given[2] > 0.3
    received = operator.GetOutputPort("right.received_force_W").Eval(operator.GetMyContextFromRoot(root))
    assert received[2] > 0.3 and received[2] != given[2]


def _scripted_press(render_at: str):
    """The press with a scripted stylus (no device model; the planner batches): down at 12.5 mm/s for 1 s
    into the box, then held."""
    text = press_scenario_text(render_at, 100.0, duration_s=2.5).replace("omni: {device_model: true}", "")
    text = text.replace(
        "- {t: 3.5, p_DS_D: [0.0, -0.0025, 0.0]}",
        "- {t: 1.2, p_DS_D: [0.0, -0.0025, 0.0]}\n        - {t: 1.4, p_DS_D: [0.0, 0.0, 0.0]}",
    )
    scenario = load_scenario(data=text)
    logs, _ = run_scenario(scenario, progress=False)
    return scenario, logs["right"]


def test_local_force_leads_the_robot_path_by_the_loop_lag():
    """The same scripted press rendered both ways: the robot path's force is the local wall's, late by the
    robot's lag behind its target plus the feedback link (its delay and the state sample, one robot period);
    the arm's motion does not change (the force moves no scripted stylus)."""
    scenario, local = _scripted_press("operator")
    _, robot = _scripted_press("robot")
    np.testing.assert_array_equal(local.signals["ee_pose"], robot.signals["ee_pose"])
    t = local.t
    f_local, f_robot = local.signals["rendered_force"], robot.signals["rendered_force"]
    assert np.abs(f_local).max() > 0.5
    lead = tracking_lag(t, f_local, f_robot, max_lag_s=0.2)
    servo_lag = tracking_lag(t, local.signals["target_pose"][:, :3], local.p_ee, max_lag_s=0.2)
    feedback = scenario.feedback_link.delay_s + 1.0 / scenario.robot.state_rate_hz
    log_period = 1.0 / scenario.log_rate_hz
    assert servo_lag > 0.0
    assert servo_lag + feedback - log_period <= lead <= servo_lag + feedback + log_period
    # The lift's servo (critically damped, with the guard's feed-forward) follows the diagram's arm.
    z_target, z_tool = robot.signals["target_pose"][:, 2], robot.p_ee[:, 2]
    assert np.sqrt(np.mean((servo_follow(t, z_target) - z_tool) ** 2)) < 1e-4


def test_device_model_press_below_and_above_the_local_walls_boundary():
    """The teleoperation diagram with the held stylus (omni.device_model) on the local wall: at 0.9 of the
    lift's boundary the contact's oscillation dies out at the lift's own rate, at 1.1 it grows until it
    leaves the wall."""
    boundary = rate_control_max_stiffness(DEVICE, "operator")
    below = run_press("operator", 0.9 * boundary, duration_s=4.0)
    predicted = math.log(rate_control_spectral_radius(DEVICE, 0.9 * boundary, "operator")) * 1000.0
    assert not below["active"] and below["growth_rate_per_s"] == pytest.approx(predicted, rel=0.1)
    above = run_press("operator", 1.1 * boundary, duration_s=4.0)
    assert above["active"] and above["buzzing"]


@settings(max_examples=15, deadline=None)
@given(
    mass=st.floats(0.05, 1.0),
    damping=st.floats(0.5, 20.0),
    hand_stiffness=st.floats(20.0, 500.0),
    gain=st.floats(1.0, 20.0),
)
def test_fast_sampled_local_wall_meets_routh_for_any_hand(mass, damping, hand_stiffness, gain):
    """For any held stylus and gain, the lift sampled fast against the loop's own time scales (100 kHz)
    gives the continuous Routh bound, to the sampling's first-order correction."""
    device = held_stylus(
        device_mass_kg=0.5 * mass,
        hand_mass_kg=0.5 * mass,
        device_damping_Ns_per_m=0.0,
        hand_damping_Ns_per_m=damping,
        hand_stiffness_N_per_m=hand_stiffness,
    )
    routh = routh_max_stiffness(device, gain)
    lift = rate_control_max_stiffness(device, "operator", gain_per_s=gain, device_rate_hz=1e5, rel_tol=1e-5)
    assert lift == pytest.approx(routh, rel=0.015)


def test_device_model_press_on_the_robot_path_buzzes_by_the_lifts_boundary():
    """The robot path at the default cell (100 Hz, 10 ms each way, 25 rad/s): calm at 0.8 of the lift's
    boundary, active at 1.1. The diagram's own boundary lies in between, 10 to 20 % below the lift (the arm
    lags more than the servo model at the contact's frequency: docs/force_feedback_stability.md, section 10)."""
    cell = {"robot_rate_hz": 100.0, "delay_s": 0.01, "servo_bandwidth_rad_s": 25.0}
    boundary = rate_control_max_stiffness(DEVICE, "robot", **cell)
    assert 380.0 < boundary < 480.0
    assert not run_press("robot", 0.8 * boundary, duration_s=4.0, **cell)["active"]
    assert run_press("robot", 1.1 * boundary, duration_s=4.0, **cell)["active"]
