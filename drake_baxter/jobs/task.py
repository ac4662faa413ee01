"""``drake-baxter task NAME``: a chapter 6 task done by the simulated operator, judged by its detector.

The task's scenario (diagrams/task_*.yaml, or ``--scenario``) runs with every driven stylus handed to
a SimulatedOperator (systems/simulated_operator.py) doing the task's plan (tasks/plans.py) through
the Omnis only. The run ends when the success detector (tasks/success.py) has held without a break for
``SUCCESS_HOLD_S`` (tasks/judge.py), when the operator has given up (plus ``GIVE_UP_GRACE_S``), or at the timeout.
It writes what ``simulate`` writes (log.npz, summary.json, the plots) and ``task.json``: success,
completion_time_s (the time the detector started holding for good), the collisions counted from the
plant's contacts, the failures (as the thesis counted them: each start-over after a drop or a reach that
got stuck, and giving up), drops and retries,
each step's start and duration, and the tracking metrics of the summary; and ``task.png``, the steps
over time with the task object's distance to its goal.
"""

from __future__ import annotations

import argparse
import copy
from pathlib import Path

import numpy as np

from drake_baxter.analysis.run_metrics import summarize
from drake_baxter.console.live import LiveConsole, scenario_with_cameras
from drake_baxter.devices.operator_mind import OperatorMind
from drake_baxter.errors import ConfigurationError, DrakeBaxterError, Interrupted, SimulationDiverged, signals_deferred
from drake_baxter.figures import plt
from drake_baxter.jobs.fixes import sweep_scenario
from drake_baxter.jobs.simulate import write_outputs
from drake_baxter.numerics.operator_model import OperatorParams
from drake_baxter.outputs import RunFolder, contained_path, write_json
from drake_baxter.runs.log import PARTS_NAME, ChunkedRunLog
from drake_baxter.runs.loop import fixed_steps, run_logged
from drake_baxter.runs.scenario_run import scene_collisions
from drake_baxter.scenario import MAX_LINK_DELAY_S, as_flag_error, load_scenario, oriented_boxes
from drake_baxter.stations.arm_log import robot_side_signals
from drake_baxter.stations.teleop import build_teleop_diagram
from drake_baxter.systems.simulated_operator import OPERATOR_RATE_HZ, SimulatedOperator
from drake_baxter.systems.stylus_port import PortStylus
from drake_baxter.tasks.catalog import TASKS, task_named
from drake_baxter.tasks.judge import CHECK_S, TaskJudge
from drake_baxter.validation import is_whole_multiple, nonnegative_finite, port_number, positive_finite

__all__ = [
    "COMMAND",
    "GIVE_UP_GRACE_S",
    "TIMEOUT_S",
    "add_arguments",
    "run",
    "run_task",
    "run_to_folder",
    "task_report",
    "task_scenario",
]

COMMAND = "task"
#: After giving up, the run goes on this long (a last chance for the detector) [s].
GIVE_UP_GRACE_S = 2.0
#: The default time limit of a task [s] (the thesis's people took 331 to 503 s on average).
TIMEOUT_S = 240.0
#: The wiring the task runs with by default: the recommended one (docs/rate_mismatch.md).
DEFAULT_FIX = "own_command"


def task_scenario(
    name: str,
    scenario_path: str | None = None,
    overlay: str | None = None,
    *,
    seed: int = 0,
    method: str | None = None,
    fix: str = DEFAULT_FIX,
    haptic_hz: float | None = None,
    robot_hz: float | None = None,
    delay_ms: float | None = None,
    timeout_s: float = TIMEOUT_S,
):
    """The validated scenario of task ``name`` with the command line's choices applied (the sweep's
    wiring, sweep_scenario, for ``fix``, the rates and the delay)."""
    import dataclasses

    spec_ = task_named(name)
    base = load_scenario(scenario_path or spec_.scenario_path, overlay=overlay)
    if not isinstance(seed, int) or seed < 0:
        raise ConfigurationError(f"--seed {seed!r}: must be a whole number >= 0")
    if not (isinstance(timeout_s, (int, float)) and 0 < timeout_s <= 3600):
        raise ConfigurationError(f"--timeout {timeout_s!r}: must be in (0, 3600] s")
    # Checked here under the flags' names (the sweep's checks would name its own fields).
    for value, flag, check in ((haptic_hz, "--haptic-hz", positive_finite), (robot_hz, "--robot-hz", positive_finite)):
        if value is not None:
            check(value, flag)
    if delay_ms is not None:  # its bound in the flag's own unit (the scenario's is in seconds)
        nonnegative_finite(delay_ms, "--delay-ms", maximum=1e3 * MAX_LINK_DELAY_S)
    if method is not None:
        base = dataclasses.replace(base, planner=dataclasses.replace(base.planner, method=method))
    # `is None`, not `or`: --haptic-hz 0 is a bad rate to refuse, not the default.
    try:
        scenario = sweep_scenario(
            base,
            base.omni.rate_hz if haptic_hz is None else haptic_hz,
            base.robot.command_rate_hz if robot_hz is None else robot_hz,
            base.command_link.delay_s * 1e3 if delay_ms is None else delay_ms,
            fix,
            duration_s=float(timeout_s),
        )
    except ConfigurationError as error:  # named by the flag that set the field (issue 25)
        flags = {
            "omni.rate_hz": f"--haptic-hz {haptic_hz:g}" if haptic_hz is not None else None,
            "robot.command_rate_hz": f"--robot-hz {robot_hz:g}" if robot_hz is not None else None,
            "robot.state_rate_hz": f"--robot-hz {robot_hz:g}" if robot_hz is not None else None,
            "command_link.delay_s": f"--delay-ms {delay_ms:g}" if delay_ms is not None else None,
            "feedback_link.delay_s": f"--delay-ms {delay_ms:g}" if delay_ms is not None else None,
        }
        raise as_flag_error(error, {path: flag for path, flag in flags.items() if flag}) from None
    return dataclasses.replace(scenario, name=f"{base.name}_seed{seed}", random_seed=seed)


def _plant_parts(handles):
    robot = handles.stations["robot"]
    return handles.plant, robot.GetSubsystemByName("scene_graph") if robot.HasSubsystemNamed("scene_graph") else None


def run_task(
    name: str,
    scenario,
    *,
    seed: int = 0,
    params=None,
    meshcat=None,
    progress: bool = True,
    log_dir: Path | None = None,
    console=None,
) -> dict:
    """Runs task ``name`` on ``scenario`` (task_scenario's) with the operator seeded by ``seed``, its log
    streamed into ``log_dir`` (None: no log); returns {"handles", "mind", "run_log", "wall_s", "judge",
    "end_t", "interrupted", "diverged"}: the signal's name if one stopped the run, and what went
    non-finite if the physics did (errors.divergence's message), else None. ``console`` (a LiveConsole,
    ``--console``): the operator's console watches the run (cameras, bars, head keys, Escape stops)."""
    from pydrake.systems.analysis import ApplySimulatorConfig, Simulator
    from tqdm import tqdm

    spec_ = task_named(name)
    sides = [arm.side for arm in scenario.arms]
    if sorted(sides) != ["left", "right"]:
        raise ConfigurationError(f"task {name} needs both arms; the scenario drives {sides}")
    operator_box = {}

    def extras(builder, stations):
        plant = stations["robot"].GetSubsystemByName("plant")
        judge = TaskJudge(name, scenario, plant, stations["robot"].GetSubsystemByName("scene_graph"))
        omni = scenario.omni
        mind = OperatorMind(
            spec_.plan(judge.facts),
            sides,
            omni.R_BD(),
            omni.linear_gain,
            omni.angular_gain,
            params or OperatorParams(),
            np.random.default_rng(seed),
            obstacles=[entry.name for entry in scenario.scene.objects if not entry.target],
        )
        bodies = {k: body.index() for k, body in judge.bodies.items()}
        operator = builder.AddNamedSystem("simulated_operator", SimulatedOperator(mind, bodies, OPERATOR_RATE_HZ))
        robot, station = stations["robot"], stations["operator"]
        builder.Connect(robot.GetOutputPort("body_poses"), operator.GetInputPort("body_poses"))
        for side in sides:
            builder.Connect(robot.GetOutputPort(f"{side}.X_WTool"), operator.GetInputPort(f"{side}.X_WTool"))
            builder.Connect(
                robot.GetOutputPort(f"{side}.gripper_state"), operator.GetInputPort(f"{side}.gripper_state")
            )
            builder.Connect(operator.GetOutputPort(f"{side}.stylus"), station.GetInputPort(f"{side}.stylus"))
        operator_box.update(operator=operator, judge=judge)
        if console is not None:
            console.add_to(builder, stations)

    # The operator's stylus changes every 1/OPERATOR_RATE_HZ: the Omni samples it in blocks when that is
    # a whole number of its ticks, else (an Omni slower than the operator, thesis_system's) at each tick.
    # With omni.device_model the force moves the tip between the operator's updates: no blocks.
    held = 1.0 / OPERATOR_RATE_HZ
    held = held if is_whole_multiple(held, 1.0 / scenario.omni.rate_hz) and not scenario.omni.device_model else None
    handles = build_teleop_diagram(
        scenario,
        meshcat=meshcat,
        styluses={side: PortStylus(held) for side in sides},
        extras=extras,
        log=log_dir is not None,
    )
    operator, judge = operator_box["operator"], operator_box["judge"]
    simulator = Simulator(handles.diagram)
    ApplySimulatorConfig(scenario.simulator, simulator)
    if meshcat is not None:
        simulator.set_target_realtime_rate(1.0)
    context = simulator.get_mutable_context()
    handles.set_initial_state(context)
    operator_context = operator.GetMyContextFromRoot(context)
    boxes = oriented_boxes(scenario)
    run_log = None
    if log_dir is not None:
        run_log = ChunkedRunLog(
            log_dir,
            handles.loggers,
            lambda side, signals: robot_side_signals(side, signals["state"][:, :7], scenario, boxes),
        )
    watch = _TaskWatch(
        judge,
        operator,
        context,
        tqdm(
            total=scenario.duration_s,
            unit="sim s",
            desc=name,
            disable=not progress,
            bar_format="{l_bar}{bar}| {n:.1f}/{total:.0f} sim s [{elapsed}] {postfix}",
        ),
    )
    try:
        after_step = watch
        if console is not None:  # the console's head keys, Escape and status between steps
            import time

            started = time.monotonic()

            def after_step(t):
                return watch(t) or console.watch(handles, context, time.monotonic() - started)

        end = run_logged(
            context,
            fixed_steps(simulator, scenario.duration_s, CHECK_S),
            scenario.duration_s,
            run_log,
            start=simulator.Initialize,
            after_step=after_step,
            detail=judge.far_objects,
        )
    finally:
        watch.bar.close()
    return {
        "handles": handles,
        "mind": operator.mind(operator_context),
        "run_log": run_log,
        "wall_s": end.wall_s,
        "judge": judge,
        "end_t": end.t,
        "interrupted": end.interrupted,
        "diverged": end.diverged,
    }


class _TaskWatch:
    """After each step of a task run (in the root ``context``): the judge's check, the operator's
    giving up, the progress bar. A call returns why the run stops ("task done", "gave up"), else None."""

    def __init__(self, judge, operator, context, bar):
        self.judge, self.operator, self.context, self.bar = judge, operator, context, bar
        self.operator_context = operator.GetMyContextFromRoot(context)
        self.given_up_t, self.shown, self.steps = None, None, 0

    def __call__(self, t: float) -> str | None:
        self.steps += 1
        self.judge.check(self.context)
        mind = self.operator.mind(self.operator_context)
        if mind.gave_up and self.given_up_t is None:
            self.given_up_t = t
        doing = mind.step.name if mind.step else ("gave up" if mind.gave_up else "done")
        if doing != self.shown:
            self.bar.set_postfix_str(doing, refresh=False)
            self.shown = doing
        if self.steps % 10 == 0:
            self.bar.update(t - self.bar.n)
        if self.judge.done:
            return "task done"
        if self.given_up_t is not None and t - self.given_up_t >= GIVE_UP_GRACE_S - 1e-9:
            return "gave up"
        return None


def step_times(mind, end_t: float) -> list[dict]:
    """Each step the operator started: its name, start and duration [s] (to the next start or the end)."""
    starts = [(t, what[len("start ") :]) for t, what in mind.events if what.startswith("start ")]
    return [
        {"step": name, "start_s": t, "duration_s": (starts[i + 1][0] if i + 1 < len(starts) else end_t) - t}
        for i, (t, name) in enumerate(starts)
    ]


#: summary.json's per-arm safety counters that task.json repeats.
_SAFETY_KEYS = (
    "self_collision_holds",
    "self_collision_held_s",
    "self_contacts",
    "impacts",
    "impact_held_s",
    "peak_impact_ratio",
    "speed_limit_excess_samples",
)


def task_report(name: str, scenario, seed: int, result: dict, summary: dict) -> dict:
    """task.json's content."""
    mind, judge = result["mind"], result["judge"]
    return {
        "task": name,
        "scenario": scenario.name,
        "seed": seed,
        "method": scenario.planner.method,
        "joint_feedback": scenario.planner.joint_feedback,
        "haptic_hz": scenario.omni.rate_hz,
        "robot_hz": scenario.robot.command_rate_hz,
        "delay_ms": 1e3 * scenario.command_link.delay_s,
        "success": judge.done,
        "completion_time_s": judge.success_t if judge.done else None,
        "interrupted": result.get("interrupted"),
        "diverged": result.get("diverged"),
        "simulated_s": result["end_t"],
        "wall_s": result["wall_s"],
        "realtime_rate": result["end_t"] / result["wall_s"] if result["wall_s"] > 0 else 0.0,
        "collisions": (summary.get("collisions") or {}).get("collision_episodes", 0),
        "collision_detail": summary.get("collisions"),
        # As the thesis counted them: each time the task had to be started over (a retry), or was abandoned.
        "failures": mind.retries + (1 if mind.gave_up else 0),
        "stuck_reaches": mind.stuck,
        "gave_up": mind.gave_up,
        "drops": mind.drops,
        "retries": mind.retries,
        "steps": step_times(mind, result["end_t"]),
        "events": [{"t": t, "what": what} for t, what in mind.events],
        "obstacles_moved_m": judge.obstacles_moved(scenario),
        "tracking": {
            side: {
                "max_error_mm": 1e3 * arm["max_tracking_error_m"],
                "rms_error_mm": 1e3 * arm["rms_tracking_error_m"],
                "lag_ms": 1e3 * arm["lag_s"],
                "vibrating": arm["vibrating"],
                "limit_violations": arm["limit_violations"],
            }
            for side, arm in summary.get("arms", {}).items()
        },
        # Baxter's own safety (docs/safety.md): self-collision holds and impacts, per arm.
        "safety": {
            side: {key: arm[key] for key in _SAFETY_KEYS if key in arm} for side, arm in summary.get("arms", {}).items()
        },
    }


def plot_task(out: Path, report: dict, trace: list, objects=("white_bottle",)) -> Path:
    """task.png: the steps on a time line (one row per arm; a step of both arms in both) over the
    ``objects``' heights (and the door's angle when there is a door); ``trace`` is a TaskJudge's."""
    fig, (steps_ax, obj_ax) = plt.subplots(2, 1, figsize=(10, 5), sharex=True, height_ratios=[1, 2])
    for i, entry in enumerate(report["steps"]):
        rows = {"right": [1], "left": [0]}.get(entry["step"].split(":")[0], [0, 1])
        for row in rows:
            steps_ax.barh(row, entry["duration_s"], left=entry["start_s"], color=f"C{i % 10}", edgecolor="k")
    steps_ax.set_yticks([0, 1], ["left", "right"])
    steps_ax.set_title(
        f"{report['task']} (seed {report['seed']}): "
        + (f"done at {report['completion_time_s']:.1f} s" if report["success"] else "not done")
    )
    t = np.array([entry[0] for entry in trace])
    if len(t):
        for name in objects:
            obj_ax.plot(t, 100 * np.array([entry[2][name][2] for entry in trace]), label=f"{name} height [cm]")
        ok = np.array([entry[1] for entry in trace], dtype=float)
        obj_ax.fill_between(
            t, obj_ax.get_ylim()[0], obj_ax.get_ylim()[1], where=ok > 0, color="g", alpha=0.2, label="detector holds"
        )
        obj_ax.legend(loc="upper left")
        if trace[0][3] is not None:  # the cabinet's door
            door_ax = obj_ax.twinx()
            door_ax.plot(t, np.degrees([entry[3] for entry in trace]), "k--", label="door angle [deg]")
            door_ax.legend(loc="upper right")
    obj_ax.set_xlabel("t [s]")
    path = out / "task.png"
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def add_arguments(parser: argparse.ArgumentParser) -> None:

    parser.add_argument("name", choices=list(TASKS), help="the task, by the thesis's name")
    parser.add_argument("--seed", type=int, default=0, help="seeds the operator (tremor) and the links")
    parser.add_argument("--method", help="planner.method (default: the scenario's)")
    parser.add_argument(
        "--fix", default=DEFAULT_FIX, help=f"the wiring, as sweep --fix (default {DEFAULT_FIX}; none: the thesis's)"
    )
    parser.add_argument("--haptic-hz", type=float, help="the Omni's rate [Hz]")
    parser.add_argument("--robot-hz", type=float, help="the robot's command and state rate [Hz]")
    parser.add_argument("--delay-ms", type=float, help="each link's one-way delay [ms]")
    parser.add_argument(
        "--timeout", type=float, default=TIMEOUT_S, help=f"simulated time limit [s] (default {TIMEOUT_S:g})"
    )
    parser.add_argument("--meshcat", action="store_true", help="serve the scene in Meshcat, in real time")
    parser.add_argument(
        "--console",
        action="store_true",
        help="also serve the operator's console (implies --meshcat; "
        "the scenario's cameras, or the three at their defaults; docs/console.md)",
    )
    parser.add_argument(
        "--console-port",
        type=int,
        default=0,
        help="the console's port (default 0: any free one; it listens on 127.0.0.1 only)",
    )
    parser.add_argument("--out", help="output folder (default: out/task_<name>_seed<N>)")
    parser.add_argument("--force", action="store_true", help="replace the run the output folder holds")


def run_to_folder(
    name: str, scenario, seed: int, out: Path, *, force: bool = False, meshcat=None, progress: bool = True, console=None
) -> dict:
    """Runs task ``name`` (run_task) into the run folder ``out`` (RunFolder: log, summary, plots,
    task.json, task.png); returns task.json's content. An interruption or a divergence raises after
    the run so far is written."""

    with RunFolder(out, COMMAND, force=force, meta={"task": name, "seed": seed}) as folder:
        result = run_task(
            name,
            scenario,
            seed=seed,
            meshcat=meshcat,
            progress=progress,
            log_dir=folder.path / PARTS_NAME,
            console=console,
        )
        with signals_deferred():  # a second Ctrl-C must not cut the results short
            ran = copy.deepcopy(scenario)
            ran.duration_s = result["end_t"]
            logs = result["run_log"].finish()
            try:
                summary = summarize(ran, logs, result["wall_s"], collisions=scene_collisions(result["handles"]))
            except DrakeBaxterError:
                summary = {"scenario": ran.name, "duration_s": ran.duration_s, "arms": {}}
            write_outputs(folder.path, ran, logs, summary, run_log=result["run_log"])
            del logs
            result["run_log"].remove()
            report = task_report(name, ran, seed, result, summary)
            write_json(folder.path / "task.json", report)
            plot_task(folder.path, report, result["judge"].trace, [entry.name for entry in scenario.scene.objects])
        if result["interrupted"]:
            raise Interrupted(result["interrupted"], f"kept the {result['end_t']:.1f} s run so far in {out}")
        if result["diverged"]:
            raise SimulationDiverged(f"{result['diverged']}; kept the run so far in {out}")
    return report


def run(args: argparse.Namespace) -> int:

    scenario = task_scenario(
        args.name,
        args.scenario,
        args.scenario_text,
        seed=args.seed,
        method=args.method,
        fix=args.fix,
        haptic_hz=args.haptic_hz,
        robot_hz=args.robot_hz,
        delay_ms=args.delay_ms,
        timeout_s=args.timeout,
    )
    out = Path(args.out) if args.out else contained_path("out", f"task_{args.name}_seed{args.seed}", "task name")
    meshcat = console = None
    if getattr(args, "console", False):  # before Meshcat starts
        port_number(args.console_port, "--console-port")
    if getattr(args, "console", False) and scenario.head_pan_commands:
        raise ConfigurationError(
            "--console pans the head from its keys: the scenario's head_pan_commands cannot be used with it"
        )
    if args.meshcat or getattr(args, "console", False):
        from pydrake.geometry import StartMeshcat

        meshcat = StartMeshcat()
        print(f"drake-baxter task: Meshcat is serving the scene at {meshcat.web_url()}", flush=True)
    if getattr(args, "console", False):  # the simulated operator drives the arms: the page's keys pan the head
        scenario = scenario_with_cameras(scenario)
        console = LiveConsole(
            scenario.cameras,
            [arm.side for arm in scenario.arms],
            [],
            meshcat_url=meshcat.web_url(),
            port=args.console_port,
            safety=scenario.safety,
            head_rate_hz=scenario.robot.command_rate_hz,
        )
        console.start()
        print(f"drake-baxter task: the operator's console is at {console.server.url}", flush=True)
    try:
        report = run_to_folder(args.name, scenario, args.seed, out, force=args.force, meshcat=meshcat, console=console)
    finally:
        if console is not None:
            console.stop()
    verdict = f"done in {report['completion_time_s']:.1f} s" if report["success"] else "NOT done"
    print(
        f"{args.name} (seed {args.seed}): {verdict}; collisions {report['collisions']}, failures {report['failures']}, "
        f"drops {report['drops']}, retries {report['retries']}; {report['simulated_s']:.1f} s simulated at "
        f"{report['realtime_rate']:.2f}x real time; wrote {out}/task.json, task.png and the run's log and plots"
    )
    return 0
