"""The joint-angle measurement model (numerics/joint_sensing.py): its statistics against the uniform
distribution's formulas, its bounds against thesis 5.2.3, its determinism, and the RobotStation with it."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.systems.analysis import Simulator
from scipy import stats

from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.joint_sensing import (
    NEAR_LIMIT_BAND_RAD,
    accuracy_bounds,
    measurement_errors,
)
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.scenario import load_scenario, validate
from drake_baxter.stations.robot import held_robot_station

#: Samples per statistics test: the sample variance's relative standard error is sqrt(0.8 / n) = 0.4 %.
N = 50_000


def _errors(bound_deg: float, n: int = N, seed: int = 3) -> np.ndarray:
    bounds = np.full(7, math.radians(bound_deg))
    return np.array([measurement_errors(seed, 0, k, bounds) for k in range(1, n // 7 + 2)]).ravel()[:n]


@pytest.mark.parametrize("bound_deg", [0.10, 0.25])
def test_errors_have_the_uniform_distributions_moments_and_bound(bound_deg):
    """Mean 0 (within 5 standard errors), variance a^2/3 (within 2 %), |e| <= a, and a KS test against U(-a, a)."""
    a = math.radians(bound_deg)
    e = _errors(bound_deg)
    assert abs(e.mean()) < 5 * a / math.sqrt(3 * N)
    assert e.var() == pytest.approx(a * a / 3, rel=0.02)
    assert np.abs(e).max() <= a
    assert stats.kstest(e, stats.uniform(loc=-a, scale=2 * a).cdf).pvalue > 1e-3


def test_joints_and_samples_are_uncorrelated():
    """Neighbouring joints and consecutive samples of one joint have correlation within 5 / sqrt(n) of 0."""
    e = np.array([measurement_errors(5, 1, k, np.ones(7)) for k in range(1, 5001)])
    bound = 5 / math.sqrt(len(e))
    assert abs(np.corrcoef(e[:, 0], e[:, 1])[0, 1]) < bound
    assert abs(np.corrcoef(e[1:, 3], e[:-1, 3])[0, 1]) < bound


def test_bounds_are_the_specifications_in_mid_range_and_near_limits():
    """0.10 deg at mid-range, 0.25 deg within the band of a limit or past it (thesis 5.2.3)."""
    limits = spec.arm_limits()
    mid = (limits.lower + limits.upper) / 2
    np.testing.assert_allclose(accuracy_bounds(mid, limits.lower, limits.upper), math.radians(0.10))
    near = mid.copy()
    near[4] = limits.upper[4] - NEAR_LIMIT_BAND_RAD / 2
    near[1] = limits.lower[1] - 0.01
    bounds = accuracy_bounds(near, limits.lower, limits.upper)
    assert bounds[4] == bounds[1] == pytest.approx(math.radians(0.25))
    assert bounds[0] == pytest.approx(math.radians(0.10))


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**63 - 1), st.integers(0, 1), st.integers(1, 10**9))
def test_draws_are_a_function_of_seed_stream_and_sample(seed, stream, sample):
    """The same (seed, stream, sample) gives the same errors; another seed gives others."""
    bounds = np.full(7, 1e-3)
    first = measurement_errors(seed, stream, sample, bounds)
    np.testing.assert_array_equal(first, measurement_errors(seed, stream, sample, bounds))
    assert not np.array_equal(first, measurement_errors(seed + 1, stream, sample, bounds))


def _run_station(joint_sensing: str, seconds: float = 0.1):
    scenario = load_scenario()
    scenario.robot.joint_sensing = joint_sensing
    diagram, station, context = held_robot_station(validate(scenario))
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo(seconds)
    sub = station.GetMyContextFromRoot(simulator.get_context())
    side = scenario.arms[0].side
    return (
        station.GetOutputPort(f"{side}.q_measured").Eval(sub),
        station.GetOutputPort(f"{side}.state").Eval(sub)[:7],
        station,
    )


def test_station_measures_within_the_specification_and_exactly_by_default():
    """With rethink_spec q_measured differs from the plant's q by at most 0.25 deg (and not by 0); by default not at
    all."""
    measured, true, station = _run_station("rethink_spec")
    error = np.abs(measured - true)
    assert 0.0 < error.max() <= math.radians(0.25) + 1e-15
    measured, true, station = _run_station("exact")
    np.testing.assert_array_equal(measured, true)
    assert not station.HasSubsystemNamed("right.joint_sensor")


def test_an_unknown_sensing_model_is_a_clear_error():
    """robot.joint_sensing must name one of the models."""
    scenario = load_scenario()
    scenario.robot.joint_sensing = "perfect"
    with pytest.raises(ConfigurationError, match="robot.joint_sensing: must be one of"):
        validate(scenario)


def test_the_switch_is_one_yaml_field_off_by_default():
    """robot.joint_sensing defaults to exact and turns on from YAML (what a preset sets)."""
    assert load_scenario().robot.joint_sensing == "exact"
    assert load_scenario(overlay="robot: {joint_sensing: rethink_spec}").robot.joint_sensing == "rethink_spec"
