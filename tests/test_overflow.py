"""Issue 15, family 7: numbers that used to overflow quietly. A non-finite intermediate is a counted
rejection or a refused configuration, never a zero twist, a NaN twist or a zero contact force."""

import math
import warnings

import numpy as np
import pytest

from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.collision import CompiledFeedback, OrientedBox, feedback_force
from drake_baxter.numerics.haptics import (
    MAX_STYLUS_READING_M,
    HapticParams,
    HapticState,
    displacement_to_twist,
    process_samples,
    render_force,
)


@pytest.fixture(autouse=True)
def numpy_warnings_are_errors():
    """An overflow that only warns is the bug: every warning fails these tests."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        yield


@pytest.mark.parametrize(
    "gain, dp", [(1e308, [0.01, 0.0, 0.0]), (5.0, [1e300, 1e300, 0.0]), (1e200, [1e200, 0.0, 0.0])]
)
def test_huge_gain_or_displacement_saturates_instead_of_vanishing(gain, dp):
    """The twist keeps the displacement's direction at the speed cap (it used to be exactly zero)."""
    twist = displacement_to_twist(
        dp, [0.0, 0.0, 0.0], linear_gain=gain, angular_gain=2.0, max_linear_speed=0.25, max_angular_speed=1.0
    )
    assert np.all(np.isfinite(twist))
    assert np.linalg.norm(twist[:3]) == pytest.approx(0.25)
    direction = np.array(dp) / np.max(np.abs(dp))
    np.testing.assert_allclose(twist[:3] / 0.25, direction / np.linalg.norm(direction))


def test_ordinary_twists_keep_their_bits():
    """The overflow path only runs for rows that overflow: the usual command is bit for bit the plain formula."""
    dp = np.array([0.003, -0.02, 0.01])
    twist = displacement_to_twist(
        dp, [0.0, 0.0, 0.0], linear_gain=5.0, angular_gain=2.0, max_linear_speed=0.25, max_angular_speed=1.0
    )
    v = dp * 5.0
    assert np.array_equal(twist[:3], v * (0.25 / max(math.sqrt(float(v @ v)), 0.25)))


@pytest.mark.parametrize("reading", [1.7e308, -1e300, 2.0 * MAX_STYLUS_READING_M])
def test_absurd_stylus_readings_are_counted_rejections(reading):
    """A finite reading far outside any workspace is rejected and counted like a NaN, no NaN twist."""
    n = 4
    p = np.zeros((n, 3))
    p[2, 0] = reading
    p[3, 0] = 0.01
    R = np.tile(np.eye(3), (n, 1, 1))
    commands, state = process_samples(
        HapticState.initial(), np.arange(n) * 1e-3, p, R, [True] * n, [False] * n, HapticParams()
    )
    assert np.all(np.isfinite(commands))
    np.testing.assert_array_equal(commands[:, 9], [0, 0, 1, 1])  # the rejected count
    np.testing.assert_array_equal(commands[2, :6], 0.0)
    assert commands[3, 0] == pytest.approx(0.05) and state.rejected == 1


@pytest.mark.parametrize(
    "bad",
    [
        dict(linear_gain=math.inf),
        dict(max_linear_speed=0.0),
        dict(angular_gain=math.nan),
        dict(deadband_m=-1.0),
        dict(R_out_D=np.full((3, 3), np.nan)),
    ],
)
def test_parameters_that_can_never_give_a_twist_are_refused(bad):
    with pytest.raises(ConfigurationError, match=next(iter(bad))):
        HapticParams(**bad)


def test_a_huge_force_request_renders_the_peak_not_zero():
    """A finite request whose square overflows is saturated along its direction."""
    force, mean_sq = render_force(
        [1e308, -1e308, 0.0], np.eye(3), 0.0, alpha=0.01, max_force=3.3, continuous_force=0.88
    )
    assert np.linalg.norm(force) == pytest.approx(3.3)
    np.testing.assert_allclose(force / 3.3, [math.sqrt(0.5), -math.sqrt(0.5), 0.0])
    assert math.isfinite(mean_sq)


BOX = OrientedBox.from_xyz_rpy("table", [0.0, 0.0, -0.5], [0.0, 0.0, 0.0], [1.0, 1.0, 0.5])


@pytest.mark.parametrize(
    "field, value", [("stiffness_N_per_m", 1e300), ("max_force_N", 1e300), ("constant_force_N", 1e30)]
)
def test_contact_parameters_past_their_range_are_refused(field, value):
    """Past 1e9 N/m or 1e4 N a product could overflow into a zero force: refused up front, by name."""
    with pytest.raises(ConfigurationError, match=field):
        feedback_force([0.0, 0.0, 0.0], 0.05, [BOX], model="spring", **{field: value})
    with pytest.raises(ConfigurationError, match=field):
        CompiledFeedback(0.05, [BOX], model="spring", **{field: value})


def test_the_stiffest_spring_deep_in_contact_gives_the_peak_force():
    """At the largest accepted stiffness and the deepest penetration the force is the saturation, not 0."""
    for feedback in (
        feedback_force([0.0, 0.0, -0.9], 0.05, [BOX], model="spring", stiffness_N_per_m=1e9),
        CompiledFeedback(0.05, [BOX], model="spring", stiffness_N_per_m=1e9)([0.0, 0.0, -0.9]),
    ):
        assert feedback.in_contact
        assert np.linalg.norm(feedback.force_W) == pytest.approx(3.3)
