"""Tests of drake_baxter.jobs.sweep: scenario transformations, the two backends, failures, outputs, and physics."""

import csv
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drake_baxter.analysis.rate_loop_analysis import (
    analytic_loop_delay_s,
    analytic_stable,
    second_order_boundary_hz,
    second_order_gain_margin,
)
from drake_baxter.errors import ConfigurationError
from drake_baxter.jobs.fixes import FIXES, decimated_rate, sweep_scenario
from drake_baxter.jobs.sweep import run_sweep
from drake_baxter.jobs.sweep_grid import DEFAULT_SWEEP_SCENARIO, ROW_FIELDS, identify_servo_lag, recommend_fix
from drake_baxter.scenario import load_scenario

#: The issue's row fields.
ISSUE_FIELDS = (
    *"haptic_hz robot_hz delay_ms fix oscillation_index vibrating diverged".split(),
    *"rms_tracking_error_m lag_s wall_s error".split(),
)
METRICS = (
    "oscillation_index",
    "vibrating",
    "diverged",
    "rms_tracking_error_m",
    "lag_s",
    "planner_hz",
    "max_tracking_error_m",
    "sign_reversals_per_s",
    "max_joint_speed_ratio",
    "analytic_stable",
    "error",
)


@pytest.fixture(scope="module")
def base():
    return load_scenario(DEFAULT_SWEEP_SCENARIO)


def test_base_scenario_is_the_thesis_wiring(base):
    """diagrams/rate_mismatch.yaml: one right arm, planner at the haptic rate from measured angles, robot at 100 Hz."""
    assert [arm.side for arm in base.arms] == ["right"]
    assert base.planner.rate_hz is None and base.planner_rate_hz == base.omni.rate_hz == 1000.0
    assert base.planner.joint_feedback == "measured"
    assert base.robot.command_rate_hz == 100.0 and base.feedback_link.delay_s > 0


@pytest.mark.parametrize(
    "fix, planner_hz, feedback",
    [
        ("none", 1000.0, "measured"),
        ("rate_match", 100.0, "measured"),
        ("own_command", 1000.0, "own_command"),
        ("own_command_robot_rate", 100.0, "own_command"),
    ],
)
def test_fixes_map_to_planner_settings(base, fix, planner_hz, feedback):
    """Each fix sets the planner rate and joint feedback it names; rates, delays and duration are applied."""
    s = sweep_scenario(base, 1000.0, 100.0, 25.0, fix, duration_s=1.5)
    assert s.planner_rate_hz == planner_hz and s.planner.joint_feedback == feedback
    assert s.omni.rate_hz == 1000.0 and s.robot.command_rate_hz == s.robot.state_rate_hz == 100.0
    assert s.command_link.delay_s == s.feedback_link.delay_s == 0.025 and s.duration_s == 1.5
    assert s.planner.correction_rate == base.planner.correction_rate


def test_plant_step_follows_the_robot_rate(base):
    """A 1 kHz robot gets a 1 ms plant step; a 300 Hz robot (no whole-ms period) is rejected by name."""
    assert sweep_scenario(base, 1000.0, 1000.0, 0.0, "none").plant.time_step == 0.001
    assert sweep_scenario(base, 1000.0, 100.0, 0.0, "none").plant.time_step == base.plant.time_step
    with pytest.raises(ConfigurationError, match="robot.command_rate_hz"):
        sweep_scenario(base, 1000.0, 300.0, 0.0, "none")


@given(st.integers(1, 3000), st.integers(1, 1000))
@settings(max_examples=200, deadline=None)
def test_decimated_rate_is_the_fastest_admissible_divisor(haptic, robot):
    """The rate-match planner rate divides the haptic rate, is <= the robot rate, and is the fastest such."""
    rate = decimated_rate(float(haptic), float(robot))
    brute = max(haptic / n for n in range(1, haptic + 1) if haptic / n <= robot + 1e-9)
    assert math.isclose(rate, brute)
    assert rate <= robot + 1e-9 and (haptic / rate) == pytest.approx(round(haptic / rate))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(haptic_hz=[]), "haptic_hz"),
        (dict(robot_hz=[-10.0]), "robot_hz"),
        (dict(delay_ms=[float("nan")]), "delay_ms"),
        (dict(haptic_hz=[50.0, 50.0]), "duplicates"),
        (dict(fixes=["magic"]), "fixes"),
        (dict(duration=0.0), "duration"),
        (dict(workers=0), "workers"),
    ],
)
def test_bad_grids_fail_before_running(base, tmp_path, kwargs, match):
    """Empty, non-finite, negative or duplicate grid values and unknown fixes raise ConfigurationError naming them."""
    args = dict(haptic_hz=[50.0], robot_hz=[100.0], delay_ms=[0.0], fixes=["none"], duration=1.0)
    args.update(kwargs)
    with pytest.raises(ConfigurationError, match=match):
        run_sweep(base, out_dir=tmp_path, progress=False, **args)
    assert not (tmp_path / "sweep.csv").exists()


def _row(fix, calm=True, lag=0.01, rms=0.001, error=""):
    return dict(fix=fix, vibrating=not calm, diverged=False, error=error, lag_s=lag, rms_tracking_error_m=rms)


def test_recommend_fix_prefers_calm_everywhere_then_lag():
    """The rule: calm on every grid point first, then the smallest mean lag; failed runs are not calm."""
    rows = [
        _row("none", lag=0.0),
        _row("none", calm=False),
        _row("slow"),
        _row("slow", lag=0.03),
        _row("fast", lag=0.005),
        _row("fast", lag=0.005, error="boom"),
    ]
    assert recommend_fix(rows) == "slow"
    assert recommend_fix([_row("a", lag=0.02), _row("b", lag=0.01)]) == "b"
    assert recommend_fix([]) is None


def test_servo_lag_matches_the_pd_bandwidth():
    """The identified lag is the 63 % rise time of a critically damped 25 rad/s servo (2.15/25 s) within 15 %;
    at other bandwidths w (gains rescaled) it is 2.15/w, plus up to 25 % more from the 2 ms plant step."""
    assert identify_servo_lag(0.002) == pytest.approx(2.146 / 25.0, rel=0.15)
    for w in (10.0, 25.0, 50.0):
        assert 2.146 <= w * identify_servo_lag(0.002, w) <= 1.25 * 2.146


def test_loop_delay_adds_both_links_and_the_guard_latency(base):
    """The model's return delay is command + feedback delay + the guard's one plant step + a tick's epsilon."""
    s = sweep_scenario(base, 1000.0, 50.0, 30.0, "none")
    assert analytic_loop_delay_s(s) == pytest.approx(0.03 + 0.03 + s.plant.time_step, abs=1e-5)


def test_analysis_verdicts_on_the_base_scenario(base):
    """Exact analysis at 100 Hz, 10 ms each way: the thesis's wiring is stable to about 20 Hz only; own_command
    always."""
    tau = identify_servo_lag(base.plant.time_step)
    assert not analytic_stable(sweep_scenario(base, 1000.0, 100.0, 10.0, "none"), tau)
    assert not analytic_stable(sweep_scenario(base, 25.0, 100.0, 10.0, "none"), tau)
    assert analytic_stable(sweep_scenario(base, 10.0, 100.0, 10.0, "none"), tau)
    assert analytic_stable(sweep_scenario(base, 1000.0, 100.0, 200.0, "own_command"), tau)


@pytest.fixture(scope="module")
def local_and_dask(base, tmp_path_factory):
    """The same tiny grid (robot 300 Hz is invalid: its runs must fail alone) on both backends."""
    from distributed import LocalCluster

    grid = dict(
        haptic_hz=[50.0, 1000.0],
        robot_hz=[100.0, 300.0],
        delay_ms=[0.0],
        fixes=["none", "own_command"],
        duration=1.0,
        progress=False,
    )
    local_dir, dask_dir = tmp_path_factory.mktemp("local"), tmp_path_factory.mktemp("dask")
    local = run_sweep(base, workers=2, out_dir=local_dir, **grid)
    with LocalCluster(
        n_workers=1, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address=None
    ) as cluster:
        dask = run_sweep(base, scheduler=cluster.scheduler_address, out_dir=dask_dir, **grid)
    return local, dask, local_dir, dask_dir


@pytest.mark.slow
def test_backends_give_identical_metrics(local_and_dask):
    """The process pool and a Dask LocalCluster give the same rows, in the same order, except wall time."""
    local, dask, _, _ = local_and_dask
    assert len(local["runs"]) == len(dask["runs"]) == 8
    for a, b in zip(local["runs"], dask["runs"]):
        assert [a[k] for k in ("haptic_hz", "robot_hz", "delay_ms", "fix")] == [
            b[k] for k in ("haptic_hz", "robot_hz", "delay_ms", "fix")
        ]
        assert {k: a[k] for k in METRICS} == {k: b[k] for k in METRICS}
    assert local["recommended_fix"] == dask["recommended_fix"]


@pytest.mark.slow
def test_failing_combination_is_recorded_and_others_survive(local_and_dask):
    """The invalid 300 Hz runs carry their ConfigurationError; every 100 Hz run succeeded with finite metrics."""
    local = local_and_dask[0]
    for row in local["runs"]:
        if row["robot_hz"] == 300.0:
            assert "ConfigurationError" in row["error"] and "robot.command_rate_hz" in row["error"]
            assert row["oscillation_index"] is None
        else:
            assert row["error"] == "" and np.isfinite(row["oscillation_index"]) and row["wall_s"] > 0


@pytest.mark.slow
def test_output_files_have_the_documented_shape(local_and_dask):
    """sweep.csv: a row per run, ROW_FIELDS header; sweep.json: recommended_fix and runs; a PNG per fix and delay,
    and the diagram model against the measured-feedback runs."""
    local, _, out, _ = local_and_dask
    with (out / "sweep.csv").open() as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 8 and tuple(rows[0]) == ROW_FIELDS
    data = json.loads((out / "sweep.json").read_text())
    assert data["recommended_fix"] in FIXES and len(data["runs"]) == 8
    assert all(set(ISSUE_FIELDS) <= set(run) for run in data["runs"])
    assert sorted(p.name for p in out.glob("*.png")) == [
        "diagram_model.png",
        "heatmap_none_delay0ms.png",
        "heatmap_own_command_delay0ms.png",
    ]


@pytest.mark.slow
def test_naive_wiring_vibrates_where_the_analysis_says_and_the_fix_does_not(local_and_dask):
    """At 1 kHz haptic vs 100 Hz robot the analysis and the simulation agree: none unstable, own_command calm."""
    runs = {(r["haptic_hz"], r["robot_hz"], r["fix"]): r for r in local_and_dask[0]["runs"]}
    naive, fixed = runs[(1000.0, 100.0, "none")], runs[(1000.0, 100.0, "own_command")]
    assert naive["analytic_stable"] is False and (naive["vibrating"] or naive["diverged"])
    assert fixed["analytic_stable"] is True and not fixed["vibrating"] and not fixed["diverged"]
    assert fixed["rms_tracking_error_m"] < 0.1 * naive["rms_tracking_error_m"]


def test_second_order_margin_closed_form_and_nyquist():
    """K_max = 2 omega without delay (Routh); with delay, |L(j w180)| = 1 at K_max where the phase is -180 degrees."""
    assert second_order_gain_margin(0.0, 25.0) == pytest.approx(50.0, rel=1e-9)
    for delay in (0.005, 0.05, 0.3):
        k = second_order_gain_margin(delay, 25.0)
        w = np.linspace(1e-3, 25.0, 200001)
        loop = k / (1j * w) * np.exp(-1j * w * delay) * 25.0**2 / (1j * w + 25.0) ** 2
        i = np.argmin(np.abs(np.unwrap(np.angle(loop)) + np.pi))  # the phase crossover
        assert abs(loop[i]) == pytest.approx(1.0, abs=1e-3)


@given(st.floats(1.0, 1000.0), st.floats(0.0, 0.5), st.floats(0.0, 0.5))
@settings(max_examples=50, deadline=None)
def test_second_order_boundary_falls_with_delay(robot_hz, delay_a, delay_b):
    """More dead time never raises the second-order boundary, and the boundary solves f_p = K_max(T(f_p))."""
    lo, hi = sorted((delay_a, delay_b))
    f_lo, f_hi = second_order_boundary_hz(robot_hz, lo), second_order_boundary_hz(robot_hz, hi)
    assert f_hi <= f_lo * (1 + 1e-9)
    margin = second_order_gain_margin(lo + 0.5 / robot_hz + 0.5 / f_lo)
    assert margin == pytest.approx(f_lo, rel=1e-6)


class _KillsWorker:
    """Unpickling this in a worker ends that process at once, as a C++ abort would."""

    def __reduce__(self):
        import os

        return (os._exit, (3,))


def test_dying_worker_fails_only_its_own_run():
    """A job whose worker process dies is recorded as failed; the other jobs still return their rows."""
    from drake_baxter.jobs.sweep_executor import map_jobs

    ok = dict(base=None, haptic_hz=100.0, robot_hz=100.0, delay_ms=0.0, fix="magic", duration_s=1.0, tau=0.1)
    rows = map_jobs(
        [ok, dict(ok, base=_KillsWorker(), fix="none"), dict(ok, haptic_hz=200.0)], workers=2, progress=False
    )
    assert [row["haptic_hz"] for row in rows] == [100.0, 100.0, 200.0]
    assert "worker process died" in rows[1]["error"]
    assert all("fix must be one of" in rows[i]["error"] for i in (0, 2))


# --- Issue 15: results that lie (family 8), the journal and resume (family 5), the scheduler (family 10).


def test_no_recommendation_without_a_calm_run():
    """Every run failed, vibrated or diverged: no fix is recommended (it used to name the diverging one)."""
    assert recommend_fix([_row("none", error="boom"), _row("own_command", error="boom")]) is None
    assert recommend_fix([_row("none", calm=False), dict(_row("own_command"), diverged=True)]) is None
    assert (
        recommend_fix([_row("none", calm=False), _row("own_command", error="boom"), _row("own_command")])
        == "own_command"
    )


@pytest.mark.slow
def test_a_sweep_whose_runs_all_fail_recommends_none_and_exits_non_zero(tmp_path, capsys):
    """The CLI says "none", writes null, and exits 1 when no run succeeded (robot 300 Hz never validates)."""
    from drake_baxter.cli import main

    out = tmp_path / "sweep"
    code = main(
        [
            "sweep",
            "--haptic-hz",
            "1000",
            "--robot-hz",
            "300",
            "--fix",
            "none,own_command",
            "--duration",
            "0.2",
            "--workers",
            "1",
            "--out",
            str(out),
        ]
    )
    assert code == 1
    assert "recommended fix: none" in capsys.readouterr().out
    data = json.loads((out / "sweep.json").read_text())
    assert data["recommended_fix"] is None and all(run["error"] for run in data["runs"])


def test_journal_keeps_finished_rows_and_skips_a_line_cut_by_a_kill(tmp_path):
    """Rows round-trip through runs.jsonl (a failed run's NaN as null and back); a half-written last line is ignored."""
    from drake_baxter.jobs.sweep_grid import nan_row
    from drake_baxter.jobs.sweep_journal import journal_append, journal_rows

    journal = tmp_path / "runs.jsonl"
    job = dict(haptic_hz=100.0, robot_hz=100.0, delay_ms=0.0, fix="none", servo_rad_s=25.0)
    measured = dict(
        oscillation_index=0.01,
        lag_s=0.02,
        rms_tracking_error_m=0.001,
        max_tracking_error_m=0.002,
        wall_s=1.5,
        sign_reversals_per_s=0.0,
        max_joint_speed_ratio=0.2,
        planner_hz=100.0,
    )
    journal_append(journal, dict(nan_row(job, ""), **measured))
    journal_append(journal, nan_row(dict(job, fix="own_command"), "ConfigurationError: boom"))
    with journal.open("a") as stream:
        stream.write('{"haptic_hz": 200.0, "robot_')  # the kill came here
    rows = journal_rows(journal)
    assert sorted(rows) == [(100.0, 100.0, 0.0, 25.0, "none"), (100.0, 100.0, 0.0, 25.0, "own_command")]
    assert rows[(100.0, 100.0, 0.0, 25.0, "none")]["oscillation_index"] == 0.01
    assert rows[(100.0, 100.0, 0.0, 25.0, "none")]["rms_tracking_error_m"] == 0.001
    assert math.isnan(rows[(100.0, 100.0, 0.0, 25.0, "own_command")]["rms_tracking_error_m"])


@pytest.mark.parametrize(
    "address, match",
    [
        ("", "must be an address"),
        ("nonsense", "is not an address"),
        ("tcp://127.0.0.1:0", "port 0"),
        ("tcp://127.0.0.1:1", "nothing answers at 127.0.0.1:1"),
        ("127.0.0.1:1", "nothing answers"),
    ],
)
def test_bad_or_closed_scheduler_addresses_fail_fast(address, match):
    """A closed or malformed Dask address is one ConfigurationError within seconds, not a 30 s traceback."""
    import time

    from drake_baxter.jobs.sweep_executor import check_scheduler

    start = time.perf_counter()
    with pytest.raises(ConfigurationError, match=match):
        check_scheduler(address)
    assert time.perf_counter() - start < 6.0


# --- Issue 14: the low-rate end and the servo axis.


def test_default_grid_reaches_down_to_the_thesis_remedy(base):
    """The default grid (the CLI's defaults) has the 10 and 20 Hz Omni, and every cell of it validates."""
    import argparse

    from drake_baxter.jobs.sweep import add_arguments
    from drake_baxter.jobs.sweep_grid import DEFAULT_GRID

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--out", "x"])
    assert args.haptic_hz[:2] == [10.0, 20.0] and tuple(args.haptic_hz) == DEFAULT_GRID["haptic_hz"]
    assert tuple(args.robot_hz) == DEFAULT_GRID["robot_hz"] and tuple(args.delay_ms) == DEFAULT_GRID["delay_ms"]
    assert args.servo_rad_s is None
    for h in DEFAULT_GRID["haptic_hz"]:
        for r in DEFAULT_GRID["robot_hz"]:
            for d in DEFAULT_GRID["delay_ms"]:
                for fix in FIXES:
                    sweep_scenario(base, h, r, d, fix)


def test_servo_axis_sets_the_scenario_field(base):
    """--servo-rad-s 10,25,50 parses to bandwidths; each sweep scenario carries its own, named in the run."""
    import argparse

    from drake_baxter.jobs.sweep import add_arguments

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    assert parser.parse_args(["--out", "x", "--servo-rad-s", "10,25,50"]).servo_rad_s == [10.0, 25.0, 50.0]
    s = sweep_scenario(base, 20.0, 100.0, 10.0, "none", servo_rad_s=50.0)
    assert s.robot.servo_bandwidth_rad_s == 50.0 and "_w50_" in s.name
    assert sweep_scenario(base, 20.0, 100.0, 10.0, "none").robot.servo_bandwidth_rad_s == 25.0


@pytest.mark.parametrize(
    "servo, match",
    [
        ([4.0], r"\[5, 100\]"),
        ([101.0], "servo_rad_s"),
        ([float("nan")], "servo_rad_s"),
        ([25.0, 25.0], "duplicates"),
        ([], "servo_rad_s"),
        (["fast"], "servo_rad_s"),
    ],
)
def test_bad_servo_axis_fails_before_running(base, tmp_path, servo, match):
    """A bandwidth outside [5, 100] rad/s, non-finite, duplicated or not a number fails before any run."""
    with pytest.raises(ConfigurationError, match=match):
        run_sweep(base, [50.0], [100.0], [0.0], ["none"], 1.0, out_dir=tmp_path, progress=False, servo_rad_s=servo)
    assert not (tmp_path / "sweep.csv").exists()


def test_cli_rejects_a_malformed_servo_list(capsys):
    """--servo-rad-s with text is an argparse error (exit 2, one line), not a traceback."""
    from drake_baxter.cli import main

    with pytest.raises(SystemExit) as stop:
        main(["sweep", "--servo-rad-s", "ten", "--out", "x"])
    assert stop.value.code == 2 and "comma-separated numbers" in capsys.readouterr().err


@pytest.mark.slow
def test_servo_axis_sweep_writes_a_map_per_servo(base, tmp_path):
    """A 2-servo x 2-fix grid at the thesis's 20 Hz remedy: the measured wiring is lost at both servos (the
    diagram model predicts it), own_command is calm at both; one heatmap per servo, a recommendation per servo."""
    result = run_sweep(
        base,
        [20.0],
        [100.0],
        [10.0],
        ["none", "own_command"],
        3.0,
        workers=2,
        out_dir=tmp_path,
        progress=False,
        servo_rad_s=[10.0, 50.0],
    )
    runs = {(r["servo_rad_s"], r["fix"]): r for r in result["runs"]}
    for w in (10.0, 50.0):
        assert not runs[(w, "none")]["error"] and not runs[(w, "own_command")]["error"], runs
        assert runs[(w, "none")]["diverged"] and runs[(w, "none")]["diagram_stable"] is False
        calm = runs[(w, "own_command")]
        assert not calm["diverged"] and not calm["vibrating"] and calm["diagram_stable"] is True
    assert result["recommended_fix_by_servo"] == {"10": "own_command", "50": "own_command"}
    assert set(result["servo_lag_s_by_servo"]) == {"10", "50"}
    assert sorted(p.name for p in tmp_path.glob("heatmap_*.png")) == [
        f"heatmap_{fix}_delay10ms_servo{w}.png" for fix in ("none", "own_command") for w in (10, 50)
    ]
    assert (tmp_path / "diagram_model.png").stat().st_size > 0
