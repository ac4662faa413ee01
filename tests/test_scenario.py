"""Scenario files: loading, defaults, and clear errors naming the bad field."""

import re

import pytest

from drake_baxter.errors import ConfigurationError
from drake_baxter.scenario import MAX_DURATION_S, SCENARIO_DIR, Scenario, load_scenario, with_overrides


@pytest.mark.parametrize("path", sorted(SCENARIO_DIR.glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_scenarios_load(path):
    """Every shipped scenario file loads and validates."""
    assert isinstance(load_scenario(path), Scenario)


def test_default_is_dual_arm():
    """Without a file, the default is the dual-arm scenario."""
    scenario = load_scenario()
    assert scenario.name == "teleop_dual"
    assert sorted(arm.side for arm in scenario.arms) == ["left", "right"]


@pytest.mark.parametrize(
    "text, field",
    [
        ("{bogus: 1}", "bogus"),
        ("{omni: {rate_hz: fast}}", "omni.rate_hz"),
        ("{omni: {rate_hz: 0}}", "omni.rate_hz"),
        ("{robot: {command_rate_hz: -100}}", "robot.command_rate_hz"),
        ("{robot: {command_rate_hz: 300}}", "robot.command_rate_hz"),
        ("{planner: {rate_hz: 300}}", "planner.rate_hz"),
        ("{planner: {method: magic}}", "planner.method"),
        ("{command_link: {loss_probability: 1.5}}", "command_link.loss_probability"),
        ("{arms: [{side: middle}]}", "arms[0].side"),
        ("{arms: [{side: right, q0: [0, 0, 0, 3.0, 0, 0, 0]}]}", "arms[0].q0"),
        ("{arms: [{side: right}, {side: right}]}", "arms"),
        ("{arms: [{stylus: {keyframes: [{t: 0, p_DS_D: [0.5, 0, 0]}]}}]}", "arms[0].stylus"),
        ("{obstacles: [{half_extents: [0.1, -0.1, 0.1]}]}", "obstacles[0].half_extents"),
        ("{duration_s: .nan}", "duration_s"),
        ("[1, 2]", "<root>"),
    ],
)
def test_malformed_scenarios_name_the_field(text, field):
    """A malformed or invalid scenario raises ConfigurationError that names the offending field."""
    with pytest.raises(ConfigurationError, match=field.replace("[", r"\[").replace("]", r"\]")):
        load_scenario(data=text)


def test_missing_file():
    """A missing scenario file is a clear error."""
    with pytest.raises(ConfigurationError, match="not found"):
        load_scenario("no/such/file.yaml")


def test_with_overrides_does_not_mutate():
    """with_overrides returns a validated copy and leaves the input alone."""
    scenario = load_scenario()
    shorter = with_overrides(scenario, duration_s=1.0)
    assert shorter.duration_s == 1.0 and scenario.duration_s == 14.0
    with pytest.raises(ConfigurationError, match="duration_s"):
        with_overrides(scenario, duration_s=0.0)


# --- Issue 15 family 6 (physical ranges), 7 (configurations that can never work), 9 (nonsense accepted),
# and issue 10 item 5 (the --scenario-text overlay).


@pytest.mark.parametrize(
    "overlay, field",
    [
        ("omni: {rate_hz: 1.0e7}", "omni.rate_hz"),  # 10 MHz haptics
        ("omni: {rate_hz: 1e7}", "omni.rate_hz"),  # YAML 1.1 reads 1e7 as text: still a number
        ("command_link: {delay_s: 1.0e4}", "command_link.delay_s"),  # a link delay of 10^4 s
        ("{duration_s: 2.0, feedback_link: {jitter_s: 3.0}}", "feedback_link.jitter_s"),  # longer than the run
        ("log_rate_hz: 1.0e6", "log_rate_hz"),  # 1 MHz logs
        ("duration_s: 1.0e9", "duration_s"),
        ("{duration_s: 3000.0, log_rate_hz: 500.0}", "duration_s"),  # 1.5 million log samples
        ("plant: {time_step: 1.0e-9}", "plant.time_step"),
        ("omni: {linear_gain: 1.0e300}", "omni.linear_gain"),
        ("collision: {stiffness_N_per_m: 1.0e300}", "collision.stiffness_N_per_m"),
        ("collision: {max_force_N: 100.0}", "collision.max_force_N"),
        ("obstacles: [{p_WBo_W: [1.0e6, 0, 0]}]", "obstacles[0].p_WBo_W"),
        ("random_seed: -1", "random_seed"),
        ("simulator: {integration_scheme: magic}", "simulator.integration_scheme"),
        ("simulator: {start_time: 5.0}", "simulator.start_time"),
        ("plant: {contact_surface_representation: lumps}", "plant.contact_surface_representation"),
        ("plant: {bogus: 1}", "plant.bogus"),
        ("plant: {time_step: fast}", "plant.time_step"),
        ("duration_s: 1" + "0" * 400, "duration_s"),  # an integer no float can hold
    ],
)
def test_values_outside_their_physical_range_are_refused(overlay, field):
    """Values that pass a type check but would exhaust memory or run for days fail, naming the field."""
    with pytest.raises(ConfigurationError, match=f"scenario field {re.escape(field)}"):
        load_scenario(overlay=overlay)


@pytest.mark.parametrize(
    "overlay, match",
    [
        ("planner: {command_timeout_s: 0.0005}", "planner.command_timeout_s: 0.0005 s is not longer than the haptic"),
        ("robot: {command_timeout_s: 0.005}", "robot.command_timeout_s: 0.005 s is not longer than the gap"),
        ("duration_s: 0.02", "duration_s: .* the summary needs at least 8"),
        ("name: ../../outside", "scenario field name"),
        ("name: /tmp/abs", "scenario field name"),
        (
            "obstacles: [{name: b, p_WBo_W: [0.6, -0.8, 0.3], half_extents: [0.5, 0.5, 0.5]}]",
            r"obstacles\[0\]: box 'b' encloses the right end-effector",
        ),
        ("obstacles: [{name: 'a/b'}]", r"obstacles\[0\].name"),
    ],
)
def test_configurations_that_can_never_work_are_refused_up_front(overlay, match):
    """A timeout shorter than a tick, a run too short to summarise, a name that would leave out/, a box
    around the starting end effector: refused before anything is built."""
    with pytest.raises(ConfigurationError, match=match):
        load_scenario(SCENARIO_DIR / "teleop_right.yaml", overlay=overlay)


def test_scenario_text_overlays_the_file_like_drakes_load_scenario():
    """Mappings merge field by field (the file's other values stay), lists are replaced whole, Drake's
    own config structs merge too; the result is validated as a whole."""
    base = load_scenario(SCENARIO_DIR / "teleop_dual.yaml")
    over = load_scenario(
        SCENARIO_DIR / "teleop_dual.yaml",
        overlay="{duration_s: 2.0, omni: {rate_hz: 500.0}, plant: {time_step: 0.001},"
        " obstacles: [], simulator: {target_realtime_rate: 1.0}}",
    )
    assert over.duration_s == 2.0 and over.omni.rate_hz == 500.0
    assert over.omni.linear_gain == base.omni.linear_gain and over.arms == base.arms
    assert over.plant.time_step == 0.001 and over.plant.contact_model == base.plant.contact_model
    assert over.obstacles == [] and over.simulator.target_realtime_rate == 1.0
    assert load_scenario(overlay="").duration_s == load_scenario().duration_s  # an empty overlay changes nothing
    with pytest.raises(ConfigurationError, match="invalid scenario .* with --scenario-text: scenario field planner"):
        load_scenario(overlay="planner: {rate_hz: 300.0}")  # valid alone, not with the file's 1 kHz Omni


def test_shipped_scenarios_pass_the_ranges_they_document():
    """Every field of the shipped files is inside its documented range (so the ranges are not too tight)."""
    for path in SCENARIO_DIR.glob("*.yaml"):
        scenario = load_scenario(path)
        assert with_overrides(scenario, duration_s=MAX_DURATION_S / 10).duration_s == MAX_DURATION_S / 10


# --- Issue 14 part 2: the servo bandwidth as a scenario field.


@pytest.mark.parametrize("value", ["4.9", "100.5", ".nan", ".inf", "-25.0", "fast"])
def test_servo_bandwidth_outside_its_range_is_refused(value):
    """robot.servo_bandwidth_rad_s must be a finite number in [5, 100] rad/s."""
    with pytest.raises(ConfigurationError, match=r"scenario field robot\.servo_bandwidth_rad_s"):
        load_scenario(overlay=f"robot: {{servo_bandwidth_rad_s: {value}}}")


def test_servo_bandwidth_sets_the_pd_gains_and_defaults_to_the_model():
    """Default 25 rad/s: the URDF's gains as loaded. Another bandwidth w: p = I w^2 + b w and
    d = max(2 I w - b, 0) with I the joint's mass-matrix diagonal at the ready pose, the arm alone
    (the rule of tools/make_baxter_models.py)."""
    import numpy as np
    from pydrake.math import RigidTransform
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant
    from pydrake.systems.framework import DiagramBuilder

    from drake_baxter.robot import baxter_spec as spec
    from drake_baxter.robot.model import READY_POSE, add_baxter, models_dir
    from drake_baxter.stations.robot import add_robot_plant

    names = spec.arm_joint_names("right")

    def gains(plant):
        return {name: plant.GetJointActuatorByName(f"{name}_motor").get_controller_gains() for name in names}

    assert load_scenario().robot.servo_bandwidth_rad_s == spec.SERVO_BANDWIDTH_RAD_S == 25.0
    as_loaded = MultibodyPlant(0.0)
    add_baxter(as_loaded)
    loaded, default = gains(as_loaded), gains(add_robot_plant(DiagramBuilder(), load_scenario())[0])
    assert all((default[n].p, default[n].d) == (loaded[n].p, loaded[n].d) for n in names)

    fast = gains(add_robot_plant(DiagramBuilder(), load_scenario(overlay="robot: {servo_bandwidth_rad_s: 50.0}"))[0])
    arm_plant = MultibodyPlant(0.0)
    (arm,) = Parser(arm_plant).AddModels(str(models_dir() / "baxter_right_arm.urdf"))
    arm_plant.WeldFrames(arm_plant.world_frame(), arm_plant.GetFrameByName("right_arm_mount", arm), RigidTransform())
    arm_plant.Finalize()
    context = arm_plant.CreateDefaultContext()
    arm_plant.SetPositions(context, arm, READY_POSE["right"])
    for name, m in zip(names, np.diag(arm_plant.CalcMassMatrix(context))):
        b = arm_plant.GetJointByName(name).default_damping()
        assert fast[name].p == pytest.approx(m * 50.0**2 + b * 50.0, rel=1e-4)
        assert fast[name].d == pytest.approx(max(2 * m * 50.0 - b, 0.0), rel=1e-4, abs=1e-3)
