"""``drake-baxter reproduce thesis-ch6``: the chapter 6 tasks, done by the simulated operator, beside
the thesis's 22 people.

Every task that has a simulated operator's plan x seeds x configuration x condition (Omni rate,
robot rate, one-way delay) is one ``drake-baxter task`` run (jobs/task.py), on the sweep's process
pool or a Dask cluster (jobs/sweep_executor.map_jobs). The configurations:

- ``recommended``: the default wiring (own_command at the haptic rate) and planner;
- ``thesis_wiring``: the thesis's wiring (the planner starts from the measured joints) with its best
  planner, forecast_new_safety: the vibration of 5.5;
- ``pinv``: the recommended wiring with the thesis's test-1 planner (no weights);
- ``drake_qp``: the recommended wiring with Drake's DifferentialInverseKinematicsIntegrator;
- ``thesis_system``: the system the thesis's 22 people used, as faithfully as the text allows: the
  literal reading of its wiring, command = measured angles + step (``fix measured_step``; 5.2.1: the
  planner computes "from the current position to the next target"), in the thesis's read-compute-send
  loop (``planner.link_phase: same_tick``) at a lowered Omni rate (:data:`THESIS_SYSTEM_OMNI_HZ`, ours:
  the thesis gives none in Hz), its best planner
  forecast_new_safety, and the thesis's constant-magnitude collision force (5.2.4) computed on the
  robot side (``collision.force_model: constant``, ``render_at: robot``), and the hardware
  specification's joint-angle accuracy on the measured angles (5.2.3, ``robot.joint_sensing:
  rethink_spec``, docs/sensors.md);
- ``measured_step`` (asked for by name, not in the default list): the thesis's best planner with the
  literal reading of its wiring, command = measured angles + step (docs/rate_mismatch.md §1).

``results.md`` sets the simulated results beside the thesis's (section 6.3: average completion
331.33, 372.83, 460.65 and 503.17 s; 1.14 failures per user in the last test), labelled plainly as a
simulated operator against people, with the thesis's statistics on the simulated groups (Welch
t-tests between tasks and between configurations, one-way ANOVA across configurations) and bar
charts after figures 6.10, 6.13 and 6.15. ``rows.csv`` holds every run, ``results.json`` all of it.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
from pathlib import Path

import numpy as np

from drake_baxter.analysis.statistics import one_way_anova, welch_t_test
from drake_baxter.errors import ConfigurationError, Interrupted, interruption
from drake_baxter.figures import plt
from drake_baxter.jobs.sweep_executor import check_scheduler, map_jobs
from drake_baxter.jobs.task import TIMEOUT_S, run_task, task_report, task_scenario
from drake_baxter.numerics.operator_model import OperatorParams
from drake_baxter.outputs import RunFolder, atomic_path, write_json, write_text
from drake_baxter.runs.scenario_run import scene_collisions
from drake_baxter.scenario import validate
from drake_baxter.tasks.catalog import TASKS, task_named
from drake_baxter.validation import parse_list

__all__ = [
    "CONFIGS",
    "CONDITIONS",
    "CONFIG_COLLISION",
    "CONFIG_OMNI_HZ",
    "CONFIG_PLANNER",
    "CONFIG_ROBOT",
    "DEFAULT_CONFIGS",
    "THESIS_SYSTEM_OMNI_HZ",
    "config_scenario",
    "QUICK_CONDITIONS",
    "THESIS_HUMAN_TIME_S",
    "add_arguments",
    "ch6_jobs",
    "run",
    "run_ch6_job",
    "summarize_rows",
]

#: configuration -> (the task command's --fix, --method; None keeps the scenario's).
CONFIGS = {
    "recommended": ("own_command", None),
    "thesis_wiring": ("none", "forecast_new_safety"),
    "pinv": ("own_command", "pinv"),
    "drake_qp": ("own_command", "drake_qp"),
    "thesis_system": ("measured_step", "forecast_new_safety"),
    "measured_step": ("measured_step", "forecast_new_safety"),
}
#: The configurations of a run without ``--configs``.
DEFAULT_CONFIGS = ("recommended", "thesis_wiring", "pinv", "drake_qp", "thesis_system")
#: thesis_system's lowered Omni rate [Hz], ours: thesis 5.5 says the rate was lowered but gives no
#: value. At 10 Hz both readings of the wiring were calm with both chapter 6 links (10 and 50 ms each
#: way, 100 Hz robot, 25 rad/s servo): the previous-command one in the read-compute-send loop
#: (docs/rate_mismatch.md §10, its fastest calm rate) and the literal one (§11: index 0.129 and 0.126).
THESIS_SYSTEM_OMNI_HZ = 10.0
#: configuration -> its own Omni rate [Hz] (in place of the condition's).
CONFIG_OMNI_HZ = {"thesis_system": THESIS_SYSTEM_OMNI_HZ}
#: configuration -> the collision feedback it sets (CollisionConfig fields): the thesis's constant
#: force (5.2.4, F along the contact normal, collision.constant_force_N), computed on the robot side.
CONFIG_COLLISION = {"thesis_system": {"force_model": "constant", "render_at": "robot"}}
#: configuration -> the robot fields it sets (RobotConfig fields): thesis_system measures its joints
#: with the specification's accuracy (5.2.3, numerics/joint_sensing.py).
CONFIG_ROBOT = {"thesis_system": {"joint_sensing": "rethink_spec"}}
#: configuration -> the planner fields it sets (PlannerConfig fields): thesis_system reads, computes
#: and sends in one planner tick (the planner's link ends on the other side of its tick, 5.2.5).
CONFIG_PLANNER = {"thesis_system": {"link_phase": "same_tick"}}
#: (Omni rate [Hz], robot rate [Hz], one-way delay of each link [ms]).
CONDITIONS = ((1000.0, 100.0, 10.0), (1000.0, 100.0, 50.0))
QUICK_CONDITIONS = CONDITIONS[:1]
#: Thesis section 6.3, figure 6.10: the people's average completion times [s].
THESIS_HUMAN_TIME_S = {
    "grip-a-bottle": 331.33,
    "grip-a-bottle-obstacles": 372.83,
    "open-a-cabinet": 460.65,
    "place-a-basket-on-bookshelf": 503.17,
}
#: Failures per user before succeeding at place-a-basket-on-bookshelf (figure 6.15).
THESIS_FAILURES_PER_USER = 1.14
#: The thesis's t-test p-values between tasks: completion time and collisions (section 6.3).
THESIS_T_TESTS = {
    ("grip-a-bottle", "grip-a-bottle-obstacles"): (0.2925, 0.3574),
    ("open-a-cabinet", "place-a-basket-on-bookshelf"): (0.2521, 0.6048),
}
ROW_FIELDS = (
    "task",
    "config",
    "haptic_hz",
    "robot_hz",
    "delay_ms",
    "seed",
    "success",
    "completion_time_s",
    "collisions",
    "failures",
    "drops",
    "retries",
    "simulated_s",
    "wall_s",
    "realtime_rate",
    "error",
)


def ch6_jobs(tasks, seeds: int, conditions, configs, timeout_s: float) -> list[dict]:
    """Every run of the reproduction, in a fixed order."""
    if not (isinstance(seeds, int) and 1 <= seeds <= 1000):
        raise ConfigurationError(f"--seeds {seeds!r}: must be a whole number in [1, 1000]")
    unknown = [name for name in configs if name not in CONFIGS]
    if unknown:
        raise ConfigurationError(f"unknown configuration {unknown[0]!r}; the configurations are {', '.join(CONFIGS)}")
    return [
        {
            "task": task,
            "config": config,
            "haptic_hz": CONFIG_OMNI_HZ.get(config, h),
            "robot_hz": r,
            "delay_ms": d,
            "seed": seed,
            "timeout_s": timeout_s,
        }
        for task in tasks
        for config in configs
        for (h, r, d) in conditions
        for seed in range(seeds)
    ]


def _failed_row(job: dict, error: str) -> dict:
    row = {field: math.nan for field in ROW_FIELDS}
    row.update({k: job[k] for k in ("task", "config", "haptic_hz", "robot_hz", "delay_ms", "seed")})
    row.update(success=False, error=error)
    return row


def config_scenario(
    config: str,
    task: str,
    overlay: str | None = None,
    *,
    seed: int = 0,
    haptic_hz: float | None = None,
    robot_hz: float | None = None,
    delay_ms: float | None = None,
    timeout_s: float = TIMEOUT_S,
):
    """The validated scenario of ``task`` in configuration ``config`` (task_scenario with its wiring and
    planner; its own Omni rate when ``haptic_hz`` is None, its collision feedback, joint sensing and
    planner loop)."""
    if config not in CONFIGS:
        raise ConfigurationError(f"unknown configuration {config!r}; the configurations are {', '.join(CONFIGS)}")
    fix, method = CONFIGS[config]
    scenario = task_scenario(
        task,
        None,
        overlay,
        seed=seed,
        fix=fix,
        method=method,
        haptic_hz=CONFIG_OMNI_HZ.get(config) if haptic_hz is None else haptic_hz,
        robot_hz=robot_hz,
        delay_ms=delay_ms,
        timeout_s=timeout_s,
    )
    if any(config in fields for fields in (CONFIG_COLLISION, CONFIG_ROBOT, CONFIG_PLANNER)):
        scenario = validate(
            dataclasses.replace(
                scenario,
                collision=dataclasses.replace(scenario.collision, **CONFIG_COLLISION.get(config, {})),
                robot=dataclasses.replace(scenario.robot, **CONFIG_ROBOT.get(config, {})),
                planner=dataclasses.replace(scenario.planner, **CONFIG_PLANNER.get(config, {})),
            )
        )
    return scenario


def run_ch6_job(job: dict) -> dict:
    """One task run of the reproduction; never raises (a failure is the row's ``error``)."""
    try:
        scenario = config_scenario(
            job["config"],
            job["task"],
            seed=job["seed"],
            haptic_hz=job["haptic_hz"],
            robot_hz=job["robot_hz"],
            delay_ms=job["delay_ms"],
            timeout_s=job["timeout_s"],
        )
        result = run_task(job["task"], scenario, seed=job["seed"], progress=False)
        report = task_report(
            job["task"], scenario, job["seed"], result, {"collisions": scene_collisions(result["handles"])}
        )
    except Exception as error:  # noqa: BLE001 (a failed run is a row, the rest go on)
        return _failed_row(job, f"{type(error).__name__}: {error}")
    row = _failed_row(job, report["diverged"] or "")
    row.update(
        {
            k: report[k]
            for k in ("success", "collisions", "failures", "drops", "retries", "simulated_s", "wall_s", "realtime_rate")
        }
    )
    row["completion_time_s"] = report["completion_time_s"] if report["success"] else math.nan
    return row


def _mean_se(values) -> tuple[float, float, int]:
    x = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    if x.size == 0:
        return math.nan, math.nan, 0
    return float(x.mean()), float(x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else math.nan, int(x.size)


def _cell(members: list[dict]) -> dict:
    """Runs, successes, completion time of the successes, collisions and failures of one group."""
    ok = [r for r in members if r["success"] is True]
    time_mean, time_se, _ = _mean_se(r["completion_time_s"] for r in ok)
    collisions, collisions_se, _ = _mean_se(r["collisions"] for r in members)
    failures, _, _ = _mean_se(r["failures"] for r in members)
    return {
        "runs": len(members),
        "successes": len(ok),
        "success_rate": len(ok) / len(members),
        "time_mean_s": time_mean,
        "time_se_s": time_se,
        "collisions_mean": collisions,
        "collisions_se": collisions_se,
        "failures_per_run": failures,
        "errors": sum(1 for r in members if r["error"]),
    }


def summarize_rows(rows: list[dict]) -> dict:
    """Per task x configuration (all conditions together): runs, successes, mean (and standard error)
    completion time of the successes, collisions and failures per run; and the statistics."""
    groups: dict = {}
    by_condition: dict = {}
    for row in rows:
        groups.setdefault((row["task"], row["config"]), []).append(row)
        by_condition.setdefault((row["delay_ms"], row["task"], row["config"]), []).append(row)
    table = [{"task": task, "config": config, **_cell(members)} for (task, config), members in groups.items()]
    table_by_delay = [
        {
            "delay_ms": delay,
            "haptic_hz": members[0]["haptic_hz"],
            "robot_hz": members[0]["robot_hz"],
            "task": task,
            "config": config,
            **_cell(members),
        }
        for (delay, task, config), members in sorted(by_condition.items(), key=lambda item: item[0][0])
    ]

    def times(task, config):
        return [r["completion_time_s"] for r in groups.get((task, config), []) if r["success"] is True]

    def judged(test, *samples):
        try:
            return test(*samples)
        except ConfigurationError as why:  # fewer than two successes somewhere: said, not guessed
            return {"p": None, "why": str(why)}

    tasks = sorted({task for task, _ in groups}, key=list(THESIS_HUMAN_TIME_S).index)
    configs = [c for c in CONFIGS if any(config == c for _, config in groups)]
    between_tasks = [
        {
            "tasks": list(pair),
            "thesis_p_time": p_time,
            "thesis_p_collisions": p_collisions,
            "time": judged(welch_t_test, times(pair[0], "recommended"), times(pair[1], "recommended")),
        }
        for pair, (p_time, p_collisions) in THESIS_T_TESTS.items()
        if set(pair) <= set(tasks)
    ]

    def judged_groups(task):  # the configurations with at least two successes; fewer than two such: n/a
        samples = [times(task, c) for c in configs if len(times(task, c)) >= 2]
        return (
            judged(one_way_anova, *samples)
            if len(samples) >= 2
            else {"p": None, "why": "fewer than two configurations with two successful runs"}
        )

    per_task = {
        task: {
            "anova_time_by_config": judged_groups(task),
            "t_recommended_vs": {
                c: judged(welch_t_test, times(task, "recommended"), times(task, c))
                for c in configs
                if c != "recommended"
            },
        }
        for task in tasks
    }
    return {"table": table, "table_by_delay": table_by_delay, "between_tasks": between_tasks, "per_task": per_task}


def _p(test: dict) -> str:
    return "n/a" if test.get("p") is None else f"{test['p']:.4f}"


def _table_line(row: dict, omni: bool = False) -> str:
    time = (
        "-"
        if not np.isfinite(row["time_mean_s"])
        else f"{row['time_mean_s']:.1f}" + ("" if not np.isfinite(row["time_se_s"]) else f" +- {row['time_se_s']:.1f}")
    )
    return (
        f"| {row['task']} | {row['config']} | "
        + (f"{row['haptic_hz']:g} | " if omni else "")
        + f"{row['runs']} | {row['successes']}/{row['runs']} | {time} | "
        f"{THESIS_HUMAN_TIME_S[row['task']]:.2f} | {row['collisions_mean']:.2f} | {row['failures_per_run']:.2f} |"
    )


def results_markdown(summary: dict, meta: dict) -> str:
    """results.md."""
    lines = [
        "# Chapter 6 reproduction: a simulated operator against the thesis's people",
        "",
        "**These are not people.** The thesis's numbers (section 6.3) are 22 people's; ours are the simulated",
        "operator of `drake_baxter/devices/operator_mind.py` (minimum-jerk reaches, a "
        f"{meta['reaction_delay_s']:.2f} s reaction delay, tremor,",
        "corrections, retries), seeded, doing each task through the Omnis only. It moves more steadily than a",
        "person and never hesitates, so its times are a lower bound of what the system allows, not a prediction",
        "of a person's.",
        "",
        f"Runs: {meta['runs']} ({meta['seeds']} seed(s) x configuration x condition {meta['conditions']} "
        "(Omni Hz, robot Hz, one-way delay ms)); command: `"
        + meta["command"]
        + "`."
        + (
            f" **Stopped by {meta['interrupted']}** after {meta['runs']} of {meta['planned_runs']} runs."
            if meta.get("interrupted")
            else ""
        ),
        "",
        *[
            line
            for config, rate in CONFIG_OMNI_HZ.items()
            if any(row["config"] == config for row in summary["table"])
            for line in (
                f"`{config}` runs its own Omni rate, {rate:g} Hz (ours; the thesis gives none in Hz), in "
                "place of the condition's.",
                "",
            )
        ],
        "| task | configuration | runs | success | completion [s] (mean +- SE) | people [s] | collisions per run "
        "| failures per run |",
        "|---|---|---|---|---|---|---|---|",
    ]
    lines += [_table_line(row) for row in summary["table"]]
    delays = sorted({row["delay_ms"] for row in summary.get("table_by_delay", [])})
    for delay in delays if len(delays) > 1 else ():
        lines += [
            "",
            f"### {delay:g} ms each way",
            "",
            "| task | configuration | Omni [Hz] | runs | success | completion [s] (mean +- SE) | people [s] | "
            "collisions per run | failures per run |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        lines += [_table_line(row, omni=True) for row in summary["table_by_delay"] if row["delay_ms"] == delay]
    lines += [
        "",
        f"People failed place-a-basket-on-bookshelf {THESIS_FAILURES_PER_USER} times each before succeeding "
        "(figure 6.15).",
        "",
        "## Statistics on the simulated groups",
        "",
    ]
    for test in summary["between_tasks"]:
        lines.append(
            f"* Completion time, {test['tasks'][0]} against {test['tasks'][1]} (recommended, Welch t-test): "
            f"p = {_p(test['time'])}; the people's: p = {test['thesis_p_time']}."
        )
    for task, tests in summary["per_task"].items():
        lines.append(
            f"* {task}: ANOVA of completion time across the configurations with two or more successes "
            f"p = {_p(tests['anova_time_by_config'])}; "
            + ", ".join(f"recommended vs {c} p = {_p(t)}" for c, t in tests["t_recommended_vs"].items())
            + "."
        )
    lines += [
        "",
        "A p-value is n/a where a group has fewer than two successful runs (the test needs two; more "
        "`--seeds` give it).",
        "",
        "Figures: `completion.png` (after figure 6.10), `collisions.png` (6.13), `success.png` (6.15).",
        "",
    ]
    return "\n".join(lines)


def plot_results(out: Path, summary: dict) -> list[Path]:
    """completion.png, collisions.png, success.png: bars per task, one per configuration."""
    table = summary["table"]
    tasks = [t for t in THESIS_HUMAN_TIME_S if any(r["task"] == t for r in table)]
    configs = [c for c in CONFIGS if any(r["config"] == c for r in table)]
    paths = []
    for name, value, error, ylabel, people in (
        ("completion", "time_mean_s", "time_se_s", "completion time [s]", THESIS_HUMAN_TIME_S),
        ("collisions", "collisions_mean", "collisions_se", "collisions per run", None),
        ("success", "success_rate", None, "successful runs [-]", None),
    ):
        fig, ax = plt.subplots(figsize=(9, 4))
        width = 0.8 / (len(configs) + (1 if people else 0))
        for j, config in enumerate(configs):
            rows = {r["task"]: r for r in table if r["config"] == config}
            x = np.arange(len(tasks)) + j * width
            heights = [rows[t][value] if t in rows else math.nan for t in tasks]
            errors = [rows[t][error] if (error and t in rows) else math.nan for t in tasks] if error else None
            ax.bar(
                x,
                np.nan_to_num(heights),
                width,
                yerr=None if errors is None else np.nan_to_num(errors),
                label=f"simulated, {config}",
                capsize=3,
            )
            for xi, height in zip(x, heights):
                if not np.isfinite(height):  # no successful run: say so rather than draw nothing
                    ax.text(xi, 0.0, "none\ndone", ha="center", va="bottom", fontsize=7)
        if people:
            ax.bar(
                np.arange(len(tasks)) + len(configs) * width,
                [people[t] for t in tasks],
                width,
                hatch="//",
                color="white",
                edgecolor="k",
                label="people (thesis, fig. 6.10)",
            )
        ax.set_xticks(np.arange(len(tasks)) + 0.4 - width / 2, tasks)
        ax.set_ylabel(ylabel)
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = out / f"{name}.png"
        fig.savefig(path, dpi=100)
        plt.close(fig)
        paths.append(path)
    return paths


def _write_rows(path: Path, rows: list[dict]) -> None:
    with atomic_path(path) as temporary, open(temporary, "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=ROW_FIELDS)
        writer.writeheader()
        writer.writerows(rows)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The flags of ``reproduce thesis-ch6`` (thesis-ch4 refuses them)."""
    parser.add_argument("--seeds", type=int, help="thesis-ch6: seeds per cell (default 3; --quick 1)")
    parser.add_argument("--tasks", help="thesis-ch6: comma-separated task names (default: all four)")
    parser.add_argument(
        "--configs",
        help=f"thesis-ch6: comma-separated configurations, of {','.join(CONFIGS)} "
        f"(default {','.join(DEFAULT_CONFIGS)})",
    )
    parser.add_argument(
        "--delay-ms",
        help="thesis-ch6: comma-separated one-way link delays [ms] of the conditions "
        f"to run (default all: {','.join(f'{d:g}' for _, _, d in CONDITIONS)}; --quick "
        f"{QUICK_CONDITIONS[0][2]:g})",
    )
    parser.add_argument("--timeout", type=float, help="thesis-ch6: each run's simulated time limit [s]")
    parser.add_argument("--workers", type=int, help="thesis-ch6: local processes (default: every core)")
    parser.add_argument("--scheduler", help="thesis-ch6: a Dask scheduler address instead of local processes")


def run(args: argparse.Namespace) -> int:
    # One parser for every list option: empty lists, empty items and duplicates refused by name.
    tasks = (
        [task_named(name).name for name in parse_list(args.tasks, "--tasks")] if args.tasks is not None else list(TASKS)
    )
    if len(set(tasks)) != len(tasks):  # two spellings of one task
        raise ConfigurationError(f"--tasks {args.tasks!r}: names one task more than once")
    configs = parse_list(args.configs, "--configs") if args.configs is not None else list(DEFAULT_CONFIGS)
    seeds = args.seeds if args.seeds is not None else (1 if args.quick else 3)
    timeout = TIMEOUT_S if args.timeout is None else args.timeout
    if not (math.isfinite(timeout) and 0 < timeout <= 3600):
        raise ConfigurationError(f"--timeout {args.timeout!r}: must be in (0, 3600] s")
    if args.workers is not None and args.workers < 1:
        raise ConfigurationError(f"--workers {args.workers}: must be at least 1")
    if args.scheduler:
        check_scheduler(args.scheduler)
    conditions = QUICK_CONDITIONS if args.quick else CONDITIONS
    if getattr(args, "delay_ms", None) is not None:
        delays = parse_list(args.delay_ms, "--delay-ms", float)
        known = {d for _, _, d in CONDITIONS}
        unknown = [d for d in delays if d not in known]
        if unknown:
            raise ConfigurationError(
                f"--delay-ms {args.delay_ms!r}: {unknown[0]:g} ms is not a condition; the "
                f"conditions' delays are {', '.join(f'{d:g}' for d in sorted(known))} ms"
            )
        conditions = tuple(c for c in CONDITIONS if c[2] in delays)
    jobs = ch6_jobs(tasks, seeds, conditions, configs, timeout)
    out = Path(args.out)
    with RunFolder(out, "reproduce thesis-ch6", force=args.force, meta={"runs": len(jobs)}) as folder:
        finished: dict[int, dict] = {}
        stopped = None
        try:
            rows = map_jobs(
                jobs,
                workers=args.workers,
                scheduler=args.scheduler,
                function=run_ch6_job,
                failed_row=_failed_row,
                desc="thesis-ch6",
                on_row=finished.__setitem__,
            )
        except BaseException as error:  # the finished runs are results: written below, then the signal
            stop = interruption(error)
            if stop is None:
                raise
            stopped, rows = getattr(stop, "signal_name", "SIGINT"), [finished[i] for i in sorted(finished)]
        summary = summarize_rows(rows)
        meta = {
            "runs": len(rows),
            "planned_runs": len(jobs),
            "interrupted": stopped,
            "seeds": seeds,
            "conditions": [list(c) for c in conditions],
            "reaction_delay_s": OperatorParams().reaction_delay_s,
            "command": " ".join(
                ["drake-baxter reproduce thesis-ch6"]
                + (["--quick"] if args.quick else [])
                + [
                    f"--{flag.replace('_', '-')} {getattr(args, flag)}"
                    for flag in ("seeds", "tasks", "configs", "delay_ms", "timeout")
                    if getattr(args, flag, None) is not None
                ]
            ),
        }
        _write_rows(folder.path / "rows.csv", rows)
        write_json(folder.path / "results.json", {"meta": meta, "rows": rows, **summary})
        write_text(folder.path / "results.md", results_markdown(summary, meta))
        plot_results(folder.path, summary)
        if stopped:
            raise Interrupted(stopped, f"kept the {len(rows)} finished of {len(jobs)} runs in {out}")
    for row in summary["table"]:
        time = "-" if not np.isfinite(row["time_mean_s"]) else f"{row['time_mean_s']:.1f} s"
        print(
            f"{row['task']:28s} {row['config']:14s} {row['successes']}/{row['runs']} done, mean {time}, "
            f"collisions {row['collisions_mean']:.2f}, failures {row['failures_per_run']:.2f}"
        )
    print(f"wrote {out}/results.md, results.json, rows.csv and the charts")
    return 0
