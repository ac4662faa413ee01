"""The platform waypoint test of thesis 5.3 (eqs. 5.8 to 5.11): eq. 5.8's printed rotation is a reflection,
the corrected start moves to eq. 5.9 with ``move``, and the simulated robot follows the commands within 0.6 deg."""

import numpy as np
import pytest

from drake_baxter.errors import CommandError
from drake_baxter.jobs.move import parse_pose, plan_linear_move, solve_start_ik
from drake_baxter.jobs.move_on_robot import play_on_robot
from drake_baxter.numerics.kinematics import BaxterArm

#: Eq. 5.8 as printed (frame {0}, cm): its rotation's last row is (1, 0, 0).
EQ_5_8_PRINTED = [[0.0, 0.0001, 1.0, 32.8072], [0.0, 1.0, 0.0001, -64.9976], [1.0, 0.0, 0.0, 9.9978]]
#: Eq. 5.8 corrected: that row is (-1, 0, 0) (NOTES.md; the only sign change giving a rotation).
EQ_5_8 = [[0.0, 0.0001, 1.0, 32.8072], [0.0, 1.0, 0.0001, -64.9976], [-1.0, 0.0, 0.0, 9.9978]]
#: Eq. 5.9, the goal (= eq. 5.10, the thesis's simulation result).
EQ_5_9 = [[0.2549, -0.1622, 0.9533, 50.0], [-0.0449, 0.9828, 0.1792, -50.0], [-0.9659, -0.0885, 0.2432, -10.0]]
#: Eq. 5.11, where the thesis's Baxter ended [cm].
EQ_5_11_P_CM = np.array([49.9588, -49.8693, -10.4051])
#: "The differences are within 0.6 degrees" (5.3, figure 5.10).
THESIS_BOUND_DEG = 0.6


def _text(rows) -> str:
    return ",".join(str(v) for row in rows for v in row)


def test_eq_5_8_as_printed_is_a_reflection_and_the_corrected_one_a_rotation():
    """det of eq. 5.8's printed rotation is -1 (move refuses it, saying so); with the row (-1, 0, 0) it is +1."""
    assert np.linalg.det(np.array(EQ_5_8_PRINTED)[:, :3]) == pytest.approx(-1.0, abs=1e-6)
    assert np.linalg.det(np.array(EQ_5_8)[:, :3]) == pytest.approx(1.0, abs=1e-6)
    arm = BaxterArm("right")
    with pytest.raises(CommandError, match="determinant"):
        parse_pose(_text(EQ_5_8_PRINTED), arm=arm, frame="arm0", units="cm")
    parse_pose(_text(EQ_5_8), arm=arm, frame="arm0", units="cm")


@pytest.fixture(scope="module")
def platform_run():
    arm = BaxterArm("right")
    X_start = parse_pose(_text(EQ_5_8), arm=arm, frame="arm0", units="cm")
    X_goal = parse_pose(_text(EQ_5_9), arm=arm, frame="arm0", units="cm")
    ik = solve_start_ik(arm, X_start)
    move = plan_linear_move(arm, ik.q, X_goal, method="forecast_new_safety")
    return arm, X_goal, move, play_on_robot("right", move.q, move.dt, settle_s=0.5)


def test_the_commanded_move_ends_on_eq_5_10(platform_run):
    """The planned (commanded) move reaches the goal: eq. 5.10's pose to its 4 printed digits."""
    arm, X_goal, move, _ = platform_run
    assert move.status == "reached"
    X_arm0 = arm.X_arm0_from_base(move.X_final)
    np.testing.assert_allclose(X_arm0[:3, :3], np.array(EQ_5_9)[:, :3], atol=5e-5)
    np.testing.assert_allclose(100 * X_arm0[:3, 3], np.array(EQ_5_9)[:, 3], atol=5e-5)


def test_the_robot_follows_the_commands_within_the_thesiss_bound(platform_run):
    """Commanded minus measured joint angles stay within the thesis's 0.6 deg at every command instant, and the
    settled arm is no farther from the goal than the thesis's Baxter (eq. 5.11)."""
    arm, X_goal, _, playback = platform_run
    assert 0.0 < playback.max_difference_deg().max() <= THESIS_BOUND_DEG
    thesis_error_m = np.linalg.norm(EQ_5_11_P_CM - np.array(EQ_5_9)[:, 3]) / 100
    assert np.linalg.norm(arm.fk(playback.final_q)[:3, 3] - X_goal[:3, 3]) < thesis_error_m
