"""A study's report from its participants' records: table 6.1, figures 6.10 to 6.15, and the thesis's
statistics (t-tests between tests, one-way ANOVA by experience, standard errors of the mean) beside
the thesis's published values (section 6.3), per condition.

The statistics are drake_baxter/analysis/statistics.py's (tested against scipy.stats). The thesis does
not say which t-test it ran; both Welch's and Student's are reported. A completion time counts only for
a task the participant finished; collisions and failures count for every task.
"""

from __future__ import annotations

import math
from pathlib import Path

from drake_baxter.analysis.statistics import mean_and_standard_error, one_way_anova, student_t_test, welch_t_test
from drake_baxter.errors import ConfigurationError
from drake_baxter.jobs.plots import plt
from drake_baxter.jobs.study_protocol import EXPERIENCE
from drake_baxter.outputs import write_json, write_text

__all__ = ["THESIS", "rows_of", "study_summary", "write_report"]

_TASKS = ("grip-a-bottle", "grip-a-bottle-obstacles", "open-a-cabinet", "place-a-basket-on-bookshelf")
#: The thesis's published results (section 6.3 and table 6.1), by our task and question names.
THESIS = {
    "participants": 22,
    "experienced": 8,
    "inexperienced": 14,
    "training_min": 40.0,  # the inexperienced's training before the tests (6.3)
    # Figure 6.10 (text): mean completion time [s].
    "time_s": dict(zip(_TASKS, (331.33, 372.83, 460.65, 503.17))),
    # Figure 6.11 (text): mean difficulty; table 6.1's difficulty row prints 6.86 and 5.05 for the two
    # grip-a-bottle tests (the first repeats "easy to use", the second the text's obstacle value).
    "difficulty": dict(zip(_TASKS, (3.82, 5.05, 6.64, 7.5))),
    "difficulty_table": dict(zip(_TASKS, (5.05, 6.86, 6.64, 7.5))),
    # Table 6.1 as the text gives it; where the table differs (interface 7.55, force feedback 6.22) both.
    "survey": {
        "ease_of_use": 6.86,
        "ease_of_learning": 7.68,
        "interface": 7.54,
        "frustration": 4.64,
        "force_feedback": 6.23,
        "ir_sensor": 6.95,
        "arm_cameras": 9.27,
        "head_camera": 9.14,
    },
    "survey_table": {"interface": 7.55, "force_feedback": 6.22},
    # t-test p-values between tests: (time, difficulty, collisions).
    "t_tests": {
        ("grip-a-bottle", "grip-a-bottle-obstacles"): {"time": 0.2925, "difficulty": 0.0348, "collisions": 0.3574},
        ("open-a-cabinet", "place-a-basket-on-bookshelf"): {"time": 0.2521, "difficulty": 0.1674, "collisions": 0.6048},
    },
    # One-way ANOVA by experience, per test.
    "anova_experience": {
        "time": dict(zip(_TASKS, (0.008, 0.0037, 0.1358, 0.0278))),
        "collisions": dict(zip(_TASKS, (0.2102, 0.4255, 0.2825, 0.0095))),
        "failures": {"place-a-basket-on-bookshelf": 0.0966},
    },
    # Figure 6.15: failures before success in the last test, per user (all, experienced, inexperienced).
    "failures": {"all": 1.14, "experienced": 0.5, "inexperienced": 1.5},
}
_MEASURES = ("time", "collisions", "failures", "difficulty")


def rows_of(records: list[dict]) -> list[dict]:
    """One row per finished task of every record: participant, experience, simulated, condition, task and
    the measures (time: the completion time of a finished task, else None)."""
    return [
        {
            "participant": record["participant"],
            "experience": record["experience"],
            "simulated": record["simulated"],
            "condition": entry["condition"],
            "task": entry["task"],
            "success": entry["success"],
            "time": entry["completion_time_s"] if entry["success"] else None,
            "collisions": entry["collisions"],
            "failures": entry["failures"],
            "difficulty": entry["difficulty"],
        }
        for record in records
        for entry in record["tasks"]
    ]


def _values(rows, measure: str) -> list[float]:
    return [float(row[measure]) for row in rows if row[measure] is not None]


def _tested(test, *samples) -> dict:
    """The test's result, or {"p": None, "why"} where a sample is too small (fewer than two values)."""
    try:
        return test(*samples)
    except ConfigurationError as why:
        return {"p": None, "why": str(why)}


def _task_summary(rows: list[dict]) -> dict:
    by_experience = {level: [r for r in rows if r["experience"] == level] for level in EXPERIENCE}
    return {
        "n": len(rows),
        "successes": sum(r["success"] for r in rows),
        **{m: mean_and_standard_error(_values(rows, m)) for m in _MEASURES},
        "by_experience": {
            level: {m: mean_and_standard_error(_values(group, m)) for m in _MEASURES}
            for level, group in by_experience.items()
        },
        "anova_experience": {
            m: _tested(one_way_anova, *(_values(group, m) for group in by_experience.values()))
            for m in ("time", "collisions", "failures")
        },
    }


def _between_tasks(rows: list[dict], tasks: list[str]) -> list[dict]:
    """The thesis's t-tests between tests (its pairs, where the protocol has both tasks), per measure."""
    tests = []
    for pair, thesis in THESIS["t_tests"].items():
        if not set(pair) <= set(tasks):
            continue
        for measure in ("time", "difficulty", "collisions"):
            a, b = (_values([r for r in rows if r["task"] == task], measure) for task in pair)
            tests.append(
                {
                    "tasks": list(pair),
                    "measure": measure,
                    "welch": _tested(welch_t_test, a, b),
                    "student": _tested(student_t_test, a, b),
                    "thesis_p": thesis[measure],
                }
            )
    return tests


def study_summary(protocol, records: list[dict]) -> dict:
    """Everything the report shows, from the records (JSON-ready)."""
    rows = rows_of(records)
    conditions = [c.name for c in protocol.conditions]
    per_condition = {}
    for condition in conditions:
        mine = [r for r in rows if r["condition"] == condition]
        per_condition[condition] = {
            "tasks": {task: _task_summary([r for r in mine if r["task"] == task]) for task in protocol.tasks},
            "between_tasks": _between_tasks(mine, protocol.tasks),
        }
    between_conditions = {}
    if len(conditions) > 1:
        for task in protocol.tasks:
            samples = [
                _values([r for r in rows if r["task"] == task and r["condition"] == c], "time") for c in conditions
            ]
            between_conditions[task] = {
                "time_anova": _tested(one_way_anova, *samples),
                "time_welch": _tested(welch_t_test, *samples[:2]) if len(samples) == 2 else None,
            }
    survey = {q.name: mean_and_standard_error([r["survey"].get(q.name) for r in records]) for q in protocol.survey}
    return {
        "study": protocol.name,
        "participants": len(records),
        "simulated": sum(r["simulated"] for r in records),
        "experience": {level: sum(r["experience"] == level for r in records) for level in EXPERIENCE},
        "complete": sum(r["complete"] for r in records),
        "conditions": per_condition,
        "between_conditions": between_conditions,
        "survey": survey,
        "thesis": _thesis_json(),
    }


def _thesis_json() -> dict:
    return {**THESIS, "t_tests": [{"tasks": list(pair), **p} for pair, p in THESIS["t_tests"].items()]}


# --------------------------------------------------------------------------- results.md


def _num(value, digits: int = 2) -> str:
    return "n/a" if value is None or (isinstance(value, float) and not math.isfinite(value)) else f"{value:.{digits}f}"


def _stat(stat: dict, digits: int = 2) -> str:
    if stat["mean"] is None:
        return "n/a (n = 0)"
    se = f" +- {stat['se']:.{digits}f}" if stat["se"] is not None else ""
    return f"{stat['mean']:.{digits}f}{se} (n = {stat['n']})"


def _p(test: dict | None) -> str:
    return "n/a" if not test or test.get("p") is None else f"{test['p']:.4f}"


def results_markdown(protocol, summary: dict) -> str:
    """results.md."""
    n, simulated = summary["participants"], summary["simulated"]
    lines = [
        f"# Study {summary['study']}: the thesis's chapter 6 analysis from the records",
        "",
        f"Participants: {n} ({summary['experience']['experienced']} experienced, "
        f"{summary['experience']['inexperienced']} inexperienced; {summary['complete']} complete); this "
        f"protocol trains the inexperienced {protocol.training.inexperienced_minutes:g} min. The thesis's: "
        f"{THESIS['participants']} people ({THESIS['experienced']} experienced, {THESIS['inexperienced']} "
        f"trained {THESIS['training_min']:g} min).",
        "",
    ]
    if simulated:
        lines += [
            f"**{simulated} of the {n} participants are the simulated operator, not people** "
            "(drake_baxter/devices/operator_mind.py; its experience is a label only, the same operator "
            "does the tasks either way): their survey answers and difficulty scores are empty.",
            "",
        ]
    lines += [
        "Means +- standard error of the mean (s / sqrt(n)), n the values behind each; a completion time "
        "counts only for a finished task. Our tests: drake_baxter/analysis/statistics.py (checked against "
        "scipy.stats). The thesis does not say which t-test it ran: Welch's and Student's are both given.",
        "",
        "## Table 6.1: the survey (1 to 10)",
        "",
        "| question | ours | thesis (text) | thesis (table 6.1) |",
        "|---|---|---|---|",
    ]
    for q in protocol.survey:
        thesis = THESIS["survey"].get(q.name)
        table = THESIS["survey_table"].get(q.name, thesis)
        lines.append(f"| {q.name} | {_stat(summary['survey'][q.name])} | {_num(thesis)} | {_num(table)} |")
    for condition, data in summary["conditions"].items():
        for task, stats in data["tasks"].items():
            lines.append(
                f"| difficulty of {task} ({condition}) | {_stat(stats['difficulty'])} | "
                f"{_num(THESIS['difficulty'].get(task))} | {_num(THESIS['difficulty_table'].get(task))} |"
            )
    lines += [
        "",
        "Table 6.1 itself prints the grip-a-bottle difficulties as 6.86 (with obstacles) and 5.05 (without); "
        "the text gives 3.82 (without) and 5.05 (with), and 6.86 is the table's 'easy to use': the text's "
        "values are the thesis column here.",
        "",
    ]
    for condition, data in summary["conditions"].items():
        lines += [
            f"## Condition {condition} (figures 6.10, 6.11, 6.13, 6.15)",
            "",
            "| task | tasks | finished | completion [s] | thesis [s] | collisions | failures | difficulty |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for task, stats in data["tasks"].items():
            lines.append(
                f"| {task} | {stats['n']} | {stats['successes']} | {_stat(stats['time'], 1)} | "
                f"{_num(THESIS['time_s'].get(task))} | {_stat(stats['collisions'])} | "
                f"{_stat(stats['failures'])} | {_stat(stats['difficulty'])} |"
            )
        lines += [
            "",
            f"### By experience (figures 6.12, 6.14, 6.15; one-way ANOVA), condition {condition}",
            "",
            "| task | measure | experienced | inexperienced | ANOVA p | thesis p |",
            "|---|---|---|---|---|---|",
        ]
        for task, stats in data["tasks"].items():
            for measure in ("time", "collisions", "failures"):
                groups = stats["by_experience"]
                thesis_p = THESIS["anova_experience"][measure].get(task)
                lines.append(
                    f"| {task} | {measure} | {_stat(groups['experienced'][measure])} | "
                    f"{_stat(groups['inexperienced'][measure])} | {_p(stats['anova_experience'][measure])} | "
                    f"{_num(thesis_p, 4)} |"
                )
        if "place-a-basket-on-bookshelf" in data["tasks"]:
            lines += [
                "",
                "The thesis's failures in place-a-basket-on-bookshelf (figure 6.15): "
                f"{THESIS['failures']['all']} per user, {THESIS['failures']['experienced']} experienced, "
                f"{THESIS['failures']['inexperienced']} inexperienced.",
            ]
        if data["between_tasks"]:
            lines += [
                "",
                f"### t-tests between tests, condition {condition}",
                "",
                "| tests | measure | Welch p | Student p | thesis p |",
                "|---|---|---|---|---|",
            ]
            for test in data["between_tasks"]:
                lines.append(
                    f"| {' vs '.join(test['tasks'])} | {test['measure']} | {_p(test['welch'])} | "
                    f"{_p(test['student'])} | {test['thesis_p']:.4f} |"
                )
        lines.append("")
    if summary["between_conditions"]:
        lines += [
            "## Between conditions (completion time)",
            "",
            "| task | one-way ANOVA p | Welch p (two conditions) |",
            "|---|---|---|",
        ]
        for task, tests in summary["between_conditions"].items():
            lines.append(f"| {task} | {_p(tests['time_anova'])} | {_p(tests['time_welch'])} |")
        lines.append("")
    lines += [
        "A p-value is n/a where a group has fewer than two values.",
        "",
        "Figures: fig6_10_time.png, fig6_11_difficulty.png, fig6_12_time_by_experience.png, "
        "fig6_13_collisions.png, fig6_14_collisions_by_experience.png, fig6_15_failures.png "
        "(error bars: standard errors; the thesis's means as black marks).",
        "",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------- figures


def _bars(path: Path, title: str, ylabel: str, tasks: list[str], series: dict, thesis: dict | None) -> Path:
    """Grouped bars: one group per task, one bar per series {label: {task: {"mean", "se"}}}; the thesis's
    means (``thesis``: {task: value}) as black marks."""

    fig, ax = plt.subplots(figsize=(9, 4))
    width = 0.8 / max(1, len(series))
    for i, (label, stats) in enumerate(series.items()):
        x = [k + (i - (len(series) - 1) / 2) * width for k in range(len(tasks))]
        means = [stats[t]["mean"] if stats[t]["mean"] is not None else math.nan for t in tasks]  # nan: no bar
        errors = [stats[t]["se"] or 0.0 for t in tasks]
        ax.bar(x, means, width, yerr=errors, capsize=3, label=label, color=f"C{i % 10}")
    if thesis:
        marks = [(k, thesis[t]) for k, t in enumerate(tasks) if t in thesis]
        if marks:
            ax.plot(*zip(*marks), "k_", markersize=30, markeredgewidth=2, label="thesis (people)")
    ax.set_xticks(range(len(tasks)), tasks, fontsize=8)
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_report(out: Path, protocol, summary: dict) -> list[Path]:
    """The six figures, after 6.10 to 6.15."""
    tasks, data = protocol.tasks, summary["conditions"]

    def series(measure, by_experience=False):
        if not by_experience:
            return {c: {t: d["tasks"][t][measure] for t in tasks} for c, d in data.items()}
        return {
            f"{c}, {level}": {t: d["tasks"][t]["by_experience"][level][measure] for t in tasks}
            for c, d in data.items()
            for level in EXPERIENCE
        }

    return [
        _bars(
            out / "fig6_10_time.png",
            "Average time to finish (after figure 6.10)",
            "completion [s]",
            tasks,
            series("time"),
            THESIS["time_s"],
        ),
        _bars(
            out / "fig6_11_difficulty.png",
            "Average difficulty score (after figure 6.11)",
            "difficulty (1-10)",
            tasks,
            series("difficulty"),
            THESIS["difficulty"],
        ),
        _bars(
            out / "fig6_12_time_by_experience.png",
            "Time by experience (after figure 6.12)",
            "completion [s]",
            tasks,
            series("time", True),
            None,
        ),
        _bars(
            out / "fig6_13_collisions.png",
            "Average collisions (after figure 6.13)",
            "collisions per task",
            tasks,
            series("collisions"),
            None,
        ),
        _bars(
            out / "fig6_14_collisions_by_experience.png",
            "Collisions by experience (after figure 6.14)",
            "collisions per task",
            tasks,
            series("collisions", True),
            None,
        ),
        _bars(
            out / "fig6_15_failures.png",
            "Failures before success (after figure 6.15)",
            "failures per task",
            tasks,
            series("failures", True),
            {"place-a-basket-on-bookshelf": THESIS["failures"]["all"]},
        ),
    ]


def write_report(out: Path, protocol, summary: dict) -> list[Path]:
    """results.md, results.json and the figures into ``out``; returns their paths."""

    paths = [
        write_text(out / "results.md", results_markdown(protocol, summary)),
        write_json(out / "results.json", summary),
    ]
    return paths + plot_report(out, protocol, summary)
