"""Scenario files: loading, defaults, and clear errors naming the bad field."""

import pytest

from drake_baxter.errors import ConfigurationError
from drake_baxter.scenario import SCENARIO_DIR, Scenario, load_scenario, with_overrides


@pytest.mark.parametrize("path", sorted(SCENARIO_DIR.glob("*.yaml")), ids=lambda p: p.name)
def test_shipped_scenarios_load(path):
    """Every shipped scenario file loads and validates."""
    assert isinstance(load_scenario(path), Scenario)


def test_default_is_dual_arm():
    """Without a file, the default is the dual-arm scenario."""
    scenario = load_scenario()
    assert scenario.name == "teleop_dual"
    assert sorted(arm.side for arm in scenario.arms) == ["left", "right"]


@pytest.mark.parametrize("text, field", [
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
])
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
