"""``reproduce thesis-ch6``: its runs, its aggregation and statistics, its refusals."""

import math

import numpy as np
import pytest

from drake_baxter.analysis.statistics import welch_t_test
from drake_baxter.cli import main
from drake_baxter.errors import ConfigurationError
from drake_baxter.jobs.reproduce_ch6 import (
    CONFIGS,
    DEFAULT_CONFIGS,
    THESIS_HUMAN_TIME_S,
    THESIS_SYSTEM_OMNI_HZ,
    ch6_jobs,
    config_scenario,
    plot_results,
    results_markdown,
    run_ch6_job,
    summarize_rows,
)


def _row(task, config, seed, success, time=math.nan, collisions=0):
    return {
        "task": task,
        "config": config,
        "haptic_hz": 1000.0,
        "robot_hz": 100.0,
        "delay_ms": 10.0,
        "seed": seed,
        "success": success,
        "completion_time_s": time if success else math.nan,
        "collisions": collisions,
        "failures": 0 if success else 1,
        "drops": 0,
        "retries": 0,
        "simulated_s": 50.0,
        "wall_s": 60.0,
        "realtime_rate": 0.8,
        "error": "",
    }


def test_the_jobs_cover_tasks_configs_conditions_and_seeds():
    jobs = ch6_jobs(["grip-a-bottle"], 2, [(1000.0, 100.0, 10.0), (1000.0, 100.0, 50.0)], list(CONFIGS), 60.0)
    assert len(jobs) == 1 * len(CONFIGS) * 2 * 2 and len({tuple(sorted(j.items())) for j in jobs}) == len(jobs)
    with pytest.raises(ConfigurationError, match="--seeds 0"):
        ch6_jobs(["grip-a-bottle"], 0, [(1000.0, 100.0, 10.0)], ["recommended"], 60.0)
    with pytest.raises(ConfigurationError, match="unknown configuration 'best'"):
        ch6_jobs(["grip-a-bottle"], 1, [(1000.0, 100.0, 10.0)], ["best"], 60.0)


def test_summary_statistics_are_the_tests_on_the_successful_runs():
    rng = np.random.default_rng(0)
    grip, obstacles = rng.normal(47.0, 1.0, 4), rng.normal(52.0, 1.0, 4)
    rows = (
        [_row("grip-a-bottle", "recommended", i, True, t, collisions=i % 2) for i, t in enumerate(grip)]
        + [_row("grip-a-bottle-obstacles", "recommended", i, True, t) for i, t in enumerate(obstacles)]
        + [_row("grip-a-bottle", "thesis_wiring", i, False) for i in range(4)]
    )
    summary = summarize_rows(rows)
    by = {(r["task"], r["config"]): r for r in summary["table"]}
    assert by[("grip-a-bottle", "recommended")]["time_mean_s"] == pytest.approx(grip.mean())
    assert by[("grip-a-bottle", "recommended")]["time_se_s"] == pytest.approx(grip.std(ddof=1) / 2.0)
    assert by[("grip-a-bottle", "recommended")]["collisions_mean"] == 0.5
    assert by[("grip-a-bottle", "thesis_wiring")]["success_rate"] == 0.0
    (between,) = summary["between_tasks"]
    assert (
        between["time"]["p"] == pytest.approx(welch_t_test(grip, obstacles)["p"]) and between["thesis_p_time"] == 0.2925
    )
    # No successful thesis-wiring run: its tests are not computed, and say why.
    assert summary["per_task"]["grip-a-bottle"]["t_recommended_vs"]["thesis_wiring"]["p"] is None
    text = results_markdown(
        summary,
        {
            "runs": len(rows),
            "seeds": 4,
            "conditions": [[1000.0, 100.0, 10.0]],
            "reaction_delay_s": 0.2,
            "command": "drake-baxter reproduce thesis-ch6",
        },
    )
    assert "These are not people" in text and f"{THESIS_HUMAN_TIME_S['grip-a-bottle']:.2f}" in text
    assert "| grip-a-bottle | thesis_wiring | 4 | 0/4 | - |" in text


def test_the_charts_are_written(tmp_path):
    rows = [_row("grip-a-bottle", c, 0, c == "recommended", 47.0) for c in ("recommended", "thesis_wiring")]
    paths = plot_results(tmp_path, summarize_rows(rows))
    assert [p.name for p in paths] == ["completion.png", "collisions.png", "success.png"]
    assert all(p.stat().st_size > 1000 for p in paths)


def test_one_run_of_the_reproduction_is_a_row_not_an_exception():
    """The thesis's wiring for 3 s: not done (the row says so), no error; a bad job is a row with its error."""
    row = run_ch6_job(
        {
            "task": "grip-a-bottle",
            "config": "thesis_wiring",
            "haptic_hz": 1000.0,
            "robot_hz": 100.0,
            "delay_ms": 10.0,
            "seed": 0,
            "timeout_s": 3.0,
        }
    )
    assert row["error"] == "" and row["success"] is False and row["simulated_s"] == pytest.approx(3.0)
    bad = run_ch6_job(
        {
            "task": "grip-a-bottle",
            "config": "recommended",
            "haptic_hz": -1.0,
            "robot_hz": 100.0,
            "delay_ms": 10.0,
            "seed": 0,
            "timeout_s": 3.0,
        }
    )
    assert "--haptic-hz must be" in bad["error"] and bad["success"] is False


@pytest.mark.parametrize(
    "argv, message",
    [
        (["reproduce", "thesis-ch6", "--tasks", "fly"], "unknown task 'fly'"),
        (["reproduce", "thesis-ch6", "--seeds", "0"], "--seeds 0"),
        (["reproduce", "thesis-ch6", "--timeout", "-1"], "--timeout -1"),
        (["reproduce", "thesis-ch6", "--workers", "0"], "--workers 0"),
        (["reproduce", "thesis-ch4", "--seeds", "2"], "--seeds is a flag of reproduce thesis-ch6"),
        (["reproduce", "thesis-ch6", "--delay-ms", "20"], "20 ms is not a condition"),
        (["reproduce", "thesis-ch6", "--delay-ms", "10,10"], "--delay-ms '10,10'"),
        (["reproduce", "thesis-ch4", "--delay-ms", "50"], "--delay-ms is a flag of reproduce thesis-ch6"),
    ],
)
def test_bad_reproduction_arguments_are_one_line_errors(argv, message, tmp_path, capsys):
    assert main([*argv, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_a_signal_keeps_the_finished_runs(tmp_path, monkeypatch, capsys):
    """Ctrl-C after one run finished: rows.csv, results.md (saying it was stopped) and the charts hold that
    run; one line says what was kept."""
    import drake_baxter.jobs.reproduce_ch6 as reproduce_ch6

    def one_then_signal(jobs, *, on_row, **kwargs):
        on_row(0, _row(jobs[0]["task"], jobs[0]["config"], 0, True, 47.0))
        raise KeyboardInterrupt

    monkeypatch.setattr(reproduce_ch6, "map_jobs", one_then_signal)
    out = tmp_path / "ch6"
    assert main(["reproduce", "thesis-ch6", "--quick", "--tasks", "grip-a-bottle", "--out", str(out)]) == 130
    err = capsys.readouterr().err
    assert "kept the 1 finished of 5 runs" in err and len(err.strip().splitlines()) == 1
    assert (out / "rows.csv").read_text().count("\n") == 2 and (out / "completion.png").exists()
    assert "Stopped by SIGINT** after 1 of 5 runs" in (out / "results.md").read_text()


def test_thesis_system_is_the_thesis_loop_at_a_lowered_rate_with_the_constant_force_on_the_robot():
    """thesis_system: the literal wiring (measured angles + step) read-compute-send (same_tick link ends)
    at its own 10 Hz Omni,
    forecast_new_safety, the constant collision force computed on the robot side, the specification's joint
    sensing; at every link delay."""
    for delay in (10.0, 50.0):
        scenario = config_scenario("thesis_system", "grip-a-bottle", robot_hz=100.0, delay_ms=delay)
        assert scenario.omni.rate_hz == THESIS_SYSTEM_OMNI_HZ == 10.0 and scenario.planner_rate_hz == 10.0
        assert (scenario.planner.joint_feedback, scenario.planner.link_phase) == ("measured_step", "same_tick")
        assert scenario.planner.method == "forecast_new_safety"
        assert scenario.collision.force_model == "constant" and scenario.collision.force_side() == "robot"
        assert scenario.command_link.delay_s == scenario.feedback_link.delay_s == pytest.approx(delay / 1e3)
        assert scenario.robot.joint_sensing == "rethink_spec"
    jobs = ch6_jobs(["grip-a-bottle"], 1, [(1000.0, 100.0, 10.0)], ["recommended", "thesis_system"], 60.0)
    assert [j["haptic_hz"] for j in jobs] == [1000.0, THESIS_SYSTEM_OMNI_HZ]
    assert "thesis_system" in DEFAULT_CONFIGS and "measured_step" not in DEFAULT_CONFIGS
    # The configurations that existed before keep their scenario (their runs stay bit for bit).
    recommended = config_scenario("recommended", "grip-a-bottle")
    assert recommended.collision.force_model == "spring" and recommended.omni.rate_hz == 1000.0
    assert recommended.robot.joint_sensing == "exact"
    literal = config_scenario("measured_step", "grip-a-bottle")  # the literal wiring, at the condition's rate
    assert (literal.planner.joint_feedback, literal.planner.link_phase) == ("measured_step", "tick")


def test_results_have_a_table_per_link_delay():
    """Rows of two link delays: results.md adds one table per delay, with the configuration's Omni rate."""
    rows = [_row("grip-a-bottle", "recommended", i, True, 47.0 + i) for i in range(2)]
    rows += [
        dict(_row("grip-a-bottle", "thesis_system", i, True, 60.0 + i), haptic_hz=10.0, delay_ms=50.0) for i in range(2)
    ]
    summary = summarize_rows(rows)
    assert {(r["delay_ms"], r["config"]) for r in summary["table_by_delay"]} == {
        (10.0, "recommended"),
        (50.0, "thesis_system"),
    }
    text = results_markdown(
        summary, {"runs": 4, "seeds": 2, "conditions": [[1000.0, 100.0, 10.0]], "reaction_delay_s": 0.2, "command": "c"}
    )
    assert "### 10 ms each way" in text and "### 50 ms each way" in text
    assert "| grip-a-bottle | thesis_system | 10 | 2 | 2/2 | 60.5 +- 0.5 |" in text
    assert "`thesis_system` runs its own Omni rate, 10 Hz (ours" in text


def test_a_thesis_system_run_with_an_omni_slower_than_the_operator_runs():
    """thesis_system's 10 Hz Omni samples the 100 Hz simulated operator's port at each of its ticks (the
    block sampler needs whole operator periods per tick): 2 s run, a row with no error."""
    row = run_ch6_job(
        {
            "task": "grip-a-bottle",
            "config": "thesis_system",
            "haptic_hz": THESIS_SYSTEM_OMNI_HZ,
            "robot_hz": 100.0,
            "delay_ms": 50.0,
            "seed": 0,
            "timeout_s": 2.0,
        }
    )
    assert row["error"] == "" and row["simulated_s"] == pytest.approx(2.0)
