"""The live teleoperation path without a browser: the dual-arm modes' invariants, a per-tick (live)
stylus recorded and replayed through ``simulate`` bit for bit, and the ``teleop`` command's errors."""

import socket
import subprocess
import sys

import numpy as np
import pytest
from pydrake.math import RollPitchYaw
from pydrake.systems.analysis import Simulator

from drake_baxter.devices import arm_modes
from drake_baxter.devices.live_input import DeviceReading, LiveStylus
from drake_baxter.devices.recording import RecordingWriter, StylusRecorder
from drake_baxter.devices.stylus import ScriptedStylus
from drake_baxter.jobs.teleop import live_scenario, replay_scenario_text
from drake_baxter.numerics.kinematics import BaxterArm, pose_from_vector
from drake_baxter.runs.scenario_run import run_scenario
from drake_baxter.scenario import load_scenario
from drake_baxter.stations.teleop import build_teleop_diagram

DURATION_S = 2.5
#: Right-arm stylus: clutch at 0.1 s, then a move with a turn about all three axes.
SCRIPT = ScriptedStylus(
    keyframes=[
        (0.0, [0, 0, 0], [0, 0, 0]),
        (0.2, [0, 0, 0], [0, 0, 0]),
        (1.2, [0.01, -0.01, -0.008], [0.1, 0.15, -0.1]),
        (2.5, [-0.005, 0.01, 0.004], [-0.1, 0.05, 0.2]),
    ],
    button_events=[(0.1, 1, True)],
)


def _scenario(mode):
    return live_scenario(load_scenario(), ["right", "left"], mode, DURATION_S)


def _R_BD(scenario):
    return RollPitchYaw(scenario.omni.rpy_BD).ToRotationMatrix().matrix()


def _run(scenario, styluses):
    """Simulates the live diagram as fast as possible; returns side -> (t, signals) of its loggers."""
    handles = build_teleop_diagram(scenario, styluses=styluses)
    simulator = Simulator(handles.diagram)
    handles.set_initial_state(simulator.get_mutable_context())
    simulator.AdvanceTo(scenario.duration_s)
    return {side: logger.signals(simulator.get_context()) for side, logger in handles.loggers.items()}


class _Plain:
    """A stylus without sample_many: the HapticSource samples it tick by tick, as a live device."""

    def __init__(self, stylus):
        self._stylus = stylus

    def sample(self, t):
        return self._stylus.sample(t)


def test_mirror_targets_are_mirror_images():
    scenario = _scenario("mirror")
    np.testing.assert_array_equal(scenario.arms[1].q0, arm_modes.mirrored_joint_angles(scenario.arms[0].q0))
    logs = _run(scenario, arm_modes.styluses_for_mode("mirror", ["right", "left"], [_Plain(SCRIPT)], _R_BD(scenario)))
    right, left = logs["right"][1]["target_pose"], logs["left"][1]["target_pose"]
    M = arm_modes.M_B
    worst = 0.0
    for r, l in zip(right, left):
        X_r, X_l = pose_from_vector(r), pose_from_vector(l)
        worst = max(worst, np.abs(M @ X_r[:3, 3] - X_l[:3, 3]).max(), np.abs(M @ X_r[:3, :3] @ M - X_l[:3, :3]).max())
    assert np.ptp(right[:, 0]) > 0.005  # the right target did move
    assert worst < 1e-9


def test_mirrored_joint_angles_mirror_the_tool_pose():
    right, left = BaxterArm("right"), BaxterArm("left")
    rng = np.random.default_rng(3)
    for _ in range(20):
        q = rng.uniform(-1.0, 1.0, 7)
        X_r, X_l = right.fk(q), left.fk(arm_modes.mirrored_joint_angles(q))
        M = arm_modes.M_B
        np.testing.assert_allclose(M @ X_r[:3, 3], X_l[:3, 3], atol=1e-12)
        np.testing.assert_allclose(M @ X_r[:3, :3] @ M, X_l[:3, :3], atol=1e-12)


#: A gentler script for two hands on one object 1.7 m wide (the arms' ready poses, near full
#: stretch): lowered and turned a little. Pushed outwards, one arm reaches its singular stretch,
#: falls behind by the planner's anti-windup lead (5 cm) and the coupling is cut (the docs say so).
CARRY = ScriptedStylus(
    keyframes=[
        (0.0, [0, 0, 0], [0, 0, 0]),
        (0.2, [0, 0, 0], [0, 0, 0]),
        (1.2, [0.0, -0.01, 0.004], [0.02, 0.03, -0.02]),
        (2.5, [0.0, -0.006, 0.006], [-0.02, -0.02, 0.02]),
    ],
    button_events=[(0.1, 1, True)],
)


def test_coupled_keeps_the_relative_pose():
    scenario = _scenario("coupled")
    logs = _run(scenario, arm_modes.styluses_for_mode("coupled", ["right", "left"], [_Plain(CARRY)], _R_BD(scenario)))
    right, left = logs["right"][1]["target_pose"], logs["left"][1]["target_pose"]

    def relative(k):
        return np.linalg.inv(pose_from_vector(right[k])) @ pose_from_vector(left[k])

    start = relative(0)
    assert max(np.abs(relative(k) - start).max() for k in range(len(right))) < 1e-9
    # Both moved, and turned: a shared translation alone would not test the rigid rotation.
    assert np.ptp(right[:, 0]) > 0.005 and np.ptp(right[:, 3]) > 1e-3


class _SwitchDevice:
    """Holds the clutch and pushes the tip steadily forward; presses the switch key at 1.2 s."""

    name = "switch test device"

    def read(self, t):
        p = np.array([0.0, 0.0, -0.012 * t])
        return DeviceReading(p, np.eye(3), t >= 0.1, False, int(t >= 1.2))


def test_switch_holds_the_idle_arm_and_nothing_jumps():
    scenario = _scenario("switch")
    device = LiveStylus(_SwitchDevice(), timeout_s=scenario.planner.command_timeout_s)
    logs = _run(scenario, arm_modes.styluses_for_mode("switch", ["right", "left"], [device], _R_BD(scenario)))
    t = logs["right"][0]
    q = {side: logs[side][1]["q_command"] for side in ("right", "left")}
    steps = {side: np.abs(np.diff(q[side], axis=0)).max(axis=1) for side in q}
    before, after = t < 1.2, t > 1.5
    assert np.ptp(q["right"][before], axis=0).max() > 0.01 and np.ptp(q["left"][before], axis=0).max() < 1e-9
    assert np.ptp(q["left"][after], axis=0).max() > 0.01 and np.ptp(q["right"][after], axis=0).max() < 1e-3
    # The newly driven arm starts from rest: its largest step per log sample around the switch is no
    # larger than the steady steps while it moves (no jump), and the idle arm's stop is no larger either.
    around = (t > 1.15) & (t < 1.3)
    assert steps["left"][around[1:]].max() <= 1.05 * steps["left"][after[1:]].max()
    assert steps["right"][around[1:]].max() <= 1.05 * steps["right"][before[1:]].max()


def test_a_live_stylus_replays_through_simulate_bit_for_bit(tmp_path):
    scenario = _scenario("independent")
    scripted = {arm.side: ScriptedStylus.from_config(arm.stylus) for arm in scenario.arms}
    writer = RecordingWriter(
        tmp_path / "session.rec",
        rate_hz=scenario.omni.rate_hz,
        sides=["right", "left"],
        backend="test",
        mode="independent",
        scenario=scenario.name,
    )
    live = {side: StylusRecorder(_Plain(stylus), side, writer) for side, stylus in scripted.items()}
    logs = _run(scenario, live)
    writer.close(scenario.duration_s)
    (tmp_path / "replay.yaml").write_text(replay_scenario_text(scenario, tmp_path / "session.rec", tmp_path))
    replay = load_scenario(tmp_path / "replay.yaml")
    assert all(arm.stylus.recording for arm in replay.arms)
    replayed, _ = run_scenario(replay, progress=False)
    for side in ("right", "left"):
        t, signals = logs[side]
        np.testing.assert_array_equal(replayed[side].t, t)
        for name in ("state", "desired_state", "q_command", "target_pose", "timed_out", "safety_rejected"):
            np.testing.assert_array_equal(replayed[side].signals[name], signals[name], err_msg=f"{side} {name}")


def replay_session(out, replay_out):
    """simulate of the session's replay.yaml into replay_out; returns its log."""
    replay = subprocess.run(
        [sys.executable, "-m", "drake_baxter.cli", "simulate", "--scenario", str(out / "replay.yaml")]
        + ["--out", str(replay_out)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert replay.returncode == 0, replay.stderr
    return np.load(replay_out / "log.npz")


def _teleop(*argv, timeout=60):
    return subprocess.run(
        [sys.executable, "-m", "drake_baxter.cli", "teleop", *argv], capture_output=True, text=True, timeout=timeout
    )


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["--input", "joystick"],
            "invalid choice: 'joystick' (choose from 'keyboard', 'gamepad', 'spacemouse', 'script')",
        ),
        (["--mode", "twin"], "invalid choice: 'twin' (choose from 'independent', 'mirror', 'coupled', 'switch')"),
        (["--arms", "three"], "invalid choice: 'three' (choose from 'right', 'left', 'both')"),
        (["--mode", "mirror", "--arms", "right"], "--mode mirror drives both arms: use --arms both"),
        (["--input", "script", "--mode", "switch"], "--mode switch needs a live --input"),
        (["--duration", "nan"], "--duration nan: must be a positive number of seconds"),
        (["--port", "70000"], "--port 70000: must be in [0, 65535] (0: any free port)"),
    ],
)
def test_bad_teleop_arguments_are_one_line_errors(argv, message, tmp_path):
    result = _teleop(*argv, "--out", str(tmp_path / "out"))
    assert result.returncode == 2
    assert message in result.stderr
    assert "Traceback" not in result.stderr


def test_a_meshcat_port_in_use_is_a_clear_error(tmp_path):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = _teleop("--input", "script", "--duration", "1", "--port", str(port), "--out", str(tmp_path / "o"))
    assert result.returncode == 2 and f"--port {port}: Meshcat cannot listen there" in result.stderr
    assert "Traceback" not in result.stderr


def test_spacemouse_without_pyspacemouse_says_how_to_install(tmp_path):
    result = _teleop(
        "--input", "spacemouse", "--arms", "right", "--duration", "1", "--port", "0", "--out", str(tmp_path / "o")
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "pyspacemouse" in result.stderr or "no SpaceMouse found" in result.stderr


def test_a_gamepad_session_with_no_pad_runs_holds_and_writes_its_outputs(tmp_path):
    """No pad on the page (no page at all): the session still runs paced, the arms hold, outputs written."""
    import json

    out = tmp_path / "pad"
    result = _teleop("--input", "gamepad", "--arms", "both", "--duration", "1.5", "--port", "0", "--out", str(out))
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    live = summary["live"]
    assert live["input"] == "gamepad" and live["stopped_by"] == "duration"
    # One thread's CPU time: more than nothing, never more than the wall time it ran for.
    assert 0.0 < live["thread_cpu_s"] <= live["wall_s"] + 0.01
    assert live["thread_cpu_s_per_simulated_s"] == pytest.approx(live["thread_cpu_s"] / summary["duration_s"])
    log = np.load(out / "log.npz")
    for side in ("right", "left"):
        assert np.ptp(log[f"{side}/q_command"], axis=0).max() < 1e-9  # never clutched: the arm holds


def test_a_coupled_session_recorded_from_the_command_line_replays_bit_for_bit(tmp_path):
    """teleop --mode coupled --record, then simulate with its replay.yaml: the coupling travels in the
    scenario (coupled_arms), the styluses in the recording."""
    out, record = tmp_path / "live", tmp_path / "coupled.rec"
    result = _teleop(
        "--input",
        "script",
        "--mode",
        "coupled",
        "--duration",
        "2",
        "--port",
        "0",
        "--out",
        str(out),
        "--record",
        str(record),
    )
    assert result.returncode == 0, result.stderr
    assert "coupled_arms: true" in (out / "replay.yaml").read_text()
    live, again = np.load(out / "log.npz"), replay_session(out, tmp_path / "replay")
    for side in ("right", "left"):
        for name in ("state", "q_command", "target_pose"):
            np.testing.assert_array_equal(again[f"{side}/{name}"], live[f"{side}/{name}"], err_msg=f"{side} {name}")


def test_a_live_task_session_is_judged_by_the_tasks_detector(tmp_path):
    """``--task grip-a-bottle`` loads the task's scene and its detector: the arms only rest here, so the
    summary says not done (the bottle still stands where it started); an unknown task is one line."""
    import json

    out = tmp_path / "task"
    result = _teleop(
        "--input", "script", "--task", "grip-a-bottle-obstacles", "--duration", "1.5", "--port", "0", "--out", str(out)
    )
    assert result.returncode == 0, result.stderr
    summary = json.loads((out / "summary.json").read_text())
    moved = summary["task"].pop("obstacles_moved_m")
    assert summary["task"] == {
        "task": "grip-a-bottle-obstacles",
        "success": False,
        "completion_time_s": None,
        "collisions": 0,
    }
    assert sorted(moved) == ["red_bottle_1", "red_bottle_2"] and max(moved.values()) < 1e-4  # untouched
    assert summary["scenario"] == "task_grip_bottle_obstacles" and "grip-a-bottle-obstacles: not done" in result.stdout
    bad = _teleop("--input", "script", "--task", "fly", "--duration", "1", "--port", "0", "--out", str(tmp_path / "b"))
    assert bad.returncode == 2 and "unknown task 'fly'" in bad.stderr and "Traceback" not in bad.stderr


def test_a_live_session_whose_physics_diverges_is_one_line_and_keeps_its_outputs(tmp_path, diverging_bottle, capsys):
    """As for `task` (tests/test_task.py): the bottle set moving at an infinite speed at the start; the
    session ends with one line naming the time, exit 2, and its summary and log written."""
    import json

    from drake_baxter.cli import main

    out = tmp_path / "live"
    code = main(
        ["teleop", "--input", "script", "--task", "grip-a-bottle", "--duration", "1", "--port", "0", "--out", str(out)]
    )
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert code == 2 and error.startswith("drake-baxter teleop: error: the simulation diverged at t = 0.0"), error
    summary = json.loads((out / "summary.json").read_text())
    assert summary["live"]["stopped_by"].startswith("the simulation diverged") and (out / "log.npz").exists()
