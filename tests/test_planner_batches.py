"""The batching planner (ForecastWLNDiffIK commits) gives the same run as updating every tick, for any reader."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import VectorLogSink

from drake_baxter.errors import ConfigurationError
from drake_baxter.jobs.fixes import sweep_scenario
from drake_baxter.numerics.planner import PlannerSettings
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import READY_POSE
from drake_baxter.runs.scenario_run import run_scenario
from drake_baxter.scenario import load_scenario, with_overrides
from drake_baxter.stations.teleop import add_stations, build_teleop_diagram, set_initial_state
from drake_baxter.stations.timing import plan_timing
from drake_baxter.systems.forecast_wln_diff_ik import (
    BatchedForecastWLNDiffIK,
    ForecastWLNDiffIK,
    SplitRateForecastWLNDiffIK,
)
from drake_baxter.systems.haptic_source import BatchedHapticSource

DIAGRAMS = Path(__file__).resolve().parents[1] / "diagrams"


def test_commit_arguments_are_checked():
    """The commit period a whole number of ticks, the offset a tick inside it, the haptic rate a
    whole multiple, a frame long enough for the longest batch."""

    def planner(**kwargs):
        return BatchedForecastWLNDiffIK(
            "right", READY_POSE["right"], spec.arm_limits(), rate_hz=1000.0, settings=PlannerSettings(), **kwargs
        )

    with pytest.raises(ConfigurationError, match="tick time"):
        planner(commits=(0.01, 0.0105), haptic_rate_hz=1000.0, frame_ticks=11)
    with pytest.raises(ConfigurationError, match="whole number of ticks"):
        planner(commits=(0.0105, 0.0), haptic_rate_hz=1000.0, frame_ticks=11)
    with pytest.raises(ConfigurationError, match="haptic_rate_hz"):
        planner(commits=(0.01, 0.0), haptic_rate_hz=1500.0, frame_ticks=11)
    with pytest.raises(ConfigurationError, match="frame_ticks >= 11"):
        planner(commits=(0.01, 0.0), haptic_rate_hz=1000.0, frame_ticks=10)
    with pytest.raises(ConfigurationError, match="shift must be far below a tick"):
        planner(commits=(0.01, 0.0), haptic_rate_hz=1000.0, frame_ticks=11, measurement_updates=(0.01, 0.0, 0.0005))
    with pytest.raises(ConfigurationError, match="no closer together"):  # two deliveries in one batch
        planner(commits=(0.01, 0.0), haptic_rate_hz=1000.0, frame_ticks=11, measurement_updates=(0.005, 0.0))
    with pytest.raises(ConfigurationError, match="far below a tick"):
        planner(commits=(0.01, 0.0), haptic_rate_hz=1000.0, frame_ticks=11, commit_shift_s=0.0005)
    assert planner(commits=(0.01, 0.001), haptic_rate_hz=2000.0, frame_ticks=21).HasInputPort("command_frame")


def _variants():
    default = load_scenario()
    rate_mismatch = load_scenario(DIAGRAMS / "rate_mismatch.yaml")
    return {
        "default dual arm": with_overrides(default, duration_s=2.0),
        "thesis wiring, measured feedback": sweep_scenario(rate_mismatch, 1000.0, 100.0, 0.0, "none"),
        "own_command, 50 ms each way": sweep_scenario(rate_mismatch, 1000.0, 100.0, 50.0, "own_command"),
        "Omni at 2 kHz": sweep_scenario(rate_mismatch, 2000.0, 100.0, 0.0, "own_command"),
        "planner at half the Omni rate": with_overrides(
            default,
            duration_s=1.5,
            omni=dataclasses.replace(default.omni, rate_hz=2000.0),
            planner=dataclasses.replace(default.planner, rate_hz=1000.0),
        ),
        "end-effector frame": with_overrides(
            default, duration_s=1.5, omni=dataclasses.replace(default.omni, control_frame="end_effector")
        ),
        # Read-compute-send: commits after the sends, each delivery used by its own tick ...
        "read-compute-send": sweep_scenario(rate_mismatch, 1000.0, 100.0, 10.0, "read_compute_send"),
        # ... and, with a lossy command link (a send every tick), commits just before each delivery.
        "read-compute-send, lossy command link": with_overrides(
            default,
            duration_s=1.5,
            planner=dataclasses.replace(default.planner, link_phase="same_tick"),
            command_link=dataclasses.replace(default.command_link, loss_probability=0.2),
        ),
    }


@pytest.mark.parametrize("name", list(_variants()))
def test_batched_planner_runs_exactly_as_every_tick(name):
    """Every logged signal of both arms, bit for bit, with the planner batched or updating each tick."""
    scenario = _variants()[name]
    if scenario.duration_s > 2.0:
        scenario = with_overrides(scenario, duration_s=2.0)
    handles = build_teleop_diagram(scenario)
    assert handles.timing.planner_commits is not None
    assert any(handles.subsystem(arm.side, "planner").HasInputPort("command_frame") for arm in scenario.arms)
    batched, _ = run_scenario(scenario, progress=False)
    every_tick, _ = run_scenario(scenario, progress=False, planner_batches=False)
    for side in batched:
        np.testing.assert_array_equal(batched[side].t, every_tick[side].t)
        for signal, values in every_tick[side].signals.items():
            np.testing.assert_array_equal(batched[side].signals[signal], values, err_msg=f"{side} {signal}")


@pytest.mark.parametrize("name", ["default dual arm", "thesis wiring, measured feedback", "Omni at 2 kHz"])
def test_an_added_reader_at_an_odd_rate_sees_the_every_tick_planner(name):
    """A logger at 333 Hz on the planner's outputs (a rate none of the diagram's schedules knows)
    records, bit for bit, what it records from a planner updating every tick."""
    scenario = with_overrides(_variants()[name], duration_s=1.2)
    logs = []
    for batches in (True, False):
        timing = plan_timing(scenario, batches=batches)
        assert (timing.planner_commits is not None) == batches
        builder = DiagramBuilder()
        stations, plant, instances = add_stations(builder, scenario, timing)  # the stations by hand, and a reader
        operator = stations["operator"]
        sinks = {}
        for signal in ("q_command", "target_pose", "diagnostics", "planner_rejected"):
            port = operator.GetOutputPort(f"right.{signal}")
            sinks[signal] = builder.AddSystem(VectorLogSink(port.size(), 1.0 / 333.0))
            builder.Connect(port, sinks[signal].get_input_port())
        simulator = Simulator(builder.Build())
        context = simulator.get_mutable_context()
        set_initial_state(stations, plant, instances, scenario, context)
        simulator.AdvanceTo(scenario.duration_s)
        logs.append({signal: sink.FindLog(context).data().copy() for signal, sink in sinks.items()})
    for signal in logs[0]:
        assert logs[0][signal].shape[1] >= 399  # 1.2 s at 333 Hz
        np.testing.assert_array_equal(logs[0][signal], logs[1][signal], err_msg=signal)


def test_default_diagram_commits_with_the_command_sends():
    """Default scenario: the 1 kHz planner's commands go out every 10 ms (1 us before each 10 ms
    tick) and the 100 Hz feedback arrives every 10 ms from t = 10 ms, so the planner commits
    with each send (one evaluation for both), takes each delivery inside a batch, and its frame
    holds 10 ticks plus one."""
    from drake_baxter.systems.tick_order import LINK_SHIFT_S

    timing = plan_timing(load_scenario())
    period, offset = timing.command_link.send
    assert period == pytest.approx(0.01) and min(offset, period - offset) == pytest.approx(0.0, abs=1e-12)
    assert timing.feedback_link.receive == pytest.approx((0.01, 0.01))
    assert timing.planner_commits == (period, offset, -LINK_SHIFT_S)  # the very same floats as the sends
    assert timing.measurement_updates == pytest.approx((0.01, 0.01))  # a delivery every 10 ms from 10 ms
    assert timing.command_frame_ticks == 11
    planner = build_teleop_diagram(load_scenario()).subsystem("right", "planner")
    assert planner.GetInputPort("command_frame").size() == 1 + 7 * 11


def test_a_lossy_command_link_commits_after_each_delivery():
    """Loss on the command link: it sends every planner tick, so the planner commits just after each
    feedback delivery instead (offset folded into the period), and runs as the every-tick planner."""
    default = load_scenario()
    lossy = with_overrides(
        default, duration_s=1.0, command_link=dataclasses.replace(default.command_link, loss_probability=0.2)
    )
    from drake_baxter.systems.tick_order import COMMIT_SHIFT_S

    timing = plan_timing(lossy)
    assert timing.planner_commits == pytest.approx((0.01, 0.0, COMMIT_SHIFT_S)) and timing.measurement_updates is None
    batched, _ = run_scenario(lossy, progress=False)
    every_tick, _ = run_scenario(lossy, progress=False, planner_batches=False)
    for side in batched:
        for signal, values in every_tick[side].signals.items():
            np.testing.assert_array_equal(batched[side].signals[signal], values, err_msg=f"{side} {signal}")


def test_batches_only_where_nothing_can_tell():
    """A jittery feedback link (deliveries at every tick) or the split IK step: every tick, no frame."""
    default = load_scenario()
    jittery = with_overrides(default, feedback_link=dataclasses.replace(default.feedback_link, jitter_s=0.002))
    phased = with_overrides(default, planner=dataclasses.replace(default.planner, solve_at_robot_rate=True))
    for scenario, cls in ((jittery, ForecastWLNDiffIK), (phased, SplitRateForecastWLNDiffIK)):
        handles = build_teleop_diagram(scenario)
        assert handles.timing.planner_commits is None
        assert type(handles.subsystem("right", "planner")) is cls
        assert not handles.subsystem("right", "planner").HasInputPort("command_frame")


def test_the_station_picks_one_class_per_path():
    """The default diagram batches (BatchedForecastWLNDiffIK on a BatchedHapticSource's frame); built
    without batches, each arm's planner is the per-tick ForecastWLNDiffIK on the same source."""
    scenario = load_scenario()
    for batches, cls in ((True, BatchedForecastWLNDiffIK), (False, ForecastWLNDiffIK)):
        handles = build_teleop_diagram(scenario, planner_batches=batches)
        for arm in scenario.arms:
            assert type(handles.subsystem(arm.side, "planner")) is cls
            assert type(handles.subsystem(arm.side, "haptic")) is BatchedHapticSource
