"""Tests of the vibration metric computed from joint-velocity logs."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.vibration import oscillation_metrics

RATE = 1000.0  # log rate [Hz]
T = np.arange(0, 10.0 + 0.5 / RATE, 1 / RATE)  # 10 s, both ends included


def test_low_frequency_sinusoid_is_calm():
    """A 0.5 Hz velocity gives an index near 0 and is not vibrating."""
    m = oscillation_metrics(T, 0.3 * np.sin(2 * np.pi * 0.5 * T))
    assert m["oscillation_index"] < 1e-3 and not m["vibrating"] and not m["diverged"]


@pytest.mark.parametrize("amplitude_ratio", [1.0, 0.4, 2.0])
def test_equal_power_split_closed_form(amplitude_ratio):
    """Low + 20 Hz sinusoids: index = b^2 / (a^2 + b^2) (1/2 for equal amplitudes)."""
    a, b = 0.3, 0.3 * amplitude_ratio
    qdot = a * np.sin(2 * np.pi * 0.5 * T) + b * np.sin(2 * np.pi * 20.0 * T + 0.3)
    m = oscillation_metrics(T, qdot)
    assert m["hf_power_ratio"] == pytest.approx(b**2 / (a**2 + b**2), abs=2e-3)
    assert m["vibrating"] == (b**2 / (a**2 + b**2) > 0.2)


def test_power_is_summed_over_joints():
    """Two joints, one calm and one at 20 Hz with the same amplitude: index 1/2."""
    qdot = np.column_stack([np.sin(2 * np.pi * 0.4 * T), np.sin(2 * np.pi * 20 * T)])
    assert oscillation_metrics(T, qdot)["oscillation_index"] == pytest.approx(0.5, abs=2e-3)


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 30), st.floats(0.05, 3.0))
def test_sign_reversals_of_a_cosine(frequency, amplitude):
    """A cosine of f Hz over a whole number of periods reverses 2 f times per second."""
    m = oscillation_metrics(T, amplitude * np.cos(2 * np.pi * frequency * T))
    assert m["sign_reversals_per_s"][0] * 10.0 == pytest.approx(2 * frequency * 10.0)


def test_noise_below_floor_gives_no_reversals():
    """White noise smaller than the floor, on a zero mean, gives zero reversals."""
    noise = np.random.default_rng(0).uniform(-0.009, 0.009, size=(T.size, 3))
    m = oscillation_metrics(T, noise, noise_floor=0.01)
    np.testing.assert_array_equal(m["sign_reversals_per_s"], 0.0)


def test_non_uniform_sampling_raises():
    """Irregular sample times raise ConfigurationError."""
    t = T.copy()
    t[500] += 2e-4
    with pytest.raises(ConfigurationError, match="uniformly"):
        oscillation_metrics(t, np.zeros_like(t))
    with pytest.raises(ConfigurationError, match="t must be finite"):
        oscillation_metrics(np.full(10, np.nan), np.zeros(10))


def test_bad_shapes_and_parameters_raise():
    """Wrong shapes and out-of-range parameters raise ConfigurationError naming the field."""
    with pytest.raises(ConfigurationError, match="qdot"):
        oscillation_metrics(T, np.zeros((T.size + 1, 2)))
    with pytest.raises(ConfigurationError, match="command_bandwidth_hz"):
        oscillation_metrics(T, np.zeros(T.size), command_bandwidth_hz=600.0)
    with pytest.raises(ConfigurationError, match="q and q_target"):
        oscillation_metrics(T, np.zeros(T.size), q=np.zeros(T.size))
    with pytest.raises(ConfigurationError, match="vibrating_threshold"):
        oscillation_metrics(T, np.zeros(T.size), vibrating_threshold=2.0)


def test_divergence_flags():
    """Non-finite samples, large tracking error and long saturation each flag divergence."""
    qdot = 0.1 * np.sin(2 * np.pi * 0.5 * T)
    bad = qdot.copy()
    bad[-1] = np.inf
    m = oscillation_metrics(T, bad)
    assert m["diverged"] and not m["vibrating"] and np.isnan(m["oscillation_index"])
    q = np.zeros_like(T)
    assert oscillation_metrics(T, qdot, q=q + 0.6, q_target=q)["diverged"]
    assert not oscillation_metrics(T, qdot, q=q + 0.1, q_target=q)["diverged"]
    square = 1.5 * np.sign(np.sin(2 * np.pi * 0.7 * T))
    m = oscillation_metrics(T, square, speed_limit=1.5)
    assert m["diverged"] and m["saturated_fraction"] > 0.9
    assert not oscillation_metrics(T, qdot, speed_limit=1.5)["diverged"]


def test_constant_velocity_has_zero_index():
    """A constant velocity has no power after the mean is removed: index 0."""
    assert oscillation_metrics(T, np.full(T.size, 0.2))["oscillation_index"] == 0.0


def test_an_arm_held_still_is_not_vibrating_whatever_its_noise_looks_like():
    """Numerical noise (1e-6 rad/s at 20 Hz, all of its power above the bandwidth) is no vibration; the
    same shape above the noise floor is."""
    shake = np.sin(2 * np.pi * 20.0 * T)
    quiet, loud = oscillation_metrics(T, 1e-6 * shake), oscillation_metrics(T, 0.05 * shake)
    assert quiet["oscillation_index"] > 0.99 and not quiet["vibrating"]
    assert loud["oscillation_index"] > 0.99 and loud["vibrating"]
