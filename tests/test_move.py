"""Tests of drake_baxter.jobs.move: the section 4.2 loop, pose parsing, start IK, metrics and the CLI glue."""

import argparse
import dataclasses
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drake_baxter.errors import CommandError, ConfigurationError
from drake_baxter.jobs.move import (
    add_arguments,
    format_pose,
    linear_waypoints,
    move_to_json,
    parse_fixed_joints,
    parse_pose,
    plan_linear_move,
    run,
    solve_start_ik,
)
from drake_baxter.jobs.reproduce import EQ_4_1, EQ_4_2, thesis_case
from drake_baxter.numerics.kinematics import BaxterArm
from drake_baxter.numerics.methods import MOVE_METHODS, RECOMMENDED_MOVE_METHOD, REGISTRY
from drake_baxter.numerics.planner import pose_error, rotation_exp
from drake_baxter.numerics.redundancy import resolve_rates
from drake_baxter.robot.model import READY_POSE

ARM = BaxterArm("right")
#: Eq. 5.8 as printed: its rotation has determinant -1.
EQ_5_8_PRINTED = "1,0,0,60,0,1,0,-40,0,0,-1,10"
STATUSES = {"reached", "unreachable", "singular", "not_converged", "qp_failed"}


def _short_goal(q=READY_POSE["right"]):
    X = ARM.fk(q)
    goal = X.copy()
    goal[:3, 3] += [0.03, 0.02, -0.02]
    goal[:3, :3] = rotation_exp(np.array([0.05, -0.05, 0.1])) @ X[:3, :3]
    return goal


@pytest.mark.parametrize("method", MOVE_METHODS)
def test_every_method_short_path(method):
    """Each method runs a short path to completion with finite output, a status and every metric."""
    result = plan_linear_move(ARM, READY_POSE["right"], _short_goal(), method=method, speed=0.1, dt=0.02, settle_s=0.2)
    data = move_to_json(result, arm=ARM)
    for key in (
        "start_q",
        "final_q",
        "final_pose",
        "position_error_m",
        "orientation_error_rad",
        "limit_violation_s",
        "max_limit_excursion_rad",
        "max_joint_speed_ratio",
        "locked_joint_s",
        "steps",
        "wall_s",
        "status",
        "series",
    ):
        assert key in data
    assert data["status"] in STATUSES
    assert np.all(np.isfinite(result.q)) and np.all(np.isfinite(result.qdot))
    assert result.status == "reached", result
    assert result.limit_violation_s == 0.0


def test_waypoints_are_linear_and_timed():
    """Waypoints lie on the segment at even spacing, end on the goal, and last distance / speed."""
    X0, X1 = ARM.fk(READY_POSE["right"]), _short_goal()
    waypoints, duration = linear_waypoints(X0, X1, speed=0.05, dt=0.01, angular_speed=10.0)
    distance = np.linalg.norm(X1[:3, 3] - X0[:3, 3])
    assert duration == pytest.approx(distance / 0.05)
    assert len(waypoints) == math.ceil(duration / 0.01 - 1e-9)
    steps = np.diff(np.vstack([X0[:3, 3], waypoints[:, :3, 3]]), axis=0)
    np.testing.assert_allclose(np.linalg.norm(steps, axis=1), distance / len(waypoints), rtol=1e-9)
    np.testing.assert_allclose(waypoints[-1], X1)


def test_orientation_only_move_duration():
    """A pure rotation lasts angle / angular_speed."""
    X0 = ARM.fk(READY_POSE["right"])
    X1 = X0.copy()
    X1[:3, :3] = rotation_exp(np.array([0.0, 0.0, 0.4])) @ X0[:3, :3]
    _, duration = linear_waypoints(X0, X1, speed=0.05, dt=0.01, angular_speed=0.2)
    assert duration == pytest.approx(2.0)


def test_parse_thesis_poses_and_round_trip():
    """Eqs. 4.1 and 4.2 (4-digit rotations) parse; format_pose gives back the printed numbers."""
    X = parse_pose(EQ_4_1, arm=ARM, frame="arm0", units="cm")
    np.testing.assert_allclose(X[:3, :3].T @ X[:3, :3], np.eye(3), atol=1e-12)
    back = np.array(format_pose(X, arm=ARM, frame="arm0", units="cm"))
    np.testing.assert_allclose(back, np.array(EQ_4_1.split(","), float).reshape(3, 4), atol=1e-4)
    parse_pose(EQ_4_2, arm=ARM, frame="base", units="m")


def test_eq_5_8_determinant_rejected():
    """The printed eq. 5.8 (determinant -1) is rejected with a message naming the determinant."""
    with pytest.raises(CommandError, match="determinant -1"):
        parse_pose(EQ_5_8_PRINTED, arm=ARM, frame="arm0", units="cm", what="--start-pose")
    parse_pose(EQ_5_8_PRINTED.replace("1,0,0,60", "-1,0,0,60", 1), arm=ARM, frame="arm0", units="cm")


@pytest.mark.parametrize(
    "text, match",
    [
        ("1,0,0,0,0,1,0,0,0,0,1", "12 comma-separated"),
        ("1,0,0,0,0,1,0,0,0,0,1,x", "12 comma-separated"),
        ("1,0,0,0,0,1,0,0,0,0,1,nan", "finite"),
        ("1.01,0,0,0,0,1,0,0,0,0,1,0", "not orthonormal"),
    ],
)
def test_bad_poses_rejected(text, match):
    """Malformed or non-orthonormal poses raise CommandError with a clear message."""
    with pytest.raises(CommandError, match=match):
        parse_pose(text, arm=ARM)


def test_bad_frame_and_units():
    """Unknown frame or units are configuration errors."""
    with pytest.raises(ConfigurationError, match="frame"):
        parse_pose(EQ_4_2, arm=ARM, frame="world")
    with pytest.raises(ConfigurationError, match="units"):
        parse_pose(EQ_4_2, arm=ARM, units="mm")


# Derandomized: the IK is a multi-start local method (96 seeded starts by default), so a run
# must not depend on which poses hypothesis happens to draw; 16 and 48 starts each missed one pose here.
@settings(max_examples=10, deadline=None, derandomize=True)
@given(st.lists(st.floats(0.1, 0.9), min_size=7, max_size=7), st.floats(0.1, 0.9))
def test_ik_honours_fixed_joint(fractions, fixed_fraction):
    """IK for a reachable pose keeps the fixed joint exactly and ends inside the limits on the pose."""
    limits = ARM.limits
    q = limits.lower + np.array(fractions) * (limits.upper - limits.lower)
    q[4] = limits.lower[4] + fixed_fraction * (limits.upper[4] - limits.lower[4])
    ik = solve_start_ik(ARM, ARM.fk(q), fixed={4: q[4]})
    assert ik.q[4] == q[4]
    assert np.all(ik.q >= limits.lower) and np.all(ik.q <= limits.upper)
    assert ik.position_residual_m < 1e-9 and ik.orientation_residual_rad < 1e-9


def test_fixed_value_snapping():
    """-175.3 deg (0.03 deg past w0's limit) is set on the limit with a note; 1 deg past is an error."""
    fixed = parse_fixed_joints(["w0=-175.3"], deg=True)
    assert fixed == {4: math.radians(-175.3)}
    X = parse_pose(EQ_4_1, arm=ARM, frame="arm0", units="cm")
    ik = solve_start_ik(ARM, X, fixed=fixed, seeds=8)
    assert ik.q[4] == ARM.limits.lower[4] and ik.notes
    with pytest.raises(CommandError, match="outside its limits"):
        solve_start_ik(ARM, X, fixed={4: math.radians(-176.3)}, seeds=2)
    with pytest.raises(CommandError, match="NAME=VALUE"):
        parse_fixed_joints(["elbow=3"])


def test_goal_out_of_reach_ends_cleanly():
    """A goal 1.5 m away ends with a non-reached status, finite numbers and strict JSON."""
    goal = ARM.fk(READY_POSE["right"])
    goal[:3, 3] += [1.0, -1.0, 0.5]
    result = plan_linear_move(ARM, READY_POSE["right"], goal, speed=0.5, dt=0.02, settle_s=0.2)
    assert result.status in {"singular", "unreachable", "not_converged"}
    assert np.all(np.isfinite(result.q)) and result.max_joint_speed_ratio <= 1.0 + 1e-12
    json.dumps(move_to_json(result, arm=ARM), allow_nan=False)


@pytest.fixture(scope="module")
def case():
    """The 4.4.1 case (start angles by IK)."""
    return thesis_case()


def test_thesis_case_start(case):
    """The 4.4.1 start sits on the eq. 4.1 pose with w0 on its URDF limit and the path lasts 21.1 s."""
    assert case.q_start[4] == ARM.limits.lower[4]
    assert case.ik_residual_m < 1e-12
    assert np.linalg.norm(case.X_goal[:3, 3] - case.X_start[:3, 3]) / case.speed == pytest.approx(21.1)


def test_re_solve_at_the_thesis_start_freezes_w0_and_keeps_the_twist(case):
    """At the 4.4.1 start (w0 on its limit) the new conditions' weighted solve drives w0 outwards although its
    forecast points inwards (docs/thesis_ch4.md, finding 3), and forecast_new_safety lets it step past; the
    re-solve freezes w0 and the other joints take its share: the end effector still moves along the twist."""
    waypoints, _ = linear_waypoints(ARM.fk(case.q_start), case.X_goal, speed=case.speed, dt=0.01)
    X, J = ARM.fk_and_jacobian(case.q_start)
    twist = pose_error(X, waypoints[0]) / 0.01
    q, limits = case.q_start, ARM.limits
    clamped = resolve_rates(J, twist, q, q, 0.01, limits, "forecast_new_safety")
    assert clamped.conditions[4] == 2 and q[4] + clamped.qdot[4] * 0.01 < limits.lower[4]
    resolved = resolve_rates(J, twist, q, q, 0.01, limits, RECOMMENDED_MOVE_METHOD)
    assert resolved.qdot[4] == 0.0 and np.isinf(resolved.weights[4])
    np.testing.assert_allclose(J @ resolved.qdot, twist, atol=1e-12)


def test_recommended_on_thesis_case_urdf_limits(case):
    """With the URDF limits the recommended method never passes a limit and stays within speed limits.

    It cannot reach eq. 4.2 (w1's -90 deg limit, see docs/thesis_ch4.md) and says so.
    """
    r = plan_linear_move(ARM, case.q_start, case.X_goal, method=RECOMMENDED_MOVE_METHOD, speed=case.speed, dt=0.01)
    assert r.limit_violation_s == 0.0 and r.max_limit_excursion_rad == 0.0
    assert r.max_joint_speed_ratio <= 1.0
    assert r.status == "unreachable"
    assert abs(r.final_q[5] - ARM.limits.lower[5]) < 1e-3  # held (within a step) on w1's limit


def test_recommended_beats_targets_when_reachable(case):
    """With w1's lower limit widened, the recommended method meets the issue's targets on the 4.4.1 case."""
    lower = ARM.limits.lower.copy()
    lower[5] = -math.pi
    limits = dataclasses.replace(ARM.limits, lower=lower)
    r = plan_linear_move(
        ARM, case.q_start, case.X_goal, method=RECOMMENDED_MOVE_METHOD, speed=case.speed, dt=0.01, limits=limits
    )
    assert r.position_error_m <= 1e-6 and r.orientation_error_rad <= 1e-5
    assert r.limit_violation_s == 0.0 and r.locked_joint_s == 0.0 and r.max_joint_speed_ratio <= 1.0
    wln = plan_linear_move(ARM, case.q_start, case.X_goal, method="wln", speed=case.speed, dt=0.01, limits=limits)
    assert wln.locked_joint_s_per_joint[4] == pytest.approx(wln.t[-1], abs=0.02)  # the thesis's test-2 lock


def test_cli_move(tmp_path, capsys):
    """The move CLI glue parses the issue's flags, solves the start IK and writes strict JSON."""
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    X = ARM.fk(READY_POSE["right"])
    start = ",".join(f"{v:.6f}" for v in ARM.X_arm0_from_base(X)[:3, :].ravel() * np.tile([1, 1, 1, 100], 3))
    goal = ARM.X_arm0_from_base(_short_goal())
    goal_text = ",".join(f"{v:.6f}" for v in goal[:3, :].ravel() * np.tile([1, 1, 1, 100], 3))
    out = tmp_path / "move.json"
    args = parser.parse_args(
        [
            "--arm",
            "right",
            f"--start-pose={start}",
            "--fix-joint",
            "w0=0",
            "--deg",
            f"--goal-pose={goal_text}",
            "--frame",
            "arm0",
            "--units",
            "cm",
            "--speed",
            "0.1",
            "--dt",
            "0.02",
            "--json",
            str(out),
        ]
    )
    assert run(args) == 0
    data = json.loads(out.read_text())
    assert data["status"] == "reached" and data["start_ik"]["q"][4] == 0.0
    np.testing.assert_allclose(np.array(data["final_pose"])[:, 3], goal[:3, 3] * 100, atol=1e-4)


def test_cli_help_lists_the_registry():
    """`move --help` describes every move method of the registry, by its section and summary."""
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    text = "".join(parser.format_help().split())  # no whitespace: argparse wraps lines, also at hyphens
    for method in (m for m in REGISTRY if m.move):
        assert "".join(f"{method.name} ({method.section}): {method.summary}".split()) in text


def test_cli_refuses_a_start_outside_the_joint_limits(capsys):
    """`move --start-q` with a joint past its limit fails with a message naming the joint."""
    from drake_baxter.cli import main

    code = main(
        ["move", "--arm", "right", "--start-q", "0,0,0,3.0,0,0,0", "--goal-pose=1,0,0,0.6,0,1,0,-0.8,0,0,1,0.2"]
    )
    assert code == 2
    assert "e1" in capsys.readouterr().err
