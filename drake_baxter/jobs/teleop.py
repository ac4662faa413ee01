"""``drake-baxter teleop``: a person at the controls, in Meshcat, in real time.

Serves the scenario's scene in Meshcat (the URL is printed; default port 7000) and runs the
teleoperation diagram paced to the wall clock, with the arms' styluses driven by a live input
(the page's keyboard or gamepad, a SpaceMouse) or by the scenario's scripts, mapped to the arms by
a dual-arm mode (:mod:`drake_baxter.devices.arm_modes`). It runs until Escape (or the page's Stop
button), ``--duration``, or a signal; with no browser connected it still runs, paced, and records.

Every second it prints the achieved real-time rate (simulated over wall time of that second), how
far the simulation is behind the wall clock, and the device ticks that ran late (reached more than
one device period after their wall time, from a PacingMonitor at the Omni's rate); more than
BEHIND_LIMIT_S (0.1 s) behind is "not keeping up", said on the terminal and on the page (the status
line in the control panel), never silently, and in the summary (``live.kept_up``, ``max_behind_s``). At the end it
writes what ``simulate``
writes (log.npz, summary.json with a ``live`` section, plots) into ``--out``, and with ``--record
FILE`` the stylus recording (:mod:`drake_baxter.devices.recording`) and, beside the outputs,
``replay.yaml``: the scenario that plays the recording back through ``drake-baxter simulate``.
"""

from __future__ import annotations

import argparse
import copy
import math
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump_typed

from drake_baxter.analysis.run_metrics import summarize
from drake_baxter.console.live import LiveConsole, scenario_with_cameras
from drake_baxter.devices import arm_modes
from drake_baxter.devices.live_input import LiveStylus
from drake_baxter.devices.meshcat_input import (
    STOP_BUTTON,
    SWITCH_BUTTON,
    Clicks,
    GamepadDevice,
    KeyboardDevice,
    key_map_text,
)
from drake_baxter.devices.recording import RecordingWriter, StylusRecorder
from drake_baxter.devices.spacemouse import SpaceMouseDevice, open_spacemouse
from drake_baxter.errors import ConfigurationError, DrakeBaxterError, Interrupted, SimulationDiverged
from drake_baxter.jobs.link_common import PacedRun, PacingMonitor
from drake_baxter.jobs.simulate import write_outputs
from drake_baxter.outputs import RunFolder, check_output_file, check_outside_folder, contained_path, write_text
from drake_baxter.robot.model import READY_POSE
from drake_baxter.runs.log import ChunkedRunLog
from drake_baxter.runs.loop import run_logged
from drake_baxter.runs.scenario_run import scene_collisions
from drake_baxter.scenario import (
    CAMERA_NAMES,
    MAX_DURATION_S,
    MAX_LOG_SAMPLES,
    ArmConfig,
    CameraConfig,
    Scenario,
    load_scenario,
    oriented_boxes,
    validate,
)
from drake_baxter.stations.arm_log import robot_side_signals
from drake_baxter.stations.live_display import LiveDisplay
from drake_baxter.stations.operator import styluses_of
from drake_baxter.stations.teleop import build_teleop_diagram
from drake_baxter.systems.camera_video import CameraVideoRecorder, video_path
from drake_baxter.tasks.catalog import task_named
from drake_baxter.tasks.judge import CHECK_S, TaskJudge
from drake_baxter.validation import port_number, positive_finite

__all__ = ["ARM_CHOICES", "INPUTS", "add_arguments", "live_scenario", "run"]

COMMAND = "teleop"
INPUTS = ("keyboard", "gamepad", "spacemouse", "script")
ARM_CHOICES = {"right": ["right"], "left": ["left"], "both": ["right", "left"]}
DEFAULT_MESHCAT_PORT = 7000
#: Meshcat's publish period in a live run [s]: 30 frames a second look smooth, and each frame costs
#: the simulation's process its messages to every open page.
MESHCAT_PERIOD_S = 1.0 / 30.0
#: A run this far behind the wall clock [s] does not keep up: the operator sees the arm answer that late
#: (a second slower than real time that is made up in the next is not reported).
BEHIND_LIMIT_S = 0.1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--input", choices=INPUTS, default="keyboard", help="what drives the styluses")
    parser.add_argument("--arms", choices=list(ARM_CHOICES), default="both", help="the arms to drive")
    parser.add_argument(
        "--mode",
        choices=arm_modes.MODES,
        default="independent",
        help="how devices map to arms (mirror, coupled and switch need --arms both)",
    )
    parser.add_argument(
        "--record",
        metavar="FILE",
        help="write the stylus recording here (see replay.yaml); with "
        "cameras (--console) also each camera's video beside it, FILE's stem.CAMERA.mp4",
    )
    parser.add_argument("--duration", type=float, help="stop after this much time [s] (default: until Escape)")
    parser.add_argument(
        "--port", type=int, default=DEFAULT_MESHCAT_PORT, help="Meshcat's port (default 7000; 0: any free one)"
    )
    parser.add_argument(
        "--meshcat-host",
        default="127.0.0.1",
        metavar="HOST",
        help="the address Meshcat listens on (default 127.0.0.1: this machine only; Meshcat has no "
        "password and its page's keyboard drives the arms, so '*' or 0.0.0.0 lets anyone on the "
        "network drive them)",
    )
    parser.add_argument("--out", help="output folder (default: out/<scenario name>_teleop)")
    parser.add_argument("--force", action="store_true", help="replace the run the output folder (and --record) holds")
    parser.add_argument(
        "--task",
        help="a chapter 6 task (its scene, unless --scenario; its success detector ends the "
        "session and goes in summary.json): grip-a-bottle, ...",
    )
    parser.add_argument(
        "--console",
        action="store_true",
        help="serve the operator's console (cameras, IR bars, forces, "
        "keys; docs/console.md): the scenario's cameras, or the three at their defaults",
    )
    parser.add_argument(
        "--console-every-frame",
        action="store_true",
        help="with --console: render every camera frame (default: only the frames an open page will be sent)",
    )
    parser.add_argument(
        "--console-port",
        type=int,
        default=0,
        help="the console's port (default 0: any free one; it listens on 127.0.0.1 only)",
    )


def live_scenario(scenario: Scenario, sides, mode: str, duration_s: float | None) -> Scenario:
    """The scenario of a live run: the driven ``sides`` (an arm the scenario lacks starts at its ready
    pose), mirror's second arm at the mirror image of the first, coupled's flag, and the duration
    (``duration_s`` or as long as the log allows)."""
    arm_modes.device_count(mode, sides)  # a mode that needs both arms says so first
    scenario = copy.deepcopy(scenario)
    arms = {arm.side: arm for arm in scenario.arms}
    scenario.arms = [arms.get(side) or ArmConfig(side=side, q0=_ready(side)) for side in sides]
    if mode == "mirror":
        first, second = scenario.arms
        mirrored = arm_modes.mirrored_joint_angles(first.q0).tolist()
        if not np.allclose(mirrored, second.q0, atol=1e-12):
            print(
                f"drake-baxter {COMMAND}: mirror: the {second.side} arm starts at the mirror image of the "
                f"{first.side} arm's q0 {np.round(first.q0, 3).tolist()}",
                flush=True,
            )
            second.q0 = mirrored
    scenario.coupled_arms = mode == "coupled"
    # A person at the keys: Baxter's own avoidance (the arms against each other and against the torso, pedestal
    # and head's hulls), contact safety and speed-limited joint controller (docs/safety.md).
    scenario.safety.collision_avoidance = scenario.safety.speed_governor = scenario.safety.contact_safety = True
    scenario.safety.check_body = True
    longest = min(MAX_DURATION_S, MAX_LOG_SAMPLES / scenario.log_rate_hz)
    if duration_s is None:
        scenario.duration_s = longest
    else:
        scenario.duration_s = positive_finite(duration_s, "--duration")
        if scenario.duration_s > longest:
            raise ConfigurationError(
                f"--duration {duration_s:g}: at most {longest:g} s at log_rate_hz = {scenario.log_rate_hz:g} Hz"
            )
    try:
        return validate(scenario)
    except ConfigurationError as error:
        raise ConfigurationError(f"--arms/--mode: {error}") from None


def _ready(side: str) -> list[float]:

    return READY_POSE[side].tolist()


def _start_meshcat(port: int, host: str = "127.0.0.1"):
    from pydrake.geometry import Meshcat, MeshcatParams

    port_number(port, "--port")
    if host not in ("127.0.0.1", "localhost", "::1"):
        print(
            f"drake-baxter {COMMAND}: warning: --meshcat-host {host}: Meshcat has no password and its page's "
            "keyboard drives the arms; anyone who can reach this address can drive them",
            file=sys.stderr,
            flush=True,
        )
    try:
        return Meshcat(MeshcatParams(host=host, port=port))
    except RuntimeError as error:
        raise ConfigurationError(
            f"--port {port}: Meshcat cannot listen there ({error}); is another Meshcat "
            "or program using it? Pick another --port"
        ) from None


def _devices(input_name: str, mode: str, sides, meshcat, timeout_s: float):
    """The guarded live devices of ``input_name`` for ``mode`` (independent: in the order of ``sides``)."""

    count = arm_modes.device_count(mode, sides)
    if input_name == "keyboard":
        switch = Clicks(meshcat, f"{SWITCH_BUTTON[0]} T", SWITCH_BUTTON[1]) if mode == "switch" else None
        # One device: the WASD half; two: WASD drives the left arm, IJKL the right one.
        halves = ["WASD"] if count == 1 else ["IJKL" if side == "right" else "WASD" for side in sides]
        devices = [KeyboardDevice(meshcat, half, switch=switch) for half in halves]
    elif input_name == "gamepad":
        roles = ["single"] if count == 1 else list(sides)
        devices = [GamepadDevice(meshcat, role) for role in roles]
    else:  # spacemouse
        if count != 1:
            raise ConfigurationError(
                "--input spacemouse is one device: use --arms right or left, or --mode mirror, coupled or switch"
            )
        devices = [SpaceMouseDevice(open_spacemouse())]
    return [LiveStylus(device, timeout_s=timeout_s) for device in devices]


def _console(args, scenario: Scenario, meshcat):
    """The scenario with cameras (the three at their defaults if it has none) and its LiveConsole, serving."""

    if scenario.head_pan_commands:
        raise ConfigurationError(
            "--console pans the head from its keys: the scenario's head_pan_commands "
            "(a replay's) cannot be used with it"
        )
    if not scenario.cameras:
        scenario = copy.deepcopy(scenario)
        scenario.cameras = [CameraConfig(name=name) for name in CAMERA_NAMES]
        scenario = validate(scenario)
    sides = [arm.side for arm in scenario.arms]
    count = arm_modes.device_count(args.mode, sides)
    halves = ["WASD"] if count == 1 else ["IJKL" if side == "right" else "WASD" for side in sides]
    console = LiveConsole(
        scenario.cameras,
        sides,
        halves,
        meshcat_url=meshcat.web_url(),
        port=args.console_port,
        every_frame=getattr(args, "console_every_frame", False),
        safety=scenario.safety,
        head_rate_hz=scenario.robot.command_rate_hz,
    )
    console.start()
    return scenario, console


def _styluses(args, scenario: Scenario, meshcat, console=None):
    sides = [arm.side for arm in scenario.arms]
    R_BD = scenario.omni.R_BD()
    if args.input == "script":
        scripted = styluses_of(scenario)
        devices = [scripted[side] for side in sides][: arm_modes.device_count(args.mode, sides)]
        return arm_modes.styluses_for_mode(args.mode, sides, devices, R_BD), []
    if console is not None:
        devices = [LiveStylus(device, timeout_s=scenario.planner.command_timeout_s) for device in console.devices()]
    else:
        devices = _devices(args.input, args.mode, sides, meshcat, scenario.planner.command_timeout_s)
    return arm_modes.styluses_for_mode(args.mode, sides, devices, R_BD), devices


def run(args: argparse.Namespace) -> int:
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration > 0):
        raise ConfigurationError(f"--duration {args.duration!r}: must be a positive number of seconds")
    task = getattr(args, "task", None)
    if task is not None:
        base = load_scenario(args.scenario or task_named(task).scenario_path, overlay=args.scenario_text)
    else:
        base = load_scenario(args.scenario, overlay=args.scenario_text)
    scenario = live_scenario(base, ARM_CHOICES[args.arms], args.mode, args.duration)
    out = Path(args.out) if args.out else contained_path("out", f"{scenario.name}_teleop", "scenario field name")
    record = None
    if args.record:
        record = check_output_file(args.record, "--record", force=args.force)
        check_outside_folder(record, "--record", out)
    if getattr(args, "console", False) and args.input != "keyboard":  # refused before Meshcat starts
        raise ConfigurationError("--console reads the keyboard: use --input keyboard (the default)")
    if getattr(args, "console", False):  # refused before Meshcat starts
        port_number(args.console_port, "--console-port")
    if args.input == "script" and args.mode == "switch":  # refused before Meshcat starts
        raise ConfigurationError("--mode switch needs a live --input (a script has no switch key)")
    videos = _video_paths(
        record, scenario, args.force, getattr(args, "console", False)
    )  # checked before Meshcat starts
    meshcat = _start_meshcat(args.port, args.meshcat_host)
    console = None
    if getattr(args, "console", False):
        scenario, console = _console(args, scenario, meshcat)
    styluses, devices = _styluses(args, scenario, meshcat, console)
    with RunFolder(
        out, COMMAND, force=args.force, meta={"scenario": scenario.name, "input": args.input, "mode": args.mode}
    ) as folder:
        writer = None
        if record is not None:
            writer = RecordingWriter(
                record,
                rate_hz=scenario.omni.rate_hz,
                sides=list(styluses),
                backend=args.input,
                mode=args.mode,
                scenario=scenario.name,
            )
            styluses = {side: StylusRecorder(stylus, side, writer) for side, stylus in styluses.items()}
        session, went, recorder = None, None, None
        try:
            if videos:
                recorder = CameraVideoRecorder(scenario.cameras, videos)
            session = LiveSession(
                scenario,
                styluses,
                meshcat,
                devices=devices,
                input_name=args.input,
                mode=args.mode,
                task=task,
                console=console,
                videos=recorder,
            )
            print(f"drake-baxter {COMMAND}: Meshcat is serving the scene at {meshcat.web_url()}", flush=True)
            if console is not None:
                print(f"drake-baxter {COMMAND}: the operator's console is at {console.server.url}", flush=True)
            if args.input == "keyboard":
                halves = sorted({device.device.half for device in devices})
                print(
                    "keys (click the page first; the control panel lists them too):\n" + key_map_text(halves),
                    flush=True,
                )
            went = session.run(folder.path / "log.parts")  # a signal or a divergence ends it; outputs are written
        finally:
            if console is not None:
                console.stop()
            if writer is not None:  # the recording closes at the session's last tick, whatever ended it
                writer.close(session.paced.time if session is not None and session.paced else None)
            if recorder is not None:
                recorder.close()
        summary = session.finish(folder.path, record)
    _print_summary(summary, out, record)
    if recorder is not None:
        print("camera videos: " + ", ".join(str(videos[name]) for name in videos if name not in recorder.errors))
        if recorder.errors:
            raise ConfigurationError("; ".join(recorder.errors.values()) + f" (the session's outputs are in {out})")
    if session.stopped_by in ("SIGINT", "SIGTERM"):
        raise Interrupted(session.stopped_by, f"kept the {summary['duration_s']:.2f} s session in {out}")
    if went is not None:
        raise SimulationDiverged(f"{went}; kept the session so far in {out}")
    return 0


def _video_paths(record, scenario: Scenario, force: bool, console: bool) -> dict:
    """Each camera's video beside the recording (systems/camera_video.video_path), checked; none without
    --record or cameras (``console``: the console's cameras)."""

    if console and record is not None:
        scenario = scenario_with_cameras(scenario)
    if record is None or not scenario.cameras or (record.exists() and not record.is_file()):
        return {}  # no recording, no cameras, or a recording to a device (/dev/null): no videos
    paths = {c.name: video_path(record, c.name) for c in scenario.cameras}
    for path in paths.values():
        check_output_file(path, "--record's camera video", force=force)
    return paths


def _print_summary(summary: dict, out: Path, record) -> None:
    live = summary["live"]
    print(
        f"{COMMAND}: {summary['duration_s']:.1f} s in {live['wall_s']:.1f} s, real-time rate "
        f"{live['realtime_rate']:.3f}, {live['late_ticks']} of {live['device_ticks']} device ticks late"
        + ("" if live["kept_up"] else f" (did NOT keep up: up to {1e3 * live['max_behind_s']:.0f} ms behind)")
    )
    for side, arm in summary["arms"].items():
        print(
            f"  {side}: tracking error max {1000 * arm['max_tracking_error_m']:.1f} mm, contacts {arm['contacts']}, "
            f"limit violations {arm['limit_violations']}"
        )
    if "task" in summary:
        task = summary["task"]
        print(
            f"  {task['task']}: "
            + (f"done at {task['completion_time_s']:.1f} s" if task["success"] else "not done")
            + f", collisions {task['collisions']}"
        )
    print(
        f"wrote {out}/summary.json, {out}/log.npz and the plots"
        + (f"; recording {record}, replay with: drake-baxter simulate --scenario {out}/replay.yaml" if record else "")
    )


class LiveSession:
    """One live run: the diagram with its pacing monitor, the Meshcat page's stop button and status."""

    def __init__(
        self,
        scenario: Scenario,
        styluses: dict,
        meshcat,
        *,
        devices=(),
        input_name: str,
        mode: str,
        task: str | None = None,
        console=None,
        videos=None,
    ):

        self.scenario, self.meshcat, self.devices = scenario, meshcat, list(devices)
        self.console = console
        self.input_name, self.mode = input_name, mode
        self.monitor = PacingMonitor(scenario.omni.rate_hz)

        def extras(builder, stations):
            builder.AddNamedSystem("pacing_monitor", self.monitor)
            if console is not None:
                console.add_to(builder, stations)
            if videos is not None:  # --record's camera videos (systems/camera_video.py)
                builder.AddNamedSystem("camera_videos", videos)
                for c in scenario.cameras:
                    builder.Connect(
                        stations["robot"].GetOutputPort(f"camera.{c.name}.rgb"),
                        videos.GetInputPort(f"camera.{c.name}.rgb"),
                    )

        # The console's gate renders only frames a page will see; the videos keep every frame, so with them it is off.
        gate = None if console is None or videos is not None else console.frame_wanted
        self.handles = build_teleop_diagram(
            scenario,
            meshcat=meshcat,
            styluses=styluses,
            extras=extras,
            meshcat_period_s=MESHCAT_PERIOD_S,
            frame_wanted=gate,
        )
        self.judge = None
        if task is not None:  # the simulated operator's detector, on the person's run
            self.judge = TaskJudge(task, scenario, self.handles.plant, self.handles.scene_graph)
        meshcat.AddButton(STOP_BUTTON[0], STOP_BUTTON[1])
        self._stop_name = STOP_BUTTON[0]
        self.display = LiveDisplay(meshcat, self.handles, self.devices)
        self.stopped_by: str | None = None
        self.rates: list[float] = []  # per simulated second
        self.seconds: list[tuple[float, float, float]] = []  # per simulated second: (sim, wall, behind) [s]
        self.max_behind_s = 0.0
        self.paced = self.run_log = None
        self.thread_cpu_s = 0.0  # the loop thread's CPU time over the run [s]
        self._next_check = 0.0  # the task detector's next check [s]
        self._second = (0.0, 0.0)  # (wall, simulated) time of the last status line [s]

    def run(self, log_dir: Path) -> str | None:
        """Runs paced until the Stop button, the duration or a signal, streaming the log into ``log_dir``;
        sets ``stopped_by`` and returns what went non-finite if the physics diverged (one line), else None."""

        boxes = oriented_boxes(self.scenario)
        self.run_log = ChunkedRunLog(
            log_dir,
            self.handles.loggers,
            lambda side, signals: robot_side_signals(side, signals["state"][:, :7], self.scenario, boxes),
            background=True,
        )
        paced = PacedRun.start(
            self.handles.diagram,
            self.scenario.simulator,
            COMMAND,
            COMMAND,
            self.handles.set_initial_state,
            monitor=self.monitor,
        )
        self.paced = paced
        # The loop's own thread runs the whole diagram: its CPU time per simulated second says what the
        # session costs apart from what else shares the cores (a browser, the camera process).
        cpu0 = time.thread_time()
        # The epoch time of simulated t = 0: another process (a benchmark's browser) times its key presses so.
        self.epoch0 = time.time() - (time.monotonic() - paced.wall_start)
        end = self.scenario.duration_s
        self._next_check, self._second = 0.0, (paced.wall_s, paced.time)

        def advance() -> float:
            paced.advance(end)
            return paced.time

        ended = run_logged(
            paced.simulator.get_context(),
            advance,
            end,
            self.run_log,
            after_step=self._after_step,
            detail=lambda: self.judge.far_objects() if self.judge else "",
        )
        self.stopped_by = ended.interrupted or ended.diverged or ended.stopped_by or "duration"
        self.thread_cpu_s = time.thread_time() - cpu0
        return ended.diverged

    def _after_step(self, t: float) -> str | None:
        """After each paced slice: the Stop button, the task's detector, the page's display, the status line."""

        paced, context = self.paced, self.paced.simulator.get_context()
        if self.meshcat.GetButtonClicks(self._stop_name) > 0:
            return "Stop"
        if self.judge is not None and t >= self._next_check - 1e-9:
            self.judge.check(context)
            self._next_check = t + CHECK_S
            if self.judge.done:
                paced.say(f"{self.judge.spec.name}: done at {self.judge.success_t:.1f} s")
                return "task done"
        behind_s = paced.wall_s - t
        self.max_behind_s = max(self.max_behind_s, behind_s)
        self.display.update(context, self.rates[-1] if self.rates else 1.0, behind_s > BEHIND_LIMIT_S)
        if self.console is not None:  # the console's keys (head pan, stop) and status
            self.console.update(self.handles, context, self.rates[-1] if self.rates else 1.0, behind_s > BEHIND_LIMIT_S)
            if self.console.stop_requested:
                return "Stop"
        if paced.line_due():
            wall, (second_wall, second_sim) = paced.wall_s, self._second
            rate = (t - second_sim) / max(wall - second_wall, 1e-9)
            self._second = (wall, t)
            self.rates.append(rate)
            self.seconds.append((t, wall, max(behind_s, 0.0)))
            late = behind_s > BEHIND_LIMIT_S
            paced.say(
                f"real-time rate {rate:.3f}, {1e3 * max(behind_s, 0.0):.0f} ms behind, late device ticks "
                f"{self.monitor.late}{self.display.status_text()}" + ("  NOT KEEPING UP with real time" if late else "")
            )
        return None

    def finish(self, out_dir: Path, record) -> dict:
        """Writes log.npz, summary.json (with its ``live`` section), the plots and replay.yaml."""

        paced = self.paced
        ran = copy.deepcopy(self.scenario)
        ran.duration_s = paced.time
        if self.console is not None:  # the head as the keys turned it, for the replay
            ran.head_pan_commands = [list(row) for row in self.console.head_commands]
        wall = paced.wall_s
        logs = self.run_log.finish()
        try:
            summary = summarize(ran, logs, wall, collisions=scene_collisions(self.handles))
            plots = True
        except DrakeBaxterError:  # too short for the metrics: the log alone
            summary, plots = {"scenario": ran.name, "duration_s": ran.duration_s, "arms": {}}, False
        lateness = self.monitor.summary()
        realtime = ran.duration_s / wall if wall > 0 else 0.0
        slowest = min(self.rates) if self.rates else realtime
        summary["live"] = {
            "input": self.input_name,
            "mode": self.mode,
            "stopped_by": self.stopped_by,
            "wall_s": wall,
            "realtime_rate": realtime,
            "slowest_second_rate": slowest,
            "max_behind_s": self.max_behind_s,
            "thread_cpu_s": self.thread_cpu_s,
            "thread_cpu_s_per_simulated_s": self.thread_cpu_s / ran.duration_s if ran.duration_s > 0 else 0.0,
            "kept_up": bool(self.max_behind_s <= BEHIND_LIMIT_S),
            "device_ticks": lateness["ticks"],
            "late_ticks": lateness["late_ticks"],
            "lateness_s": lateness,
            "input_rejected": sum(device.rejected for device in self.devices),
            "input_lost": sum(device.stale_episodes for device in self.devices),
            "started_epoch_s": self.epoch0,
            "seconds": [list(entry) for entry in self.seconds],  # [simulated, wall since start, behind] [s]
            "recording": str(record) if record else None,
        }
        if self.judge is not None:
            collisions = summary.get("collisions") or {}
            summary["task"] = {
                "task": self.judge.spec.name,
                "success": self.judge.done,
                "completion_time_s": self.judge.success_t if self.judge.done else None,
                "collisions": collisions.get("collision_episodes", 0),
                "obstacles_moved_m": self.judge.obstacles_moved(self.scenario),
            }
        write_outputs(out_dir, ran, logs, summary, plots=plots, run_log=self.run_log)
        del logs  # memory-mapped from the parts folder removed next
        self.run_log.remove()
        if record:
            write_text(out_dir / "replay.yaml", replay_scenario_text(ran, Path(record), out_dir))
        return summary


def replay_scenario_text(scenario: Scenario, record: Path, folder: Path) -> str:
    """The scenario that replays ``record`` through ``simulate``: the live one, each arm's stylus the
    recording (its path relative to ``folder``, where the YAML goes), for the session's duration."""
    import os

    replay = copy.deepcopy(scenario)
    relative = os.path.relpath(Path(record).resolve(), Path(folder).resolve())
    for arm in replay.arms:
        arm.stylus = type(arm.stylus)(recording=relative)
    replay.name = f"{scenario.name}_replay"
    header = (
        f"# Replays the stylus recording {record} of a drake-baxter teleop session:\n"
        f"#   drake-baxter simulate --scenario {folder / 'replay.yaml'}\n"
    )
    return header + yaml_dump_typed(replay)
