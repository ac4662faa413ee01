"""planner.link_phase: same_tick, the thesis's read-compute-send loop: timing on the log, and the
low-rate verdicts of the Drake diagram against the diagram model with the link-end latency off."""

import argparse

import numpy as np
import pytest

from drake_baxter.analysis.rate_loop_analysis import diagram_loop_arguments, diagram_spectral_radius, diagram_stable
from drake_baxter.errors import ConfigurationError
from drake_baxter.jobs.fixes import DEFAULT_FIXES, sweep_scenario
from drake_baxter.jobs.sweep import add_arguments
from drake_baxter.jobs.sweep_grid import DEFAULT_SWEEP_SCENARIO, DIVERGED_TRACKING_ERROR_M, run_one
from drake_baxter.runs.scenario_run import run_scenario
from drake_baxter.scenario import load_scenario
from drake_baxter.stations.timing import plan_timing
from drake_baxter.systems.tick_order import LINK_SHIFT_S


@pytest.fixture(scope="module")
def base():
    return load_scenario(DEFAULT_SWEEP_SCENARIO)


def _first_change(values: np.ndarray) -> int:
    return int(np.argmax(np.any(np.abs(values - values[0]) > 1e-9, axis=1)))


def test_a_command_reaches_the_robot_after_the_link_delay_only(base):
    """A 10 Hz planner, 10 ms each way: the guard starts towards the first new command 10 ms + one
    plant step after the planner computed it (read-compute-send), against 100 ms more as built."""
    latencies = {}
    for fix in ("none", "read_compute_send"):
        scenario = sweep_scenario(base, 10.0, 100.0, 10.0, fix, duration_s=1.0)
        log = run_scenario(scenario, progress=False)[0]["right"]
        q_command, q_guard = log.signals["q_command"], log.signals["desired_state"][:, :7]
        latencies[fix] = log.t[_first_change(q_guard)] - log.t[_first_change(q_command)]
        tolerance = 1.0 / scenario.log_rate_hz + 1e-9
    expected = base.command_link.delay_s + base.plant.time_step
    assert abs(latencies["read_compute_send"] - expected) <= tolerance
    assert abs(latencies["none"] - (expected + 0.1)) <= tolerance


def test_the_planners_link_ends_move_across_its_tick(base):
    """same_tick: the command link sends after the planner's tick, the feedback link delivers before
    it, the robot's ends stay; a batching planner commits with the sends and takes each delivery at
    its own tick."""
    tick = plan_timing(sweep_scenario(base, 1000.0, 100.0, 10.0, "none"))
    same = plan_timing(sweep_scenario(base, 1000.0, 100.0, 10.0, "read_compute_send"))
    assert not (tick.same_tick or tick.command_link.send_after_tick or tick.feedback_link.deliver_before_tick)
    assert same.same_tick and same.command_link.send_after_tick and same.feedback_link.deliver_before_tick
    assert not (same.command_link.deliver_before_tick or same.feedback_link.send_after_tick)
    assert tick.planner_commits[2] == -LINK_SHIFT_S and same.planner_commits[2] == LINK_SHIFT_S
    assert same.measurement_updates == (*tick.measurement_updates, -LINK_SHIFT_S)


@pytest.mark.parametrize("haptic_hz, stable", [(10.0, True), (50.0, False)])
def test_the_thesiss_remedy_works_where_the_diagram_model_says(base, haptic_hz, stable):
    """The thesis's wiring, read-compute-send, 100 Hz robot, 10 ms each way, 25 rad/s: calm at a
    10 Hz Omni (model: largest pole 0.96 per robot period), lost at 50 Hz (1.07), as the diagram
    model with the link-end latency off says; the wiring as built is lost at 10 Hz too."""
    scenario = sweep_scenario(base, haptic_hz, 100.0, 10.0, "read_compute_send", duration_s=4.0)
    assert diagram_loop_arguments(scenario)["link_latency"] is False
    radius = diagram_spectral_radius(**diagram_loop_arguments(scenario))
    assert (radius < 0.97) if stable else (radius > 1.03)  # clear of the margin, where the plant decides
    assert diagram_stable(scenario) is stable
    row = run_one(
        dict(
            base=base,
            haptic_hz=haptic_hz,
            robot_hz=100.0,
            delay_ms=10.0,
            fix="read_compute_send",
            duration_s=4.0,
            tau=0.1,
        )
    )
    assert row["error"] == ""
    lost = row["diverged"] or row["vibrating"]
    assert lost is not stable
    if stable:
        assert row["max_tracking_error_m"] < 0.1 * DIVERGED_TRACKING_ERROR_M
        as_built = run_one(
            dict(base=base, haptic_hz=haptic_hz, robot_hz=100.0, delay_ms=10.0, fix="none", duration_s=4.0, tau=0.1)
        )
        assert as_built["diverged"] and as_built["diagram_stable"] is False


def test_link_phase_is_validated_and_the_sweep_offers_it(base):
    """An unknown link phase is refused by name; --fix read_compute_send parses but is not a default."""
    with pytest.raises(ConfigurationError, match="planner.link_phase"):
        load_scenario(DEFAULT_SWEEP_SCENARIO, overlay="planner: {link_phase: before}")
    assert load_scenario().planner.link_phase == "tick"
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    default = parser.parse_args(["--out", "x"]).fix
    assert default == list(DEFAULT_FIXES) and "read_compute_send" not in default
    assert parser.parse_args(["--out", "x", "--fix", "none,read_compute_send"]).fix == ["none", "read_compute_send"]
    assert sweep_scenario(base, 20.0, 100.0, 0.0, "read_compute_send").planner.link_phase == "same_tick"
