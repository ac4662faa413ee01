"""Runs a teleoperation scenario and writes its log (npz), summary (JSON) and plots (PNG).

The log streams to disk while the simulator advances (runs.log: parts of LOG_CHUNK_S
simulated seconds in ``log.parts/``, the sinks emptied after each), so memory stays flat
however long the run; at the end the parts become the one ``log.npz`` and the metrics and
plots read the run's arrays memory-mapped. Advancing in chunks gives the same samples, bit
for bit, as advancing at once (tests/test_run_log.py).

The summary's tracking error compares the measured end-effector position with
the pose integrated from the operator's twist command while the clutch is held
(what the operator asked for), not with the planner's internal target.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from drake_baxter.analysis.run_metrics import commanded_path, summarize
from drake_baxter.errors import DrakeBaxterError
from drake_baxter.jobs.plots import plot_teleop_run
from drake_baxter.outputs import RunFolder, atomic_path, write_json
from drake_baxter.runs.log import LOG_CHUNK_S, PARTS_NAME, ChunkedRunLog
from drake_baxter.runs.scenario_run import InterruptedRun, run_streaming
from drake_baxter.scenario import Scenario
from drake_baxter.stations.arm_log import ArmLog

__all__ = ["simulate_to_directory", "write_log", "write_outputs"]


def write_log(path: Path, logs: dict[str, ArmLog], extra: dict[str, np.ndarray] | None = None) -> Path:
    """``log.npz``: ``t`` and ``{side}/{signal}`` (plus ``extra`` arrays by name), atomically."""
    arrays = {"t": next(iter(logs.values())).t}
    for side, log in logs.items():
        arrays.update({f"{side}/{name}": data for name, data in log.signals.items()})
    arrays.update(extra or {})
    with atomic_path(path) as temporary:
        np.savez_compressed(temporary, **arrays)
    return Path(path)


def write_outputs(
    out_dir: Path,
    scenario: Scenario,
    logs: dict[str, ArmLog],
    summary: dict,
    *,
    plots: bool = True,
    run_log: ChunkedRunLog | None = None,
) -> list[Path]:
    """Writes ``log.npz``, ``summary.json`` and (optionally) the PNG plots, each atomically (a file is
    either whole or absent, never truncated); returns the paths. With ``run_log`` (finished; ``logs``
    are its logs) log.npz is streamed from its array files instead of written from memory."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / "log.npz", out_dir / "summary.json"]
    extra = {f"{side}/commanded_path": commanded_path(log, scenario.omni.control_frame) for side, log in logs.items()}
    if run_log is None:
        write_log(paths[0], logs, extra)
    else:
        run_log.write_npz(paths[0], extra)
    write_json(paths[1], summary)
    if plots:
        paths += plot_teleop_run(out_dir, scenario, logs)
    return paths


def simulate_to_directory(
    scenario: Scenario,
    out_dir: Path,
    *,
    meshcat=None,
    plots: bool = True,
    progress: bool | None = None,
    realtime_rate: float = 0.0,
    force: bool = False,
    chunk_s: float = LOG_CHUNK_S,
) -> dict:
    """Runs ``scenario`` and writes everything into ``out_dir``; returns the summary. The log streams
    through ``out_dir/log.parts/`` in parts of ``chunk_s`` simulated seconds (removed at the end; a
    killed run leaves its whole parts there, runs.log.read_parts reads them).

    ``out_dir`` follows the output-folder rule of :mod:`drake_baxter.outputs` (new or empty,
    or a previous run replaced with ``force``), checked before the simulation starts.
    """
    with RunFolder(out_dir, "simulate", force=force, meta={"scenario": scenario.name}) as folder:
        try:
            run_log, wall, collisions = run_streaming(
                scenario,
                folder.path / PARTS_NAME,
                meshcat=meshcat,
                progress=progress,
                realtime_rate=realtime_rate,
                chunk_s=chunk_s,
            )
        except InterruptedRun as stop:
            _keep_partial(folder.path, scenario, stop)
            raise
        logs = run_log.finish()
        summary = summarize(scenario, logs, wall, collisions=collisions)
        write_outputs(folder.path, scenario, logs, summary, plots=plots, run_log=run_log)
        del logs  # memory-mapped from the folder removed next
        run_log.remove()
    return summary


def _keep_partial(out_dir: Path, scenario: Scenario, stop: InterruptedRun) -> None:
    """Writes the log (and, if it is long enough, the summary) of an interrupted run, no plots."""
    run_log = stop.run_log
    if run_log.parts == 0:
        run_log.remove()
        stop.kept = "nothing was simulated yet"
        return
    logs = run_log.finish()
    try:
        summary = summarize(scenario, logs, stop.wall_s)
    except DrakeBaxterError:  # too short to summarise: keep the log alone
        summary = {"scenario": scenario.name}
    summary.update(interrupted_at_s=stop.sim_time_s, complete=False)
    write_outputs(out_dir, scenario, logs, summary, plots=False, run_log=run_log)
    del logs
    run_log.remove()
    stop.kept = f"kept the {stop.sim_time_s:.2f} s simulated in {out_dir} (log.npz, summary.json)"
