"""The ``drake-baxter sweep`` engine: the thesis's vibration (5.5) mapped over haptic rate x robot rate x delay
x joint servo bandwidth (default grid :data:`DEFAULT_GRID`, down to the 10 and 20 Hz Omni of the thesis's remedy).

Each run is one teleoperation scenario derived from a base scenario (default
``diagrams/rate_mismatch.yaml``, the thesis's wiring) by :func:`drake_baxter.jobs.fixes.sweep_scenario`
at the cell's rates, delay and servo bandwidth, wired by one of the fixes (:data:`drake_baxter.jobs.fixes.FIXES`).

``--stiffness`` maps the force-feedback loop instead (wall stiffness x force rate x delay x remedy,
:func:`drake_baxter.analysis.force_feedback_stability.run_remedy_map`, in this process).

Runs go to a local process pool (spawn context: pydrake objects are not picklable, so
a worker gets the base ``Scenario`` dataclass and builds its own diagram) or, with
``scheduler``, to an existing Dask distributed cluster. Every run is deterministic (the
base scenario's random seed), so both backends give the same rows except ``wall_s``.
An exception in one run becomes that row's ``error``; a worker process that dies
(a C++ abort) is retried alone before its row is marked failed.

Every finished row is appended to ``runs.jsonl`` in the output folder as it completes, so a
sweep stopped by SIGINT or SIGTERM (the workers are ended at once) keeps every finished run,
and ``resume=True`` (``--resume``) runs only the cells not finished there (a failed cell runs
again). ``sweep.csv``, ``sweep.json`` and the heatmaps are written, atomically, when every
cell is done.

Metrics of a row (first arm of the base scenario), all recomputable from ``log.npz``:
``oscillation_index`` and ``vibrating`` as in :mod:`drake_baxter.numerics.vibration` (share of
joint-velocity power above 2 Hz, threshold 0.2), ``diverged`` (non-finite state, or an
end-effector more than :data:`DIVERGED_TRACKING_ERROR_M` from the operator's path, or
joints at their speed limit in more than 20 % of the samples), ``rms_tracking_error_m``
and ``lag_s`` as in :func:`drake_baxter.analysis.run_metrics.summarize_arm`. Three analytic verdicts per row:
``analytic_stable`` (the one-joint model), ``servo2_stable`` (its second-order-servo boundary) and
``diagram_stable`` (:func:`drake_baxter.analysis.rate_loop_analysis.diagram_stable`: the diagram's link
ends, the guard's following and the second-order servo at the row's bandwidth).

The job's parts: the fixes (jobs/fixes.py), the grid and one cell's run (jobs/sweep_grid.py), where the
runs go (jobs/sweep_executor.py), the journal (jobs/sweep_journal.py) and the outputs (jobs/sweep_plots.py).
"""

from __future__ import annotations

import argparse
import math
import os
import time
from pathlib import Path

from drake_baxter.analysis.force_feedback_stability import REMEDIES, run_remedy_map
from drake_baxter.devices.stylus import OMNI_MAX_RATE_HZ
from drake_baxter.errors import ConfigurationError, Interrupted, OutputError
from drake_baxter.jobs.fixes import DEFAULT_FIXES, FIXES
from drake_baxter.jobs.sweep_executor import check_scheduler, map_jobs
from drake_baxter.jobs.sweep_grid import (
    DEFAULT_GRID,
    DEFAULT_SWEEP_SCENARIO,
    MAX_SWEEP_CELLS,
    ROW_FIELDS,
    check_list,
    check_servo_list,
    identify_servo_lag,
    recommend_fix,
)
from drake_baxter.jobs.sweep_journal import (
    JOURNAL_NAME,
    cell_key,
    journal_append,
    journal_rows,
    json_value,
    sweep_fingerprint,
)
from drake_baxter.jobs.sweep_plots import plot_diagram_model, plot_heatmaps, write_csv
from drake_baxter.outputs import RunFolder, write_json
from drake_baxter.scenario import (
    MAX_DURATION_S,
    MAX_LINK_DELAY_S,
    PLANT_STEP_RANGE_S,
    SERVO_BANDWIDTH_RANGE_RAD_S,
    Scenario,
    load_scenario,
)
from drake_baxter.validation import parse_list, positive_finite, whole_number

__all__ = ["add_arguments", "run", "run_sweep"]


def run_sweep(
    base_scenario: Scenario,
    haptic_hz=DEFAULT_GRID["haptic_hz"],
    robot_hz=DEFAULT_GRID["robot_hz"],
    delay_ms=(0.0,),
    fixes=FIXES,
    duration: float | None = None,
    workers: int | None = None,
    scheduler: str | None = None,
    out_dir: Path | str = "sweep",
    progress: bool = True,
    plots: bool = True,
    *,
    force: bool = False,
    resume: bool = False,
    servo_rad_s=None,
) -> dict:
    """Runs every (haptic rate, robot rate, delay, servo bandwidth, fix) combination and writes the outputs.

    Args:
        base_scenario: the scenario each run is derived from (:func:`sweep_scenario`).
        haptic_hz, robot_hz: rates [Hz]; delay_ms: one-way link delays [ms];
        fixes: names from :data:`FIXES`; duration: simulated seconds per run (None: the base's);
        workers: local processes (default: all cores); scheduler: a Dask scheduler address
            (then the runs go to that cluster); out_dir: where ``runs.jsonl``, ``sweep.csv``,
            ``sweep.json`` and the heatmaps go (the output-folder rule of
            :mod:`drake_baxter.outputs`); plots: write the heatmaps.
        force: replace the run ``out_dir`` holds. resume: continue the sweep ``out_dir`` holds,
            running only the cells not finished there (same base scenario and duration).
        servo_rad_s: joint servo bandwidths [rad/s] (``robot.servo_bandwidth_rad_s``, each in
            SERVO_BANDWIDTH_RANGE_RAD_S); None: the base scenario's alone.
    Returns:
        ``{"recommended_fix": NAME or None, "recommended_fix_by_servo": {bandwidth: NAME or None},
        "servo_lag_s": tau of the first bandwidth, "servo_lag_s_by_servo": {bandwidth: tau}, "runs": [row, ...],
        ...}`` (rows in grid order, as written to ``sweep.json``; NaN written as null; ``resumed_runs``: how
        many came from the journal).
    Raises:
        ConfigurationError: empty, non-finite, out-of-range or duplicate grid values; unknown fixes;
            too many cells; an unreachable scheduler. OutputError: an output folder the rule refuses.
        Interrupted: SIGINT or SIGTERM; every finished row is in ``runs.jsonl``.
    """
    if not isinstance(base_scenario, Scenario):
        raise ConfigurationError(f"sweep base_scenario must be a Scenario, got {type(base_scenario).__name__}")
    haptic_hz = check_list("haptic_hz", haptic_hz, True, OMNI_MAX_RATE_HZ, "the Omni's range")
    robot_hz = check_list("robot_hz", robot_hz, True, 1.0 / PLANT_STEP_RANGE_S[0], "the plant step's range")
    delay_ms = check_list("delay_ms", delay_ms, False, 1000.0 * MAX_LINK_DELAY_S, "a link delay's range")
    servo_rad_s = check_servo_list([base_scenario.robot.servo_bandwidth_rad_s] if servo_rad_s is None else servo_rad_s)
    fixes = list(fixes) if isinstance(fixes, (list, tuple)) else fixes
    if not isinstance(fixes, list) or not fixes or len(set(fixes)) != len(fixes) or any(f not in FIXES for f in fixes):
        raise ConfigurationError(f"sweep fixes must be distinct names from {list(FIXES)}, got {fixes}")
    if duration is not None:
        duration = positive_finite(duration, "sweep duration", maximum=MAX_DURATION_S)
    if workers is not None:
        workers = whole_number(workers, "sweep workers", minimum=1, maximum=4 * (os.cpu_count() or 1))
    cells = len(fixes) * len(delay_ms) * len(servo_rad_s) * len(robot_hz) * len(haptic_hz)
    if cells > MAX_SWEEP_CELLS:
        raise ConfigurationError(
            f"the sweep has {cells} cells (fixes x delays x servos x robot rates x haptic rates), "
            f"more than {MAX_SWEEP_CELLS}; split it into several sweeps"
        )
    if force and resume:
        raise ConfigurationError("sweep force and resume exclude each other: --force starts over, --resume continues")
    if scheduler is not None:
        check_scheduler(scheduler)
    fingerprint = sweep_fingerprint(base_scenario, duration)

    def same_sweep(previous: dict) -> None:  # checked before the folder's manifest is touched
        if (previous.get("sweep") or {}).get("fingerprint") != fingerprint:
            raise OutputError(
                f"--resume: {out_dir} holds a sweep of another base scenario or duration; pass the "
                "same ones, or --force to start over"
            )

    with RunFolder(
        out_dir,
        "sweep",
        force=force,
        resume=resume,
        check_previous=same_sweep,
        meta={"sweep": {"fingerprint": fingerprint, "base_scenario": base_scenario.name}},
    ) as folder:
        out = folder.path
        journal = out / JOURNAL_NAME
        done: dict[tuple, dict] = {}
        if folder.previous is not None:
            done = {cell: row for cell, row in journal_rows(journal).items() if not row["error"]}
        taus = {w: identify_servo_lag(base_scenario.plant.time_step, w) for w in servo_rad_s}
        jobs = [
            dict(
                base=base_scenario,
                haptic_hz=h,
                robot_hz=r,
                delay_ms=d,
                fix=f,
                duration_s=duration,
                tau=taus[w],
                servo_rad_s=w,
            )
            for f in fixes
            for d in delay_ms
            for w in servo_rad_s
            for r in robot_hz
            for h in haptic_hz
        ]
        todo = [i for i, job in enumerate(jobs) if cell_key(job) not in done]
        finished = [len(jobs) - len(todo)]

        def journal_row(index, row):
            journal_append(journal, row)
            finished[0] += 1

        start = time.perf_counter()
        try:
            new_rows = map_jobs(
                [jobs[i] for i in todo], workers=workers, scheduler=scheduler, progress=progress, on_row=journal_row
            )
        except Interrupted as stop:
            stop.kept = (
                f"kept {finished[0]} of {len(jobs)} runs in {journal}; the same command with --resume runs the rest"
            )
            raise
        rows_by_index = dict(zip(todo, new_rows))
        rows = [rows_by_index[i] if i in rows_by_index else done[cell_key(job)] for i, job in enumerate(jobs)]
        result = {
            "recommended_fix": recommend_fix(rows),
            "servo_lag_s": taus[servo_rad_s[0]],
            "recommended_fix_by_servo": {
                f"{w:g}": recommend_fix([r for r in rows if r["servo_rad_s"] == w]) for w in servo_rad_s
            },
            "servo_lag_s_by_servo": {f"{w:g}": taus[w] for w in servo_rad_s},
            "total_wall_s": time.perf_counter() - start,
            "resumed_runs": len(jobs) - len(todo),
            "runs": [{key: json_value(row[key]) for key in ROW_FIELDS} for row in rows],
        }
        write_csv(out / "sweep.csv", rows)
        write_json(out / "sweep.json", result)
        if plots:
            plot_heatmaps(rows, base_scenario, taus, out)
            plot_diagram_model(rows, base_scenario, out)
    return result


#: The force-feedback map's link jitter width without --jitter-ms [ms] (the study's).
_REMEDY_MAP_JITTER_MS = 2.0


def _run_remedy_map(args: argparse.Namespace) -> int:
    """``sweep --stiffness``: the force-feedback study's stiffness x force rate x delay x remedy map
    (:func:`drake_baxter.analysis.force_feedback_stability.run_remedy_map`), not the diagram."""
    defaults = (
        ("--scenario", args.scenario, str(DEFAULT_SWEEP_SCENARIO)),
        ("--scenario-text", args.scenario_text, None),
        ("--haptic-hz", args.haptic_hz, list(DEFAULT_GRID["haptic_hz"])),
        ("--fix", args.fix, list(DEFAULT_FIXES)),
        ("--servo-rad-s", args.servo_rad_s, None),
        ("--duration", args.duration, None),
        ("--workers", args.workers, None),
        ("--scheduler", args.scheduler, None),
        ("--resume", args.resume, False),
    )
    unused = [flag for flag, value, default in defaults if value != default]
    if unused:
        raise ConfigurationError(
            f"sweep --stiffness maps the force-feedback loop of a held Omni (1 kHz, one "
            f"process), not the diagram: {', '.join(unused)} does not apply"
        )
    check_list("stiffness", args.stiffness, True, 1e6, "N/m")
    robot_hz = check_list("robot_hz", args.robot_hz, True, OMNI_MAX_RATE_HZ, "the force rate")
    delays = check_list("delay_ms", args.delay_ms, False, 1e3 * MAX_LINK_DELAY_S, "the links' range")
    jitter_ms = _REMEDY_MAP_JITTER_MS if args.jitter_ms is None else args.jitter_ms
    if not (math.isfinite(jitter_ms) and 0.0 <= jitter_ms <= 1e3 * MAX_LINK_DELAY_S):
        raise ConfigurationError(f"sweep --jitter-ms must be in [0, {1e3 * MAX_LINK_DELAY_S:g}] ms, got {jitter_ms!r}")
    remedies = list(REMEDIES) if args.remedy is None else args.remedy
    with RunFolder(args.out, "sweep", force=args.force) as folder:
        summary = run_remedy_map(
            folder.path, args.stiffness, remedies, robot_hz, [1e-3 * d for d in delays], 1e-3 * jitter_ms
        )
    print(
        f"{len(summary['rows'])} force-feedback cells -> {args.out}; recommended remedy: "
        f"{summary['recommended_remedy']}"
    )
    return 0


# ---------------------------------------------------------------------------
# CLI
# ---------------------------------------------------------------------------


def _float_list(text: str) -> list[float]:
    """An argparse type: comma-separated numbers (validation.parse_list: no empty list or item, no duplicate)."""
    return parse_list(text, "comma-separated numbers", float, argparse.ArgumentTypeError)


def _names_list(what: str, choices):
    """An argparse type: comma-separated names, each one of ``choices``."""

    def parse(text: str) -> list[str]:
        names = parse_list(text, f"comma-separated {what} names", str, argparse.ArgumentTypeError)
        unknown = [name for name in names if name not in choices]
        if unknown:
            raise argparse.ArgumentTypeError(f"unknown {what} {unknown}; choose from {', '.join(choices)}")
        return names

    return parse


_remedy_list = _names_list("remedy", REMEDIES)
_fix_list = _names_list("fix", FIXES)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the ``drake-baxter sweep`` options to ``parser``."""
    parser.add_argument(
        "--scenario",
        default=str(DEFAULT_SWEEP_SCENARIO),
        help="base scenario YAML (default: diagrams/rate_mismatch.yaml)",
    )
    parser.add_argument("--scenario-text", metavar="YAML", help="YAML layered over the base scenario")
    grid = {name: ",".join(f"{v:g}" for v in values) for name, values in DEFAULT_GRID.items()}
    parser.add_argument(
        "--haptic-hz",
        type=_float_list,
        default=list(DEFAULT_GRID["haptic_hz"]),
        help=f"haptic rates [Hz] (default {grid['haptic_hz']})",
    )
    parser.add_argument(
        "--robot-hz",
        type=_float_list,
        default=list(DEFAULT_GRID["robot_hz"]),
        help=f"robot command rates [Hz] (default {grid['robot_hz']})",
    )
    parser.add_argument(
        "--delay-ms",
        type=_float_list,
        default=list(DEFAULT_GRID["delay_ms"]),
        help=f"one-way link delays [ms] (default {grid['delay_ms']})",
    )
    low, high = SERVO_BANDWIDTH_RANGE_RAD_S
    parser.add_argument(
        "--servo-rad-s",
        type=_float_list,
        default=None,
        help=f"joint servo bandwidths [rad/s], each in [{low:g}, {high:g}] "
        "(robot.servo_bandwidth_rad_s; default: the scenario's)",
    )
    parser.add_argument(
        "--fix",
        type=_fix_list,
        default=list(DEFAULT_FIXES),
        help=f"wirings to compare, of {','.join(FIXES)} (default: {','.join(DEFAULT_FIXES)}; "
        "read_compute_send is the thesis's wiring with planner.link_phase: same_tick)",
    )
    parser.add_argument("--duration", type=float, default=None, help="simulated seconds per run")
    parser.add_argument(
        "--stiffness",
        type=_float_list,
        default=None,
        metavar="N_PER_M",
        help="map the force-feedback loop instead (docs/force_feedback_stability.md): wall "
        "stiffnesses [N/m] x force rate (--robot-hz, the rate the robot computes the force "
        "at) x one-way delay (--delay-ms) x --remedy, a held stylus at the Omni's 1 kHz",
    )
    parser.add_argument(
        "--remedy",
        type=_remedy_list,
        default=None,
        help=f"with --stiffness: force-feedback remedies (default: all of {','.join(REMEDIES)})",
    )
    parser.add_argument(
        "--jitter-ms",
        type=float,
        default=None,
        help="with --stiffness: link jitter width [ms] (default 2, as the study)",
    )
    parser.add_argument("--workers", type=int, default=None, help="local worker processes (default: all cores)")
    parser.add_argument("--scheduler", default=None, help="Dask scheduler address, e.g. tcp://host:8786")
    parser.add_argument("--out", required=True, help="output folder: new or empty, or see --force and --resume")
    again = parser.add_mutually_exclusive_group()
    again.add_argument("--force", action="store_true", help="replace the run the output folder holds")
    again.add_argument(
        "--resume",
        action="store_true",
        help="continue the sweep the output folder holds: run only its unfinished cells",
    )


def run(args: argparse.Namespace) -> int:
    """Runs the sweep the parsed ``args`` describe; prints the recommendation. Returns the exit code:
    0 when every run succeeded and a fix is recommended, else 1."""
    if getattr(args, "stiffness", None) is not None:
        return _run_remedy_map(args)
    given = [
        flag
        for flag, name in (("--remedy", "remedy"), ("--jitter-ms", "jitter_ms"))
        if getattr(args, name, None) is not None
    ]
    if given:  # they shape the force-feedback map only: without --stiffness they would silently do nothing
        raise ConfigurationError(
            f"{' and '.join(given)}: only with --stiffness (the force-feedback map); "
            "the rate sweep has no remedies or jitter"
        )
    base = load_scenario(args.scenario, overlay=getattr(args, "scenario_text", None))
    result = run_sweep(
        base,
        args.haptic_hz,
        args.robot_hz,
        args.delay_ms,
        args.fix,
        args.duration,
        args.workers,
        args.scheduler,
        args.out,
        progress=True,
        force=getattr(args, "force", False),
        resume=getattr(args, "resume", False),
        servo_rad_s=getattr(args, "servo_rad_s", None),
    )
    failed = sum(1 for row in result["runs"] if row["error"])
    resumed = f", {result['resumed_runs']} kept from before" if result["resumed_runs"] else ""
    recommended = result["recommended_fix"] or "none (no run was calm; a recommendation needs successful runs)"
    print(f"{len(result['runs'])} runs ({failed} failed{resumed}) -> {args.out}; recommended fix: {recommended}")
    return 0 if failed == 0 and result["recommended_fix"] is not None else 1
