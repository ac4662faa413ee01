"""The teleoperation diagram end to end: wiring, metrics, faults, and the simulate/diagram commands."""

import json

import numpy as np

from drake_baxter.analysis.run_metrics import summarize
from drake_baxter.cli import main
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.runs.scenario_run import run_scenario
from drake_baxter.scenario import load_scenario, with_overrides
from drake_baxter.stations.teleop import build_teleop_diagram

# A right-arm scenario that pushes steadily towards the robot's front and down, at full speed.
_PUSH = """
name: push
duration_s: {duration}
planner: {{rate_hz: 100.0}}
obstacles:
  - {{name: table, p_WBo_W: [0.85, 0.0, -0.49], half_extents: [0.3, 1.1, 0.44]}}
arms:
  - side: right
    stylus:
      keyframes:
        - {{t: 0.0, p_DS_D: [0.0, 0.0, 0.0]}}
        - {{t: 0.3, p_DS_D: [0.0, -0.05, -0.03]}}
      buttons:
        - {{t: 0.05, button: 1, pressed: true}}
      nan_intervals: {nan}
"""


def _push(duration=3.0, nan="[]", **planner):
    scenario = load_scenario(data=_PUSH.format(duration=duration, nan=nan))
    if planner:
        import dataclasses

        scenario = with_overrides(scenario, planner=dataclasses.replace(scenario.planner, **planner))
    return scenario


def test_named_subsystems_and_ports():
    """Each arm's chain has its named subsystems, and each arm drives its own plant input."""
    handles = build_teleop_diagram(load_scenario())
    for side in spec.SIDES:
        for name in ("command_link", "feedback_link"):  # lossless: one link carries both arms
            assert handles.subsystem(side, name).get_name() == name
        for name in ("haptic", "planner", "safety", "fk", "collision"):
            assert handles.subsystem(side, name).get_name() == f"{side}.{name}"
        assert handles.plant.get_desired_state_input_port(handles.instances.arms[side]).size() == 14


def test_default_scenario_short_run_summary():
    """Two seconds of the default dual-arm scenario: finite logs, zero violations, millimetre tracking."""
    scenario = with_overrides(load_scenario(), duration_s=2.0)
    logs, wall = run_scenario(scenario, progress=False)
    summary = summarize(scenario, logs, wall)
    assert {"scenario", "duration_s", "wall_s", "realtime_factor", "arms"} <= summary.keys()
    for side in spec.SIDES:
        arm = summary["arms"][side]
        for key in (
            "max_tracking_error_m",
            "rms_tracking_error_m",
            "limit_violations",
            "max_joint_speed_ratio",
            "min_manipulability",
            "contacts",
            "rejected_commands",
        ):
            assert key in arm
        assert arm["limit_violations"] == 0
        assert arm["max_tracking_error_m"] < 0.01
        assert 0 < arm["max_joint_speed_ratio"] < 1
        for data in logs[side].signals.values():
            assert np.all(np.isfinite(data))


def test_pushing_into_limits_never_commands_past_them():
    """A sustained push into the workspace boundary never sends the plant a command past a joint limit."""
    scenario = _push(duration=6.0, method="pinv")
    logs, _ = run_scenario(scenario, progress=False)
    limits = spec.arm_limits()
    command = logs["right"].signals["desired_state"][:, :7]
    assert np.all(command >= limits.lower) and np.all(command <= limits.upper)
    assert np.all(np.abs(logs["right"].signals["desired_state"][:, 7:]) <= limits.velocity + 1e-9)
    assert np.all(np.isfinite(command))


def test_nan_stylus_samples_are_rejected_and_stop_the_arm():
    """NaN stylus samples are counted; once the command is stale the arm stops; nothing downstream is NaN."""
    scenario = _push(duration=2.0, nan="[[0.6, 2.0]]")
    logs, _ = run_scenario(scenario, progress=False)
    log = logs["right"]
    assert log.signals["haptic_rejected"][-1, 0] > 0
    for data in log.signals.values():
        assert np.all(np.isfinite(data))
    # The command freezes 0.2 s (the timeout) after the last good sample at 0.6 s, plus link latency;
    # the servo then settles onto it.
    frozen = log.signals["desired_state"][log.t > 0.85, :7]
    assert np.ptp(frozen, axis=0).max() == 0.0
    assert np.max(np.abs(log.qdot[log.t > 1.6])) < 1e-3
    assert np.all(log.signals["twist_command"][log.t > 0.61] == 0)


def test_lossy_jittery_link_stays_safe():
    """With jitter and 30 % packet loss both ways, the run stays finite and inside the limits."""
    import dataclasses

    scenario = _push(duration=2.0)
    lossy = dataclasses.replace(scenario.command_link, delay_s=0.02, jitter_s=0.01, loss_probability=0.3)
    scenario = with_overrides(scenario, command_link=lossy, feedback_link=lossy)
    logs, _ = run_scenario(scenario, progress=False)
    summary = summarize(scenario, logs, 1.0)
    assert summary["arms"]["right"]["limit_violations"] == 0
    assert np.all(np.isfinite(logs["right"].signals["desired_state"]))


def test_simulate_and_diagram_commands(tmp_path):
    """`drake-baxter simulate` writes the log, summary and plots; `diagram` writes Graphviz."""
    out = tmp_path / "run"
    assert main(["simulate", "--duration", "0.5", "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["scenario"] == "teleop_dual" and summary["duration_s"] == 0.5
    assert set(summary["arms"]) == {"right", "left"}
    log = np.load(out / "log.npz")
    assert "right/state" in log.files and "left/ee_pose" in log.files
    for side in spec.SIDES:
        for plot in ("joint_angles", "joint_velocities", "ee_path", "force_distance"):
            assert (out / f"{side}_{plot}.png").stat().st_size > 10_000
    dot = tmp_path / "diagram.dot"
    assert main(["diagram", "--out", str(dot)]) == 0
    assert "name=operator" in dot.read_text()  # the stations
    assert "right.planner" in (tmp_path / "diagram_operator.dot").read_text()


def test_bad_scenario_fails_before_simulating(tmp_path, capsys):
    """A malformed scenario file makes `simulate` exit with an error naming the field, without running."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: {command_rate_hz: 0}\n")
    assert main(["simulate", "--scenario", str(bad), "--out", str(tmp_path / "x")]) == 2
    assert "robot.command_rate_hz" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


def test_drake_qp_planner_in_the_diagram():
    """With planner.method drake_qp, Drake's DiffIK integrator drives the arm and tracks the command."""
    import dataclasses

    scenario = load_scenario(
        data=_PUSH.format(duration=2.0, nan="[]").replace("p_DS_D: [0.0, -0.05, -0.03]", "p_DS_D: [0.0, -0.01, -0.005]")
    )  # a gentle push
    scenario = with_overrides(scenario, planner=dataclasses.replace(scenario.planner, method="drake_qp"))
    handles = build_teleop_diagram(scenario)
    assert handles.subsystem("right", "drake_diff_ik").get_name() == "right.drake_diff_ik"
    logs, wall = run_scenario(scenario, progress=False)
    arm = summarize(scenario, logs, wall)["arms"]["right"]
    assert arm["limit_violations"] == 0
    assert arm["max_tracking_error_m"] < 0.01
    assert np.ptp(logs["right"].p_ee, axis=0).max() > 0.05  # it moved


from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**31 - 1),
    method=st.sampled_from(["pinv", "wln", "forecast_new", "forecast_new_safety", "drake_qp"]),
    feedback=st.sampled_from(["measured", "own_command", "measured_step"]),
    delay_ms=st.sampled_from([0.0, 20.0]),
    loss=st.sampled_from([0.0, 0.2]),
)
def test_random_operator_never_drives_the_plant_past_a_limit(seed, method, feedback, delay_ms, loss):
    """Random stylus scripts with NaN bursts, any method and wiring, lossy links: the plant's command
    stays finite, inside the position limits and within the speed limits."""
    import dataclasses

    from drake_baxter.devices.stylus import ButtonEvent, StylusKeyframe, StylusScriptConfig

    rng = np.random.default_rng(seed)
    half = np.array([0.07, 0.05, 0.03])
    keyframes = [
        StylusKeyframe(
            t=0.25 * i, p_DS_D=(rng.uniform(-1, 1, 3) * half).tolist(), rpy_DS=rng.uniform(-0.5, 0.5, 3).tolist()
        )
        for i in range(7)
    ]
    buttons = [
        ButtonEvent(t=0.05, button=1, pressed=True),
        ButtonEvent(t=0.9, button=1, pressed=False),
        ButtonEvent(t=1.0, button=1, pressed=True),
    ]
    nan_start = float(rng.uniform(0.2, 1.2))
    stylus = StylusScriptConfig(keyframes=keyframes, buttons=buttons, nan_intervals=[[nan_start, nan_start + 0.1]])
    scenario = load_scenario(data=_PUSH.format(duration=1.5, nan="[]"))
    arm = dataclasses.replace(scenario.arms[0], stylus=stylus)
    link = dataclasses.replace(scenario.command_link, delay_s=delay_ms / 1000, loss_probability=loss)
    scenario = with_overrides(
        scenario,
        arms=[arm],
        command_link=link,
        feedback_link=link,
        omni=dataclasses.replace(scenario.omni, max_linear_speed=0.5, max_angular_speed=2.0),
        planner=dataclasses.replace(scenario.planner, method=method, joint_feedback=feedback),
    )
    logs, _ = run_scenario(scenario, progress=False)
    limits = spec.arm_limits()
    desired = logs["right"].signals["desired_state"]
    assert np.all(np.isfinite(desired))
    assert np.all(desired[:, :7] >= limits.lower) and np.all(desired[:, :7] <= limits.upper)
    assert np.all(np.abs(desired[:, 7:]) <= limits.velocity * (1 + 1e-12))


def test_end_effector_control_frame_moves_along_the_tool_axes():
    """With omni.control_frame end_effector (eq. 3.39), pushing the stylus along D's z moves the tool
    along its own z axis."""
    import dataclasses

    from drake_baxter.devices.stylus import ButtonEvent, StylusKeyframe, StylusScriptConfig
    from drake_baxter.numerics.kinematics import rotation_from_quaternion

    stylus = StylusScriptConfig(
        keyframes=[StylusKeyframe(t=0.0, p_DS_D=[0.0, 0.0, 0.0]), StylusKeyframe(t=0.2, p_DS_D=[0.0, 0.0, 0.01])],
        buttons=[ButtonEvent(t=0.05, button=1, pressed=True)],
    )
    scenario = load_scenario(data=_PUSH.format(duration=1.0, nan="[]"))
    scenario = with_overrides(
        scenario,
        arms=[dataclasses.replace(scenario.arms[0], stylus=stylus)],
        omni=dataclasses.replace(scenario.omni, control_frame="end_effector"),
    )
    logs, _ = run_scenario(scenario, progress=False)
    pose = logs["right"].signals["ee_pose"]
    motion = pose[-1, :3] - pose[0, :3]
    z_tool = rotation_from_quaternion(pose[0, 3:])[:, 2]
    assert np.linalg.norm(motion) > 0.02
    assert np.dot(motion, z_tool) / np.linalg.norm(motion) > 0.99
