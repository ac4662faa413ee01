"""Builds and simulates a teleoperation scenario with its log streamed to disk: the run every job shares.

:func:`run_streaming` streams the log into a folder (runs.log: parts of ``chunk_s`` simulated
seconds, the sinks emptied after each) through the one logged advance (runs.loop.run_logged);
:func:`run_scenario` does so through a temporary folder and returns the logs in memory. It lives
below the jobs and the analyses so both can run a scenario (``simulate``, ``sweep``, ``bench``, the
rate-control wall's diagram checks).
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
from tqdm import tqdm

from drake_baxter.errors import Interrupted, SimulationDiverged
from drake_baxter.numerics.contact_episodes import collision_metrics
from drake_baxter.runs.log import LOG_CHUNK_S, PARTS_NAME, ChunkedRunLog, read_parts
from drake_baxter.runs.loop import fixed_steps, run_logged
from drake_baxter.scenario import Scenario, oriented_boxes
from drake_baxter.stations.arm_log import ArmLog, robot_side_signals
from drake_baxter.stations.teleop import TeleopDiagram, build_teleop_diagram
from drake_baxter.validation import positive_finite

__all__ = ["InterruptedRun", "run_scenario", "run_streaming", "scene_collisions"]

#: Simulated seconds per progress-bar step.
_PROGRESS_STEP_S = 0.25


class InterruptedRun(Interrupted):
    """A signal stopped the simulation: what was logged up to ``sim_time_s`` [s] comes with it, as
    ``run_log`` (streamed, drained to the interruption) and, from run_scenario, ``logs`` (in memory)."""

    def __init__(self, stop: KeyboardInterrupt, run_log: ChunkedRunLog, wall_s: float, sim_time_s: float):
        super().__init__(getattr(stop, "signal_name", "SIGINT"), getattr(stop, "kept", ""))
        self.run_log, self.wall_s, self.sim_time_s = run_log, wall_s, sim_time_s
        self.logs: dict[str, ArmLog] = {}


def run_scenario(
    scenario: Scenario,
    *,
    meshcat=None,
    progress: bool | None = None,
    realtime_rate: float = 0.0,
    planner_batches: bool = True,
    chunk_s: float = LOG_CHUNK_S,
) -> tuple[dict[str, ArmLog], float]:
    """Builds and simulates ``scenario``; returns the per-arm logs (in memory) and the wall time [s]
    (from Initialize to the end; building the diagram is not counted). The log streams through a
    temporary folder (run_streaming). ``planner_batches``: see build_teleop_diagram. A signal
    (KeyboardInterrupt) during the run raises InterruptedRun with the logs so far."""
    with tempfile.TemporaryDirectory(prefix="drake-baxter-log.") as folder:
        try:
            run_log, wall, _ = run_streaming(
                scenario,
                Path(folder) / PARTS_NAME,
                meshcat=meshcat,
                progress=progress,
                realtime_rate=realtime_rate,
                planner_batches=planner_batches,
                chunk_s=chunk_s,
            )
        except InterruptedRun as stop:
            stop.logs = read_parts(stop.run_log.folder) if stop.run_log.parts else {}
            raise
        return read_parts(run_log.folder), wall


def run_streaming(
    scenario: Scenario,
    log_dir: Path,
    *,
    meshcat=None,
    progress: bool | None = None,
    realtime_rate: float = 0.0,
    planner_batches: bool = True,
    chunk_s: float = LOG_CHUNK_S,
) -> tuple[ChunkedRunLog, float, dict | None]:
    """Builds and simulates ``scenario``, its log streamed into ``log_dir`` (new or empty) in parts of
    ``chunk_s`` simulated seconds; returns the drained ChunkedRunLog (not finished), the wall time
    [s] as run_scenario does, and with a scene the collisions the plant's contacts counted
    (:func:`scene_collisions`), else None. A signal raises InterruptedRun with the log drained to that moment."""
    positive_finite(chunk_s, "chunk_s")
    handles: TeleopDiagram = build_teleop_diagram(scenario, meshcat=meshcat, planner_batches=planner_batches)
    simulator = Simulator(handles.diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    if realtime_rate:
        simulator.set_target_realtime_rate(realtime_rate)
    context = simulator.get_mutable_context()
    handles.set_initial_state(context)
    boxes = oriented_boxes(scenario)
    run_log = ChunkedRunLog(
        log_dir,
        handles.loggers,
        lambda side, signals: robot_side_signals(side, signals["state"][:, :7], scenario, boxes),
    )
    duration = scenario.duration_s
    if progress is None:
        progress = duration > 3.0
    advance = fixed_steps(simulator, duration, min(chunk_s, _PROGRESS_STEP_S) if progress else chunk_s)
    # No bar at all without progress: even a disabled tqdm makes a multiprocessing lock, which a sweep's
    # worker stopped by a signal would leak.
    bar = (
        tqdm(
            total=duration,
            unit="sim s",
            desc=scenario.name,
            bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} sim s [{elapsed}<{remaining}]",
        )
        if progress
        else None
    )

    def shown(t: float) -> None:
        bar.update(t - bar.n)

    try:
        end = run_logged(
            context,
            advance,
            duration,
            run_log,
            chunk_s=chunk_s,
            start=simulator.Initialize,
            after_step=shown if progress else None,
        )
    except BaseException:
        if run_log.parts == 0:  # a run that failed before logging leaves no empty folder behind
            run_log.remove()
        raise
    finally:
        if bar is not None:
            bar.close()
    if end.signal is not None:
        raise InterruptedRun(end.signal, run_log, end.wall_s, end.t)
    if end.diverged:
        if run_log.parts == 0:
            run_log.remove()
        raise SimulationDiverged(end.diverged)
    return run_log, end.wall_s, scene_collisions(handles)


def scene_collisions(handles: TeleopDiagram) -> dict | None:
    """The collision episodes of a run with a scene (the robot station's ContactRecorder), else None."""
    robot = handles.stations["robot"]
    if not robot.HasSubsystemNamed("contact_recorder"):
        return None
    return collision_metrics(*robot.GetSubsystemByName("contact_recorder").samples())
