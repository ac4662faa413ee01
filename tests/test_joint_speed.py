"""Joint speeds as Baxter allows them: the speed governor and barrier in the robot station."""

import sys
from pathlib import Path

import numpy as np
import pytest

from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import READY_POSE
from drake_baxter.systems.joint_speed_governor import (
    coupled_barrier_torque,
    govern_reference,
    speed_barrier_torque,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from safety_harness import run_station, station_scenario

LIMITS = spec.arm_limits()
#: How far past its limit a joint's measured speed may go [fraction of the limit]: the PD tracking
#: a reference ramp (ours).
TOLERANCE = 0.01


def _max_ratio(logs, side="right"):
    return np.abs(logs[f"{side}.state"][1][7:]).max(axis=1) / LIMITS.velocity


def test_govern_reference_never_exceeds_speed_or_acceleration_and_stops_on_target():
    """The reference's rate stays within +-v_max, changes by at most a_max h per step, and lands on the target."""
    rng = np.random.default_rng(0)
    v_max, a_max, h = LIMITS.velocity, LIMITS.velocity * 6.25, 0.002
    r, r_dot = READY_POSE["right"].copy(), np.zeros(7)
    target = r.copy()
    for k in range(5000):
        if k % 400 == 0:
            target = rng.uniform(LIMITS.lower, LIMITS.upper)
        r_next, rate = govern_reference(r, r_dot, target, v_max, a_max, h)
        assert np.all(np.abs(rate) <= v_max + 1e-12)
        assert np.all(np.abs(rate - r_dot) <= a_max * h + 1e-12)
        np.testing.assert_allclose(r_next, r + rate * h)
        r, r_dot = r_next, rate
    for _ in range(4000):
        r, r_dot = govern_reference(r, r_dot, target, v_max, a_max, h)
    np.testing.assert_allclose(r, target, atol=1e-9)


def test_speed_barrier_brakes_only_past_its_onset():
    """No torque below onset x limit; past it, a torque opposing the motion in proportion to the excess."""
    v_max, gain = np.full(7, 2.0), np.full(7, 3.0)
    v = np.array([0.0, 1.7, -1.7, 1.9, -1.9, 2.5, -2.5])
    torque = speed_barrier_torque(v, v_max, 0.9, gain)
    np.testing.assert_allclose(torque, [0, 0, 0, -0.3, 0.3, -2.1, 2.1])


def test_coupled_barrier_removes_its_fraction_of_the_excess_in_one_step_whatever_the_mass_matrix():
    """For random SPD mass matrices (condition up to 1e4), one explicit step v + h M^-1 tau of the coupled
    brake leaves (1 - fraction) of each joint's excess, and a joint under its onset keeps its speed."""
    rng = np.random.default_rng(3)
    v_max, h, fraction, onset = LIMITS.velocity, 0.002, 0.5, 0.9
    for _ in range(200):
        A = rng.normal(size=(7, 7))
        U, _ = np.linalg.qr(A)
        M = U @ np.diag(10 ** rng.uniform(-3, 1, 7)) @ U.T
        v = rng.uniform(-1.5, 1.5, 7) * v_max
        excess = v - np.clip(v, -onset * v_max, onset * v_max)
        v_next = v + h * np.linalg.solve(M, coupled_barrier_torque(v, v_max, onset, M, fraction, h))
        np.testing.assert_allclose(v_next - (v - fraction * excess), 0.0, atol=1e-9)


@pytest.mark.parametrize("joint", range(7))
def test_a_step_command_keeps_the_measured_speed_within_the_limit(joint):
    """A step command of one joint (up to 2 rad, inside its range) moves every joint no faster than its
    limit (TOLERANCE), and the joint gets there."""
    T = 3.0
    q0 = READY_POSE["right"].copy()
    q1 = q0.copy()
    q1[joint] = np.clip(q0[joint] + 2.0, LIMITS.lower[joint], LIMITS.upper[joint] - 0.05)
    if q1[joint] - q0[joint] < 0.5:
        q1[joint] = np.clip(q0[joint] - 2.0, LIMITS.lower[joint] + 0.05, LIMITS.upper[joint])
    commands = {
        "right": (np.array([0.0, 0.5, T]), np.stack([q0, q1, q1], axis=1), "zero"),
        "left": (np.array([0.0, T]), np.stack([READY_POSE["left"]] * 2, axis=1)),
    }
    _, _, logs = run_station(station_scenario(T, collision_avoidance=False), commands)
    assert np.all(_max_ratio(logs) <= 1.0 + TOLERANCE), _max_ratio(logs)
    assert abs(logs["right.state"][1][joint, -1] - q1[joint]) < 0.01  # it got there


def test_random_command_sequences_keep_the_measured_speed_within_every_limit():
    """Random full-range joint targets of both arms (a new one at random times) never move a joint past its limit."""
    T = 6.0
    rng = np.random.default_rng(2)
    commands = {}
    for side in spec.SIDES:
        times = np.sort(np.concatenate([[0.0], rng.uniform(0, T, 12), [T]]))
        commands[side] = (times, np.stack([rng.uniform(LIMITS.lower, LIMITS.upper) for _ in times], axis=1), "zero")
    _, _, logs = run_station(station_scenario(T, collision_avoidance=False), commands)
    for side in spec.SIDES:
        assert np.all(_max_ratio(logs, side) <= 1.0 + TOLERANCE)
