"""The user study (thesis 6.2, 6.3): protocol, counterbalancing, participant records, report."""

import copy
import itertools
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy import stats

from drake_baxter.analysis.statistics import mean_and_standard_error, one_way_anova, student_t_test, welch_t_test
from drake_baxter.cli import main
from drake_baxter.errors import ConfigurationError, OutputError
from drake_baxter.jobs.study import run_participant
from drake_baxter.jobs.study_protocol import (
    DEFAULT_PROTOCOL,
    condition_order,
    latin_square,
    load_protocol,
    participant_plan,
)
from drake_baxter.jobs.study_records import Study, check_record
from drake_baxter.jobs.study_report import THESIS, results_markdown, study_summary
from drake_baxter.tasks.catalog import TASKS

ROOT = str(Path(__file__).resolve().parents[1])
#: The record fields the report does not read, for records built by hand.
_RECORD_REST = {
    "study": "thesis_ch6",
    "hours": None,
    "seed": None,
    "created": "t",
    "updated": "t",
    "training": {"planned_min": 40.0, "done_min": 40.0},
    "plan": [],
    "current": None,
}

SMALL = """
name: small
tasks: [grip-a-bottle]
conditions: [{name: a, configuration: recommended}, {name: b, configuration: thesis_wiring}]
design: within
timeout_s: 60
survey: [{name: ease_of_use, text: "easy?", low: 1, high: 10}]
"""


# --------------------------------------------------------------------------- the protocol


def test_the_default_protocol_is_the_thesis_s():
    """diagrams/studies/thesis.yaml: the four tasks in the thesis's order, 40 min training, table 6.1's survey."""
    protocol = load_protocol(DEFAULT_PROTOCOL)
    assert protocol.tasks == list(TASKS)  # the catalog lists them in the thesis's order
    assert protocol.training.inexperienced_minutes == 40.0 and protocol.training.experienced_above_hours == 4.0
    assert [q.name for q in protocol.survey] == [
        "ease_of_use",
        "ease_of_learning",
        "interface",
        "frustration",
        "force_feedback",
        "ir_sensor",
        "arm_cameras",
        "head_camera",
    ]
    assert all((q.low, q.high) == (1, 10) for q in [*protocol.survey, protocol.difficulty])
    assert [c.name for c in protocol.conditions] == ["recommended"] and protocol.design == "within"


@pytest.mark.parametrize(
    "text, named",
    [
        ("tasks: [grip-a-bottle, fly-to-the-moon]", "tasks[1]: unknown task 'fly-to-the-moon'"),
        (
            "tasks: [grip-a-bottle]\nconditions: [{name: a, configuration: warp}]",
            "conditions[0].configuration: unknown configuration 'warp'",
        ),
        ("tasks: [grip-a-bottle]\nconditions: [{name: a}, {name: a}]", "two conditions are named alike"),
        ("tasks: [grip-a-bottle]\ndesign: sideways", "design 'sideways'"),
        ("tasks: [grip-a-bottle]\nsurvey: [{name: x, low: 5, high: 5}]", "survey[0]: the scale 5 to 5"),
        ("tasks: [grip-a-bottle]\ncolour: red", "unknown field 'colour'"),
        ("tasks: [grip-a-bottle\n", "malformed protocol <string>:2:1"),
        (
            "tasks: [grip-a-bottle]\nconditions: [{name: a, scenario_text: '{omni: {rate_hz: -1}}'}]",
            "conditions[0].scenario_text: invalid scenario",
        ),
        ("tasks: []", "at least one task"),
    ],
)
def test_bad_protocols_are_refused_by_name(text, named):
    """A protocol naming an unknown task, configuration or field, or malformed, is one error naming it."""
    with pytest.raises(ConfigurationError, match="protocol") as caught:
        load_protocol(data=text)
    assert named in str(caught.value) and "\n" not in str(caught.value)


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 12))
def test_the_latin_square_is_balanced(count):
    """Each condition once per position in each square; each ordered pair adjacent equally often (Williams)."""
    rows = latin_square(count)
    squares = [rows] if count % 2 == 0 else [rows[:count], rows[count:]]
    for square in squares:
        assert all(sorted(row) == list(range(count)) for row in square)
        assert all(sorted(column) == list(range(count)) for column in zip(*square))
    adjacent = {pair: 0 for pair in itertools.permutations(range(count), 2)}
    for row in rows:
        for pair in zip(row, row[1:]):
            adjacent[pair] += 1
    assert len(set(adjacent.values())) <= 1  # every ordered pair equally often (once even, twice odd)


def test_orders_are_assigned_from_the_participant_s_number():
    """Within: participant n gets row n mod rows, all tasks per condition block; between: condition n mod k."""
    protocol = load_protocol(data=SMALL)
    assert condition_order(protocol, 0) == ["a", "b"] and condition_order(protocol, 1) == ["b", "a"]
    assert condition_order(protocol, 2) == ["a", "b"]
    assert participant_plan(protocol, 1) == [
        {"condition": "b", "task": "grip-a-bottle"},
        {"condition": "a", "task": "grip-a-bottle"},
    ]
    between = load_protocol(data=SMALL.replace("design: within", "design: between"))
    assert [condition_order(between, n) for n in range(3)] == [["a"], ["b"], ["a"]]


# --------------------------------------------------------------------------- records


def _study(tmp_path, text=SMALL):
    protocol = tmp_path / "protocol_source.yaml"
    protocol.write_text(text)
    return Study.make(tmp_path / "study", protocol)


def _fake_task(calls, fail_at=None):
    """A stand-in for the simulated operator: writes a task.json into the run folder, records the call."""

    def do_task(upcoming):
        calls.append(upcoming["index"])
        if upcoming["index"] == fail_at:
            raise RuntimeError("the operator's machine went down")
        upcoming["run"].mkdir(parents=True, exist_ok=True)
        (upcoming["run"] / "task.json").write_text(json.dumps({"task": upcoming["task"]}))
        return {
            "success": True,
            "completion_time_s": 40.0 + upcoming["index"],
            "collisions": 1,
            "failures": 0,
            "gave_up": False,
        }

    return do_task


def test_a_participant_s_record_follows_the_schema_and_refuses_bad_input(tmp_path):
    """Enrolment writes a schema-valid record; a used id, a name-like id, scores outside 1-10 are refused by name."""
    study = _study(tmp_path)
    with study.enrol("P01", "inexperienced") as session:
        check_record(session.record)
        assert session.record["training"]["planned_min"] == 40.0  # the protocol's default training
        session.start_task()
        session.end_task({"success": True, "completion_time_s": 12.5, "collisions": 0, "failures": 0})
        for bad in (0, 11, 5.5, True, "7"):
            with pytest.raises(ConfigurationError, match="from 1 to 10"):
                session.score(0, bad)
        session.score(0, 10)
        with pytest.raises(ConfigurationError, match="unknown survey question 'mood'"):
            session.answer_survey({"mood": 3})
        with pytest.raises(ConfigurationError, match="survey answer ease_of_use 12"):
            session.answer_survey({"ease_of_use": 12})
    with pytest.raises(ConfigurationError, match="'P01' is already used"):
        study.enrol("P01", "experienced")
    with pytest.raises(ConfigurationError, match="never a name"):
        study.enrol("Jane Doe", "experienced")
    with pytest.raises(ConfigurationError, match="experience 'expert'"):
        study.enrol("P02", "expert")
    with pytest.raises(ConfigurationError, match="more than 4 h as experienced"):
        study.enrol("P02", "inexperienced", hours=10.0)
    record = json.loads(study.record_path("P01").read_text())
    assert record["tasks"][0]["difficulty"] == 10 and record["complete"] is False  # a task and the survey left
    bad = copy.deepcopy(record)
    bad["tasks"][0]["collisions"] = -1
    with pytest.raises(ConfigurationError, match=r"tasks\[0\]\.collisions: must be >= 0"):
        check_record(bad)


def test_one_session_per_participant_at_a_time(tmp_path):
    """A second session of a participant is refused while the first holds its lock."""
    study = _study(tmp_path)
    with study.enrol("P01", "experienced"):
        with pytest.raises(OutputError, match="another session of this participant"):
            study.resume("P01")
    study.resume("P01").close()  # the lock went with the first session


def test_a_participant_stopped_mid_task_keeps_the_finished_tasks_and_resumes(tmp_path):
    """An exception in task 2 keeps task 1 and marks task 2 started; the resumed session does only task 2."""
    study = _study(tmp_path)
    calls = []
    with study.enrol("P01", "experienced", simulated=True) as session:
        with pytest.raises(RuntimeError):
            run_participant(session, _fake_task(calls, fail_at=1), say=lambda line: None)
    record = json.loads(study.record_path("P01").read_text())
    assert [t["index"] for t in record["tasks"]] == [0] and record["current"]["index"] == 1
    assert (study.path / record["tasks"][0]["run"] / "task.json").is_file()
    with study.resume("P01") as session:
        assert run_participant(session, _fake_task(calls), say=lambda line: None) == 1
    assert calls == [0, 1, 1]
    record = json.loads(study.record_path("P01").read_text())
    assert [t["index"] for t in record["tasks"]] == [0, 1] and record["complete"] and record["current"] is None
    with pytest.raises(ConfigurationError, match="already used"):
        study.resume("P01")


_KILLED = """
import json, os, signal, sys
from drake_baxter.jobs.study import run_participant
from drake_baxter.jobs.study_records import Study

def do_task(upcoming):
    if upcoming["index"] == 1:
        os.kill(os.getpid(), signal.SIGKILL)  # mid-task: no handler, no clean-up
    upcoming["run"].mkdir(parents=True, exist_ok=True)
    return {"success": True, "completion_time_s": 33.0, "collisions": 2, "failures": 1, "gave_up": False}

with Study(sys.argv[1]).enrol("P07", "inexperienced", simulated=True, seed=3) as session:
    run_participant(session, do_task, say=lambda line: None)
"""


def test_a_participant_killed_by_sigkill_keeps_the_finished_tasks_and_resumes(tmp_path):
    """SIGKILL during task 2: the record on disk holds task 1 whole and task 2 as started; resuming does task 2."""
    study = _study(tmp_path)
    done = subprocess.run(
        [sys.executable, "-c", _KILLED, str(study.path)],
        env={**os.environ, "PYTHONPATH": ROOT},
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == -signal.SIGKILL, done.stderr
    record = check_record(json.loads(study.record_path("P07").read_text()))
    assert len(record["tasks"]) == 1 and record["tasks"][0]["collisions"] == 2 and record["current"]["index"] == 1
    calls = []
    with study.resume("P07") as session:  # the dead process's lock died with it
        run_participant(session, _fake_task(calls), say=lambda line: None)
    assert calls == [1] and json.loads(study.record_path("P07").read_text())["complete"]


# --------------------------------------------------------------------------- the report's statistics


_samples = st.lists(st.floats(0.0, 1000.0, allow_nan=False), min_size=2, max_size=25)


@settings(max_examples=60, deadline=None)
@given(_samples, _samples, _samples)
def test_the_statistics_equal_scipy_s(a, b, c):
    """Welch's and Student's t-tests, one-way ANOVA and the standard error equal scipy.stats' on the same numbers."""
    assume(min(np.ptp(a), np.ptp(b), np.ptp(c)) > 1e-3)
    for ours, equal_var in ((welch_t_test, False), (student_t_test, True)):
        theirs = stats.ttest_ind(a, b, equal_var=equal_var)
        assert ours(a, b)["t"] == pytest.approx(theirs.statistic, rel=1e-9, abs=1e-9)
        assert ours(a, b)["p"] == pytest.approx(theirs.pvalue, rel=1e-7, abs=1e-12)
    theirs = stats.f_oneway(a, b, c).pvalue
    if np.isfinite(theirs):
        assert one_way_anova(a, b, c)["p"] == pytest.approx(theirs, rel=1e-7, abs=1e-12)
    else:  # SciPy's between-group sum rounds below zero when the means are equal: ours is F = 0, p = 1
        assert np.mean(a) == pytest.approx(np.mean(b)) == pytest.approx(np.mean(c))
        assert one_way_anova(a, b, c)["p"] == pytest.approx(1.0)
    assert mean_and_standard_error(a)["se"] == pytest.approx(stats.sem(a), rel=1e-9, abs=1e-12)


def _record(participant, number, experience, tasks, survey=None, condition="recommended"):
    """A participant record with ``tasks``: [(task, success, time, collisions, failures, difficulty)]."""
    entries = [
        {
            "index": i,
            "condition": condition,
            "task": task,
            "started": "t",
            "ended": "t",
            "success": ok,
            "completion_time_s": time if ok else None,
            "collisions": coll,
            "failures": fail,
            "gave_up": False,
            "difficulty": difficulty,
            "run": None,
            "error": None,
        }
        for i, (task, ok, time, coll, fail, difficulty) in enumerate(tasks)
    ]
    return {
        "schema": "drake-baxter/study-participant/1",
        "participant": participant,
        "number": number,
        "experience": experience,
        "simulated": False,
        "tasks": entries,
        "survey": survey or {},
        "complete": True,
    }


def test_the_report_s_statistics_equal_scipy_s_on_the_records(tmp_path):
    """Means, standard errors, the t-tests between tests and the ANOVA by experience equal SciPy's on the records'
    numbers."""
    protocol = load_protocol(DEFAULT_PROTOCOL)
    rng = np.random.default_rng(27)
    records, values = [], {}
    for n in range(12):
        experience = "experienced" if n < 5 else "inexperienced"
        tasks = []
        for task in protocol.tasks:
            row = (
                task,
                bool(rng.random() > 0.15),
                float(rng.normal(400, 80)),
                int(rng.integers(0, 5)),
                int(rng.integers(0, 3)),
                int(rng.integers(1, 11)),
            )
            tasks.append(row)
            values.setdefault(task, []).append((experience, *row[1:]))
        survey = {q.name: int(rng.integers(1, 11)) for q in protocol.survey}
        records.append(check_record({**_record(f"P{n}", n, experience, tasks, survey), **_RECORD_REST}))
    summary = study_summary(protocol, records)
    per_task = summary["conditions"]["recommended"]["tasks"]
    times = {task: [v[2] for v in rows if v[1]] for task, rows in values.items()}
    for task, rows in values.items():
        assert per_task[task]["time"]["mean"] == pytest.approx(np.mean(times[task]))
        assert per_task[task]["time"]["se"] == pytest.approx(stats.sem(times[task]))
        for measure, column in (("collisions", 3), ("failures", 4)):
            groups = [[v[column] for v in rows if v[0] == level] for level in ("experienced", "inexperienced")]
            assert per_task[task]["anova_experience"][measure]["p"] == pytest.approx(stats.f_oneway(*groups).pvalue)
    for test in summary["conditions"]["recommended"]["between_tasks"]:
        if test["measure"] == "time":
            a, b = (times[task] for task in test["tasks"])
            assert test["welch"]["p"] == pytest.approx(stats.ttest_ind(a, b, equal_var=False).pvalue)
            assert test["student"]["p"] == pytest.approx(stats.ttest_ind(a, b).pvalue)
    ease = [r["survey"]["ease_of_use"] for r in records]
    assert summary["survey"]["ease_of_use"]["mean"] == pytest.approx(np.mean(ease))
    assert summary["survey"]["ease_of_use"]["se"] == pytest.approx(stats.sem(ease))


def _exact(mean, sd, n):
    """n values with exactly this sample mean and standard deviation (ddof 1)."""
    z = stats.norm.ppf((np.arange(n) + 0.5) / n)
    z = (z - z.mean()) / z.std(ddof=1)
    return mean + sd * z


def test_the_thesis_s_p_values_come_back_from_data_with_its_means(tmp_path):
    """Data with the thesis's means (6.3) and the spread each p implies give its p back through the report.

    Chapter 6 prints means but no standard errors (those are in figures 6.10-6.15, images): each pair's
    common standard deviation is inferred from its p (n = 22 each, equal spreads; Student's t with 42
    degrees of freedom), so this checks the report runs the test the thesis's numbers fit, not the thesis.
    The failures' overall mean 1.14 is checked from its groups' 0.5 (8) and 1.5 (14) independently."""
    tasks = list(TASKS)
    thesis = THESIS
    implied = {}
    columns = {task: {"time": None, "difficulty": None} for task in tasks}
    for pair, published in thesis["t_tests"].items():
        for measure, means in (("time", thesis["time_s"]), ("difficulty", thesis["difficulty"])):
            m1, m2 = means[pair[0]], means[pair[1]]
            sd = abs(m2 - m1) / (stats.t.isf(published[measure] / 2, 42) * np.sqrt(2 / 22))
            implied[(pair, measure)] = sd
            columns[pair[0]][measure], columns[pair[1]][measure] = _exact(m1, sd, 22), _exact(m2, sd, 22)
    # Failures in the last test: 0.5 for the 8 experienced, 1.5 for the 14 others, ANOVA p = 0.0966.
    pooled = 1.0 / (stats.t.isf(0.0966 / 2, 20) * np.sqrt(1 / 8 + 1 / 14))
    failures = np.concatenate([_exact(0.5, pooled, 8), _exact(1.5, pooled, 14)])
    assert round(failures.mean(), 2) == thesis["failures"]["all"]  # 25 / 22 = 1.136: the text agrees with itself
    records = []
    for n in range(22):
        rows = [
            (
                task,
                True,
                columns[task]["time"][n],
                0,
                failures[n] if task == tasks[-1] else 0,
                columns[task]["difficulty"][n],
            )
            for task in tasks
        ]
        records.append(_record(f"P{n}", n, "experienced" if n < 8 else "inexperienced", rows))
    summary = study_summary(load_protocol(DEFAULT_PROTOCOL), records)
    condition = summary["conditions"]["recommended"]
    for test in condition["between_tasks"]:
        if test["measure"] in ("time", "difficulty"):
            for kind in ("welch", "student"):  # equal n and spreads: the two tests agree
                assert test[kind]["p"] == pytest.approx(test["thesis_p"], rel=1e-6), (test, kind)
    anova = condition["tasks"][tasks[-1]]["anova_experience"]["failures"]
    assert anova["p"] == pytest.approx(0.0966, rel=1e-6)
    for task in tasks:
        assert condition["tasks"][task]["time"]["mean"] == pytest.approx(thesis["time_s"][task])
    # The spreads the published p-values imply (docs/study.md): about 125 s and 2 points on the 1-10 scale.
    assert all(100 < implied[key] < 150 for key in implied if key[1] == "time")
    assert all(1.5 < implied[key] < 2.5 for key in implied if key[1] == "difficulty")


# --------------------------------------------------------------------------- end to end


SHORT = """
name: short
tasks: [grip-a-bottle]
conditions: [{name: recommended, configuration: recommended}]
timeout_s: 6
survey: [{name: ease_of_use, text: "easy?", low: 1, high: 10}]
"""


@pytest.mark.slow
def test_study_run_simulated_then_report_end_to_end(tmp_path, capsys):
    """`study run --simulated` fills a simulated participant's record and run folder; `study report` tabulates it."""
    (tmp_path / "short.yaml").write_text(SHORT)
    folder = tmp_path / "study"
    assert main(["study", "run", "--study", str(folder), "--participant", "P01", "--experience", "experienced"]) == 2
    assert "a live participant gives it in the page's form" in capsys.readouterr().err
    assert not folder.exists()  # refused before anything was made
    assert (
        main(
            [
                "study",
                "run",
                "--study",
                str(folder),
                "--participant",
                "S01",
                "--simulated",
                "--seed",
                "4",
                "--experience",
                "experienced",
                "--protocol",
                str(tmp_path / "short.yaml"),
            ]
        )
        == 0
    )
    record = check_record(json.loads((folder / "participants" / "S01.json").read_text()))
    assert (
        record["simulated"] and record["seed"] == 4 and record["complete"] and record["survey"] == {"ease_of_use": None}
    )
    task = record["tasks"][0]
    report = json.loads((folder / task["run"] / "task.json").read_text())  # the run, kept to replay and re-score
    assert (folder / task["run"] / "log.npz").is_file() and report["seed"] == 4
    assert task["success"] == report["success"] and task["collisions"] == report["collisions"]
    assert main(["study", "run", "--study", str(folder), "--participant", "S01", "--simulated"]) == 2
    assert "'S01' is already used" in capsys.readouterr().err
    assert main(["study", "report", "--study", str(folder)]) == 0
    results = (folder / "report" / "results.md").read_text()
    assert "| grip-a-bottle | 1 |" in results and "simulated operator, not people" in results
    assert all(
        (folder / "report" / f"fig6_{k}.png").stat().st_size > 1000
        for k in (
            "10_time",
            "11_difficulty",
            "12_time_by_experience",
            "13_collisions",
            "14_collisions_by_experience",
            "15_failures",
        )
    )


def test_the_report_compares_conditions_when_the_protocol_has_several():
    """With two conditions the report has each condition's tables and an ANOVA and Welch test of time between them."""
    protocol = load_protocol(data=SMALL)
    records = [
        _record(
            f"P{n}",
            n,
            "experienced" if n % 2 else "inexperienced",
            [("grip-a-bottle", True, 40.0 + n + 10 * (c == "b"), 0, 0, None)],
            condition=c,
        )
        for n in range(6)
        for c in ("a", "b")
    ]
    summary = study_summary(protocol, records)
    assert set(summary["conditions"]) == {"a", "b"}
    times = {c: [40.0 + n + 10 * (c == "b") for n in range(6)] for c in ("a", "b")}
    tests = summary["between_conditions"]["grip-a-bottle"]
    assert tests["time_welch"]["p"] == pytest.approx(stats.ttest_ind(times["a"], times["b"], equal_var=False).pvalue)
    assert tests["time_anova"]["p"] == pytest.approx(stats.f_oneway(times["a"], times["b"]).pvalue)
    assert summary["conditions"]["b"]["tasks"]["grip-a-bottle"]["time"]["mean"] == pytest.approx(52.5)


def test_the_report_labels_the_protocols_training_as_ours_and_the_thesiss_as_the_thesiss():
    """A protocol training 7 min: results.md says so, beside the thesis's 14 people trained 40 min (6.3)."""
    protocol = load_protocol(data=SMALL + "training: {experienced_above_hours: 4.0, inexperienced_minutes: 7.0}\n")
    records = [_record("P0", 0, "inexperienced", [("grip-a-bottle", True, 40.0, 0, 0, None)], condition="a")]
    first = results_markdown(protocol, study_summary(protocol, records)).splitlines()[2]
    assert "this protocol trains the inexperienced 7 min" in first
    assert "The thesis's: 22 people (8 experienced, 14 trained 40 min)" in first


def test_a_study_keeps_its_protocol_and_a_non_study_folder_is_refused(tmp_path, capsys):
    """Another --protocol for an existing study, a folder that is no study, or a non-empty one are one-line errors."""
    study = _study(tmp_path)
    other = tmp_path / "other.yaml"
    other.write_text("tasks: [grip-a-bottle-obstacles]\n")
    with pytest.raises(ConfigurationError, match="keeps the protocol it began with"):
        Study.make(study.path, other)
    (tmp_path / "busy").mkdir()
    (tmp_path / "busy" / "notes.txt").write_text("mine")
    with pytest.raises(OutputError, match="is not a study folder"):
        Study.make(tmp_path / "busy")
    assert main(["study", "report", "--study", str(tmp_path / "busy")]) == 2
    assert "not a study folder (no protocol.yaml)" in capsys.readouterr().err
