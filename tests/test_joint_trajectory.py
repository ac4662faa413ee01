"""The joint trajectory goal checks, tolerances and spline of the Baxter SDK's trajectory action server (no ROS)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drake_baxter.numerics.joint_trajectory import (
    GOAL_TIME_S,
    PATH_TOLERANCE_RAD,
    TrajectoryGoalError,
    check_goal,
    tolerances,
)
from drake_baxter.robot import baxter_spec as spec

NAMES = spec.arm_joint_names("right")
LIMITS = spec.arm_limits()
Q0 = np.array([0.0, -0.55, 0.0, 0.75, 0.0, 1.26, 0.0])


def goal(points, names=NAMES, current=Q0):
    return check_goal(names, points, NAMES, LIMITS.lower, LIMITS.upper, current)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(0.05, 2.0), st.lists(st.floats(-0.5, 0.5), min_size=7, max_size=7)), min_size=1, max_size=6
    )
)
def test_the_spline_passes_through_every_point_at_its_time(steps):
    """Positions sampled at each point's time_from_start are that point's; the arm's angles at t = 0 when the first
    is later."""
    times = np.cumsum([dt for dt, _ in steps])
    points = [(list(Q0 + np.array(dq)), [], t) for (_, dq), t in zip(steps, times)]
    plan = goal(points)
    np.testing.assert_allclose(plan.sample(0.0)[0], Q0, atol=1e-12)
    for positions, _, t in points:
        np.testing.assert_allclose(plan.sample(t)[0], positions, atol=1e-9)
    np.testing.assert_allclose(plan.sample(times[-1] + 5.0)[0], points[-1][0], atol=1e-9)  # held at the end
    assert np.all(plan.sample(times[-1] + 5.0)[1] == 0.0)


def test_with_velocities_the_spline_meets_them_and_stops_at_the_end():
    """Given velocities, the Hermite spline's derivative equals them at the points, and the last one is forced to 0."""
    v = [0.1, -0.2, 0.0, 0.3, 0.0, 0.0, 0.05]
    plan = goal([(list(Q0), v, 0.0), (list(Q0 + 0.2), v, 1.0), (list(Q0 + 0.3), v, 2.0)])
    np.testing.assert_allclose(plan.sample(1.0)[1], v, atol=1e-12)
    np.testing.assert_allclose(plan._spline()(2.0, 1), np.zeros(7), atol=1e-12)
    # Finite differences of the positions agree with the spline's velocity.
    h = 1e-6
    numeric = (plan.sample(0.7 + h)[0] - plan.sample(0.7 - h)[0]) / (2 * h)
    np.testing.assert_allclose(plan.sample(0.7)[1], numeric, atol=1e-6)


def test_a_subset_of_joints_in_any_order_is_taken_by_name():
    """A goal naming w0 and s0 drives those two, indices in Baxter's order."""
    plan = goal([([0.2, 0.1], [], 1.0)], names=["right_w0", "right_s0"])
    assert plan.indices == (4, 0)
    np.testing.assert_allclose(plan.sample(0.0)[0], [Q0[4], Q0[0]])


@pytest.mark.parametrize(
    "names, points, code, words",
    [
        (["left_s0"], [([0.0], [], 1.0)], -2, "distinct joints"),
        (["right_s0", "right_s0"], [([0.0, 0.0], [], 1.0)], -2, "distinct joints"),
        ([], [], -2, "distinct joints"),
        (["right_s0"], [], -1, "1 to 400000 points, got 0"),
        (["right_s0"], [([0.0], [], 0.0), ([0.1], [], 3601.0)], -1, "more than 3600 s"),
        (["right_s0"], [([0.0, 0.1], [], 1.0)], -1, "2 positions"),
        (["right_s0"], [([math.nan], [], 1.0)], -1, "not finite"),
        (["right_s0"], [([0.0], [], math.inf)], -1, "not finite"),
        (["right_s0"], [([2.0], [], 1.0)], -1, "right_s0 = 2.0000 rad is past the joint limits"),
        (["right_s0"], [([0.0], [], 1.0), ([0.1], [], 0.5)], -1, "must not decrease"),
        (["right_s0"], [([0.0], [], -1.0)], -1, "must not decrease"),
    ],
)
def test_bad_goals_are_refused_with_the_sdks_error_code(names, points, code, words):
    """Unknown, repeated or missing joints are INVALID_JOINTS; empty, ragged, non-finite, out-of-limit or unordered
    points INVALID_GOAL."""
    with pytest.raises(TrajectoryGoalError, match=words) as error:
        goal(points, names=names)
    assert error.value.code == code


def test_a_point_at_the_time_of_the_one_before_replaces_it():
    """Two points at one time (file playback's start when the arm is already there): the later stands."""
    plan = goal([([0.0], [], 0.0), ([0.1], [], 0.0), ([0.3], [], 1.0)], names=["right_s0"])
    np.testing.assert_allclose(plan.times, [0.0, 1.0])
    np.testing.assert_allclose(plan.sample(0.0)[0], [0.1])


def test_tolerances_take_the_goals_values_and_the_sdks_defaults_for_the_rest():
    """Unnamed or 0 tolerances are the SDK server's defaults; -1 stays (unchecked); goal_time 0 is 0.1 s."""
    limits = tolerances(["right_s0", "right_s1"], [("right_s1", 0.05), ("right_s0", 0.0)], [("right_s0", -1.0)], 0.0)
    np.testing.assert_array_equal(limits.path, [PATH_TOLERANCE_RAD, 0.05])
    np.testing.assert_array_equal(limits.goal, [-1.0, -1.0])
    assert limits.goal_time_s == GOAL_TIME_S and tolerances(["right_s0"], [], [], 0.5).goal_time_s == 0.5
    with pytest.raises(TrajectoryGoalError, match="'right_w2', not a joint of the goal") as error:
        tolerances(["right_s0"], [("right_w2", 0.1)], [], 0.0)
    assert error.value.code == -2
    for bad in (math.nan, -1.0, 121.0):
        with pytest.raises(TrajectoryGoalError, match="goal_time_tolerance"):
            tolerances(["right_s0"], [], [], bad)
