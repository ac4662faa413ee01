"""Baxter's contact safety: the momentum observer against independent torques, the trip, the hold, suppression."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import Adder, ConstantVectorSource, Sine, TrajectorySource, VectorLogSink
from pydrake.trajectories import PiecewisePolynomial

from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.momentum_observer import impact_ratio, observer_step
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import READY_POSE
from drake_baxter.scenario import ArmConfig, BoxConfig, SafetyConfig, Scenario, load_scenario, validate
from drake_baxter.stations.robot import add_robot_plant, make_robot_station
from drake_baxter.stations.teleop import set_initial_state
from drake_baxter.stations.timing import plan_timing
from drake_baxter.systems.contact_safety import ArmsMomentumTerms, ContactSafety, arm_momentum_terms
from drake_baxter.systems.gripper_servo import finger_desired_state

GAIN, STEP = 100.0, 0.002
#: A post in the right forearm's path when s0 swings in from the ready pose (0.16 m from it at the start).
POST = BoxConfig(name="post", p_WBo_W=[0.77, -0.63, 0.40], half_extents=[0.03, 0.03, 0.15])


@settings(max_examples=50, deadline=None)
@given(st.floats(0.1, 10.0), st.floats(-20.0, 20.0), st.floats(-5.0, 5.0), st.floats(10.0, 400.0))
def test_observer_of_a_constant_inertia_is_the_discrete_first_order_lag(inertia, tau, tau_ext, gain):
    """A constant inertia driven by tau + tau_ext (no C, no gravity): r_k = tau_ext (1 - (1 - K h)^k) exactly."""
    p_hat, r, p, v = np.zeros(1), np.zeros(1), np.zeros(1), 0.0
    for k in range(1, 60):
        v += STEP * (tau + tau_ext) / inertia
        p = np.array([inertia * v])
        p_hat, r = observer_step(p_hat, r, np.zeros(1), p, np.array([tau]), np.zeros(1), gain, STEP)
        assert r[0] == pytest.approx(tau_ext * (1.0 - (1.0 - gain * STEP) ** k), abs=1e-9 * (1 + abs(tau) * k))


def test_impact_ratio_is_the_largest_joint_over_its_threshold():
    """impact_ratio is max_i |r_i| / threshold_i."""
    assert impact_ratio(np.array([1.0, -6.0, 0.5]), np.array([10.0, 3.0, 0.25])) == pytest.approx(2.0)


def test_residual_matches_an_applied_generalized_force_on_a_moving_arm():
    """The right arm swinging (0.3 rad at 2 rad/s, every joint) with a known generalized force on its
    joints: from 0.3 s on (past the start's jerk: the command starts at 0.6 rad/s with the arm at rest,
    0.067 N m of error on s1 at 0.1 s) the residual equals that force within 0.02 N m."""
    scenario = validate(Scenario())
    builder = DiagramBuilder()
    plant, _, instances, _ = add_robot_plant(builder, scenario)
    q0 = np.asarray(scenario.arms[0].q0)
    sine = builder.AddSystem(
        Sine(
            np.concatenate([np.full(7, 0.3), np.full(7, 0.6)]),
            np.full(14, 2.0),
            np.concatenate([np.zeros(7), np.full(7, np.pi / 2)]),
        )
    )
    offset = builder.AddSystem(ConstantVectorSource(np.concatenate([q0, np.zeros(7)])))
    desired = builder.AddSystem(Adder(2, 14))
    builder.Connect(sine.get_output_port(0), desired.get_input_port(0))
    builder.Connect(offset.get_output_port(), desired.get_input_port(1))
    observer = builder.AddSystem(
        ContactSafety(
            plant,
            instances,
            "right",
            q0,
            spec.arm_limits(),
            time_step=plant.time_step(),
            gain=GAIN,
            threshold=1e3,
            hold_s=2.0,
            return_acceleration=10.0,
        )
    )
    builder.Connect(desired.get_output_port(), observer.GetInputPort("desired_state_in"))
    builder.Connect(
        observer.GetOutputPort("desired_state"), plant.get_desired_state_input_port(instances.arms["right"])
    )
    builder.Connect(plant.get_state_output_port(), observer.GetInputPort("plant_state"))
    builder.Connect(plant.get_net_actuation_output_port(instances.arms["right"]), observer.GetInputPort("actuation"))
    fingers = builder.AddSystem(ConstantVectorSource(finger_desired_state(0.0, 0.0)))
    builder.Connect(fingers.get_output_port(), plant.get_desired_state_input_port(instances.grippers["right"]))
    tau_ext = np.array([3.0, -2.0, 1.0, 2.0, 0.5, -0.5, 0.3])
    applied = np.zeros(plant.num_velocities())
    applied[[plant.GetJointByName(name).velocity_start() for name in spec.arm_joint_names("right")]] = tau_ext
    force = builder.AddSystem(ConstantVectorSource(applied))
    builder.Connect(force.get_output_port(), plant.get_applied_generalized_force_input_port())
    sink = builder.AddSystem(VectorLogSink(7, STEP))
    builder.Connect(observer.GetOutputPort("external_torque"), sink.get_input_port())
    simulator = Simulator(builder.Build())
    plant.SetPositions(plant.GetMyMutableContextFromRoot(simulator.get_mutable_context()), instances.arms["right"], q0)
    simulator.AdvanceTo(1.5)
    log = sink.FindLog(simulator.get_context())
    settled = log.sample_times() > 0.3
    assert np.abs(log.data()[:, settled] - tau_ext[:, None]).max() < 0.02


def _run_post(duration_s: float, *, suppress=None, **safety):
    """The right arm's s0 ramps +0.6 rad in 1 s from the ready pose into POST; logs every plant step."""
    scenario = Scenario(
        duration_s=duration_s, arms=[ArmConfig(side="right", q0=READY_POSE["right"].tolist())], obstacles=[POST]
    )
    scenario.safety = SafetyConfig(contact_safety=True, **safety)
    scenario = validate(scenario)
    builder = DiagramBuilder()
    station, plant, instances = make_robot_station(scenario, plan_timing(scenario))
    builder.AddSystem(station)
    q0 = READY_POSE["right"]
    q1 = q0.copy()
    q1[0] += 0.6
    source = builder.AddSystem(
        TrajectorySource(PiecewisePolynomial.FirstOrderHold([0.0, 0.1, 1.1], np.stack([q0, q0, q1], 1)))
    )
    builder.Connect(source.get_output_port(), station.GetInputPort("right.q_command"))
    age = builder.AddSystem(ConstantVectorSource([0.0]))
    builder.Connect(age.get_output_port(), station.GetInputPort("right.command_age"))
    if suppress is not None:
        flag = builder.AddSystem(ConstantVectorSource([suppress]))
        builder.Connect(flag.get_output_port(), station.GetInputPort("right.suppress_contact_safety"))
    sinks = {}
    for name in ("state", "external_torque", "contact_torque", "collision_detection_state"):
        port = station.GetOutputPort(f"right.{name}")
        sinks[name] = builder.AddSystem(VectorLogSink(port.size(), STEP))
        builder.Connect(port, sinks[name].get_input_port())
    simulator = Simulator(builder.Build())
    set_initial_state({}, plant, instances, scenario, simulator.get_mutable_context())
    simulator.Initialize()
    simulator.AdvanceTo(duration_s)
    logs = {name: sink.FindLog(simulator.get_context()) for name, sink in sinks.items()}
    return logs["state"].sample_times(), {name: log.data() for name, log in logs.items()}


@pytest.fixture(scope="module")
def pressed():
    """The post run with contact safety suppressed at its input port: the arm hits and keeps pressing."""
    return _run_post(1.5, suppress=1.0)


@pytest.fixture(scope="module")
def tripped():
    """The post run with contact safety on."""
    return _run_post(3.0)


def test_residual_is_drakes_contact_torque_low_passed(pressed):
    """Against Drake's own generalized contact forces on the arm (the plant's output), low-passed by the
    observer's discrete first-order lag: within 2 % of the peak on every joint, through the impact and the press."""
    _, logs = pressed
    contact, r = logs["contact_torque"], logs["external_torque"]
    reference = np.zeros_like(contact)
    for k in range(1, contact.shape[1]):
        reference[:, k] = (1.0 - GAIN * STEP) * reference[:, k - 1] + GAIN * STEP * contact[:, k]
    assert np.abs(contact).max() > 100.0  # it is a hard hit
    assert np.all(np.abs(r - reference).max(axis=1) <= 0.02 * np.abs(reference).max(axis=1) + 1e-3)
    assert logs["collision_detection_state"][1, -1] == 0  # suppressed: no trip


def test_a_scripted_impact_trips_and_holds_the_arm_then_it_moves_again(tripped):
    """Swinging into the post trips at the first contact, holds s0 where it was for the 2 s hold, and
    then the arm moves back towards the command within its speed limits (and trips again on the post)."""
    t, logs = tripped
    detection, contact, q = logs["collision_detection_state"], logs["contact_torque"], logs["state"][:7]
    first_contact = np.argmax(np.abs(contact).max(axis=0) > 1e-6)
    trip = np.argmax(detection[0] > 0.5)
    assert detection[0].max() == 1.0 and trip - first_contact <= 1
    held = (t > t[trip] + 0.1) & (t < t[trip] + 2.0)
    assert np.all(detection[0, held] == 1.0)
    assert np.abs(q[:, held] - q[:, [trip]]).max() < 0.01
    assert detection[1, -1] == 2  # the return met the post again
    second = np.flatnonzero(np.diff(detection[1]) > 0)[1] + 1
    back = (t > t[trip] + 2.0) & (t < t[second])  # the return, within the speed limits
    assert back.any() and np.all(np.abs(logs["state"][7:, back]) <= spec.arm_limits().velocity[:, None])
    assert 1.0 < detection[3, -1] == detection[2].max()


def test_suppression_by_scenario_setting():
    """suppress_contact_right: the same impact does not trip (the residual still sees it)."""
    _, logs = _run_post(0.6, suppress_contact_right=True)
    assert logs["collision_detection_state"][1, -1] == 0
    assert logs["collision_detection_state"][3, -1] > 1.0


def test_contact_safety_is_off_by_default_and_on_in_live_teleop():
    """The default scenario has no ContactSafety (its ports report zeros); a live teleop scenario turns it on."""
    from drake_baxter.jobs.teleop import live_scenario

    scenario = validate(Scenario())
    assert not scenario.safety.contact_safety
    station, _, _ = make_robot_station(scenario, plan_timing(scenario))
    assert not station.HasSubsystemNamed("right.contact_safety")
    assert station.GetOutputPort("right.collision_detection_state").size() == 4
    assert live_scenario(scenario, ["right"], "independent", 1.0).safety.contact_safety


@pytest.mark.parametrize(
    "overlay, field",
    [
        ("{safety: {impact_threshold_Nm: [10, 10, 10, 10, 3, 3, -3]}}", "safety.impact_threshold_Nm"),
        ("{safety: {impact_threshold_Nm: [10, 10, 10]}}", "safety.impact_threshold_Nm"),
        ("{safety: {impact_threshold_Nm: [10, 10, 10, 10, 3, 3, .nan]}}", "safety.impact_threshold_Nm"),
        ("{safety: {impact_hold_s: -1}}", "safety.impact_hold_s"),
        ("{safety: {observer_gain_per_s: 0}}", "safety.observer_gain_per_s"),
        ("{safety: {observer_gain_per_s: 900}}", "safety.observer_gain_per_s"),
        ("{safety: {contact_safety: 1}}", "contact_safety"),
    ],
)
def test_bad_contact_safety_settings_are_refused_by_name(overlay, field):
    """A negative, missing or non-finite threshold, a negative hold, a gain past 1 / plant step, a non-bool switch."""
    with pytest.raises(ConfigurationError, match=field.replace(".", r"\.")):
        load_scenario(overlay=overlay)


def test_bench_row_times_one_observer_sample():
    """bench_contact_safety gives a positive median and p95 per sample, at the plant's rate (no timing asserted)."""
    from drake_baxter.jobs.bench import bench_contact_safety

    result = bench_contact_safety(5)
    assert result["sample_us"]["median"] > 0 and result["sample_us"]["n"] == 5 and result["rate_hz"] == 500.0


@pytest.fixture(scope="module")
def two_arm_plant():
    """The default scenario's plant (both arms, grippers and the scene's free objects) and its instances."""
    builder = DiagramBuilder()
    plant, _, instances, _ = add_robot_plant(builder, validate(Scenario()))
    return plant, instances


def _arm_indices(plant, instances, side):
    joints = [plant.GetJointByName(name) for name in spec.arm_joint_names(side)]
    moving = [
        plant.get_joint(index)
        for instance in (instances.arms[side], instances.grippers[side])
        for index in plant.GetJointIndices(instance)
    ]
    moving = [joint for joint in moving if joint.num_positions() == 1 and joint.num_velocities() == 1]
    return (
        np.array([joint.velocity_start() for joint in joints]),
        np.array([joint.position_start() for joint in moving], dtype=int),
        np.array([joint.velocity_start() for joint in moving], dtype=int),
    )


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_both_arms_terms_at_once_are_bit_identical_to_each_arms_own(two_arm_plant, seed):
    """ArmsMomentumTerms (M, bias and gravity once, M(q +- delta) with both arms moved) gives each arm
    exactly (bit for bit) what arm_momentum_terms gives it alone, at random states (every joint's
    position and velocity random, free objects included)."""
    plant, instances = two_arm_plant
    rng = np.random.default_rng(seed)
    context = plant.CreateDefaultContext()
    q = plant.GetPositions(context) + rng.uniform(-0.5, 0.5, plant.num_positions())
    plant.SetPositions(context, q)
    plant.SetVelocities(context, rng.uniform(-2.0, 2.0, plant.num_velocities()))
    state = plant.GetPositionsAndVelocities(context)
    together = ArmsMomentumTerms(plant)
    for side in spec.SIDES:
        together.add_arm(side, *_arm_indices(plant, instances, side))
    for side in spec.SIDES:
        p, beta = together.terms(state, side)
        p_own, beta_own = arm_momentum_terms(plant, context, *_arm_indices(plant, instances, side))
        assert p.tobytes() == p_own.tobytes() and beta.tobytes() == beta_own.tobytes()
    np.testing.assert_array_equal(plant.GetPositionsAndVelocities(context), state)  # the context left as it was


def test_arms_momentum_terms_refuses_an_arm_twice(two_arm_plant):
    """Registering one arm twice (its joints would be moved twice) is a clear error."""
    plant, instances = two_arm_plant
    together = ArmsMomentumTerms(plant)
    together.add_arm("right", *_arm_indices(plant, instances, "right"))
    with pytest.raises(ConfigurationError, match="already registered"):
        together.add_arm("right", *_arm_indices(plant, instances, "right"))
