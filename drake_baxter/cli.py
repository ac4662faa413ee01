"""The ``drake-baxter`` command line: one subcommand per job, each a thin layer over a module.

A user's mistake never ends in a traceback: a bad flag is argparse's usage message (exit 2),
a flag given twice or with an empty value too; every error of ours is one line (exit 2), and so
is an OSError the checks could not foresee, such as a full disk (exit 1). SIGINT (Ctrl-C) and
SIGTERM stop the command with one line saying what was kept (exit 128 + the signal's number).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys

from drake_baxter.errors import (
    ConfigurationError,
    DrakeBaxterError,
    Interrupted,
    PlantCheckError,
    defer_signal,
    forget_signals,
    interruption,
    note_signal,
    signals_are_deferred,
)


def _info(args: argparse.Namespace) -> int:
    from importlib.metadata import version

    import numpy as np
    from pydrake.multibody.plant import MultibodyPlant

    from drake_baxter.robot import baxter_spec as spec
    from drake_baxter.robot.model import add_baxter, models_dir

    plant = MultibodyPlant(0.0)
    instances = add_baxter(plant, grippers=True)
    plant.Finalize()
    print(f"drake-baxter model: {models_dir()}")
    print(f"Drake {version('drake')}")
    print(
        "model instances: "
        + ", ".join(plant.GetModelInstanceName(i) for i in (instances.torso, *instances.arms.values()))
    )
    print(
        f"{'joint':<12} {'lower [rad]':>12} {'upper [rad]':>12} {'lower [deg]':>12} {'upper [deg]':>12}"
        f" {'speed [rad/s]':>14} {'effort [N m]':>13}"
    )
    for side in spec.SIDES:
        for name in spec.arm_joint_names(side):
            joint = plant.GetJointByName(name)
            lo, hi = joint.position_lower_limits()[0], joint.position_upper_limits()[0]
            effort = plant.GetJointActuatorByName(f"{name}_motor").effort_limit()
            print(
                f"{name:<12} {lo:>12.5f} {hi:>12.5f} {np.degrees(lo):>12.3f} {np.degrees(hi):>12.3f}"
                f" {joint.velocity_upper_limits()[0]:>14.2f} {effort:>13.1f}"
            )
    head = plant.GetJointByName("head_pan")
    print(f"{'head_pan':<12} {head.position_lower_limits()[0]:>12.5f} {head.position_upper_limits()[0]:>12.5f}")
    print(f"gripper fingers (prismatic, 0 closed; stroke [m], commanded speed {spec.FINGER_SPEED:.4f} m/s, force [N]):")
    for side in spec.SIDES:
        for name in spec.finger_joint_names(side):
            joint = plant.GetJointByName(name)
            effort = plant.GetJointActuatorByName(name.removesuffix("_joint") + "_motor").effort_limit()
            print(
                f"{name:<26} {joint.position_lower_limits()[0]:>9.5f} {joint.position_upper_limits()[0]:>9.5f}"
                f" {effort:>7.1f}"
            )
    return 0


def _load(args):
    from drake_baxter.scenario import load_scenario, with_overrides

    scenario = load_scenario(args.scenario, overlay=getattr(args, "scenario_text", None))
    if getattr(args, "duration", None) is not None:
        try:
            scenario = with_overrides(scenario, duration_s=args.duration)
        except ConfigurationError as error:
            raise ConfigurationError(f"--duration {args.duration!r}: {error}") from None
    return scenario


def _simulate(args: argparse.Namespace) -> int:
    from pathlib import Path

    from drake_baxter.jobs.simulate import simulate_to_directory
    from drake_baxter.outputs import contained_path

    scenario = _load(args)
    out = Path(args.out) if args.out is not None else contained_path("out", scenario.name, "scenario field name")
    meshcat = None
    if args.meshcat:
        from pydrake.geometry import StartMeshcat

        try:
            meshcat = StartMeshcat()
        except RuntimeError as error:
            raise ConfigurationError(f"--meshcat: cannot start Meshcat: {error}") from None
        print(f"Meshcat is serving the scene at {meshcat.web_url()}", flush=True)
    summary = simulate_to_directory(
        scenario, out, meshcat=meshcat, realtime_rate=1.0 if args.meshcat else 0.0, force=args.force
    )
    print(
        f"{scenario.name}: {summary['duration_s']:.1f} s simulated in {summary['wall_s']:.1f} s "
        f"(real-time factor {summary['realtime_factor']:.2f})"
    )
    for side, arm in summary["arms"].items():
        print(
            f"  {side}: tracking error max {1000 * arm['max_tracking_error_m']:.2f} mm, "
            f"rms {1000 * arm['rms_tracking_error_m']:.2f} mm, lag {1000 * arm['lag_s']:.0f} ms, "
            f"limit violations {arm['limit_violations']}, max speed/limit {arm['max_joint_speed_ratio']:.2f}, "
            f"contacts {arm['contacts']}, rejected {arm['rejected_commands']}"
        )
    print(f"wrote {out}/summary.json, {out}/log.npz and the plots")
    if args.meshcat and not args.no_wait and sys.stdin.isatty():
        try:
            input("Simulation done; press Enter to close Meshcat. ")
        except (EOFError, KeyboardInterrupt):  # Ctrl-D or Ctrl-C close it too; the run is on disk
            print(file=sys.stderr)
    return 0


def _diagram(args: argparse.Namespace) -> int:
    import shutil
    from pathlib import Path

    from drake_baxter.jobs.diagram import write_diagrams

    if Path(args.out).suffix in (".svg", ".png") and shutil.which("dot") is None:
        print("Graphviz `dot` is not installed: writing the DOT sources instead", file=sys.stderr)
    paths = write_diagrams(_load(args), args.out, force=args.force)
    print("wrote " + ", ".join(str(path) for path in paths))
    return 0


class _Once:
    """Action mixin: a flag given twice is an error (argparse would let the last one win silently),
    and so is an empty value (an empty --out or --scheduler would quietly mean something else)."""

    def __call__(self, parser, namespace, values, option_string=None):
        given = namespace.__dict__.setdefault("_given_flags", set())
        if self.option_strings and self.dest in given:
            raise argparse.ArgumentError(self, "given twice; give it once")
        given.add(self.dest)
        if isinstance(values, str) and not values.strip():
            raise argparse.ArgumentError(self, "has an empty value")
        super().__call__(parser, namespace, values, option_string)


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose single-valued flags are :class:`_Once` (subcommands inherit the class)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        for name in (None, "store", "store_const", "store_true", "store_false"):
            base = self._registry_get("action", name)
            self.register("action", name, type(f"Once{base.__name__}", (_Once, base), {}))


def _add_scenario_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", help="scenario YAML (default: diagrams/teleop_dual.yaml)")
    parser.add_argument(
        "--scenario-text",
        metavar="YAML",
        help="YAML layered over the scenario (as Drake's hardware_sim), e.g. '{duration_s: 2}'",
    )


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="drake-baxter", description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    commands = parser.add_subparsers(dest="command", required=True)
    info = commands.add_parser("info", help="print the model, its joints with limits, and the Drake version")
    info.set_defaults(run=_info)

    simulate = commands.add_parser("simulate", help="run a teleoperation scenario; write log, summary, plots")
    _add_scenario_arguments(simulate)
    simulate.add_argument("--duration", type=float, help="override the scenario's duration [s]")
    simulate.add_argument("--meshcat", action="store_true", help="serve the scene in Meshcat, in real time")
    simulate.add_argument("--no-wait", action="store_true", help="with --meshcat: exit when done")
    simulate.add_argument("--out", help="output folder (default: out/<scenario name>); new or empty, or see --force")
    simulate.add_argument("--force", action="store_true", help="replace the run the output folder holds")
    simulate.set_defaults(run=_simulate)

    diagram = commands.add_parser(
        "diagram",
        help="write the teleoperation diagram (the stations, then each station's inside) as Graphviz (SVG/PNG/DOT)",
    )
    _add_scenario_arguments(diagram)
    diagram.add_argument(
        "--out",
        required=True,
        help="the top-level figure (.svg or .png with Graphviz, else "
        ".dot); each station's goes beside it as NAME_operator, NAME_network, NAME_robot",
    )
    diagram.add_argument("--force", action="store_true", help="replace the files if they exist")
    diagram.set_defaults(run=_diagram)

    from drake_baxter.jobs import teleop

    teleop_parser = commands.add_parser(
        "teleop",
        help="drive the arms yourself in Meshcat (keyboard, gamepad, SpaceMouse), in real time; record and replay",
    )
    _add_scenario_arguments(teleop_parser)
    teleop.add_arguments(teleop_parser)
    teleop_parser.set_defaults(run=teleop.run)

    from drake_baxter.jobs import task

    task_parser = commands.add_parser(
        "task", help="a chapter 6 task done by the simulated operator: task.json, task.png"
    )
    _add_scenario_arguments(task_parser)
    task.add_arguments(task_parser)
    task_parser.set_defaults(run=task.run)

    from drake_baxter.jobs import study

    study_run_parser = commands.add_parser(
        "study",
        help="a user study (thesis 6.2, 6.3): run a participant "
        "through its protocol; report table 6.1 and figures 6.10 to 6.15",
    )
    study.add_arguments(study_run_parser)
    study_run_parser.set_defaults(run=study.run)

    from drake_baxter.jobs import move

    move_parser = commands.add_parser("move", help="one arm from a start to a goal (the thesis's section 4.2 loop)")
    move.add_arguments(move_parser)
    move_parser.set_defaults(run=move.run)

    from drake_baxter.jobs import reproduce, reproduce_ch6

    reproduce_parser = commands.add_parser(
        "reproduce",
        help="reproduce a thesis result: thesis-ch4 (the "
        "simulation), thesis-ch6 (the tasks, by the simulated operator)",
    )
    reproduce_parser.add_argument("case", choices=["thesis-ch4", "thesis-ch6"], help="which result")
    reproduce.add_arguments(reproduce_parser)
    reproduce_ch6.add_arguments(reproduce_parser)
    reproduce_parser.set_defaults(run=reproduce.run)

    from drake_baxter.jobs import sweep

    sweep_parser = commands.add_parser("sweep", help="map vibration over haptic rate x robot rate x delay x fix")
    sweep.add_arguments(sweep_parser)
    sweep_parser.set_defaults(run=sweep.run)

    from drake_baxter.analysis import force_feedback_stability

    study_parser = commands.add_parser(
        "force-study",
        help="the force-feedback channel's stability study: boundaries, stiffness map, remedies, their figures",
    )
    force_feedback_stability.add_arguments(study_parser)
    study_parser.set_defaults(run=force_feedback_stability.run)

    from drake_baxter.jobs import bench

    bench_parser = commands.add_parser("bench", help="measure speed: planner step, diagram, sweep, memory")
    bench.add_arguments(bench_parser)
    bench_parser.set_defaults(run=bench.run)

    from drake_baxter.jobs import robot_server

    server_parser = commands.add_parser(
        "robot-server",
        help="the robot's side of the thesis's two programs: serve one operator over TCP or UDP, in real time",
    )
    _add_scenario_arguments(server_parser)
    robot_server.add_arguments(server_parser)
    server_parser.set_defaults(run=robot_server.run)

    from drake_baxter.jobs import fake_baxter

    fake_parser = commands.add_parser(
        "fake-baxter",
        help="our simulated Baxter serving the Baxter SDK's ROS 1 "
        "joint and gripper topics, in real time (for robot-server --backend ros)",
    )
    _add_scenario_arguments(fake_parser)
    fake_baxter.add_arguments(fake_parser)
    fake_parser.set_defaults(run=fake_baxter.run)

    from drake_baxter.jobs import fake_kinect

    kinect_parser = commands.add_parser(
        "fake-kinect",
        help="the simulated Kinect publishing its point cloud on /camera/depth_registered/points as the ROS drivers do",
    )
    _add_scenario_arguments(kinect_parser)
    fake_kinect.add_arguments(kinect_parser)
    kinect_parser.set_defaults(run=fake_kinect.run)

    from drake_baxter.jobs import operator_client

    operator_parser = commands.add_parser(
        "operator",
        help="the operator's side (Omni and planner) of the thesis's "
        "two programs: connect to a robot-server over TCP or UDP, in real time",
    )
    _add_scenario_arguments(operator_parser)
    operator_client.add_arguments(operator_parser)
    operator_parser.set_defaults(run=operator_client.run)
    return parser


def _stop(signum, frame):
    name = signal.Signals(signum).name
    if signals_are_deferred():  # writing what the run kept: that must finish whole first
        if defer_signal(name):
            print(
                f"drake-baxter: {name}: writing the run's files first (kill -9 stops at once)",
                file=sys.stderr,
                flush=True,
            )
        return
    note_signal(name)
    raise Interrupted(name)


def main(argv: list[str] | None = None) -> int:
    """Runs one command; returns its exit code (see the module docstring)."""
    handlers = {}
    forget_signals()
    for number in (signal.SIGINT, signal.SIGTERM):
        # A background job started with Ctrl-C ignored keeps ignoring it.
        if signal.getsignal(number) is not signal.SIG_IGN:
            handlers[number] = signal.signal(number, _stop)
    command = "?"
    try:
        args = build_parser().parse_args(argv)
        command = args.command
        return args.run(args)
    except BaseException as error:
        stop = interruption(error)  # a signal inside compiled code may arrive wrapped or as another error
        if stop is None:
            return _failed(command, _with_scenario_source(error, args if command != "?" else None))
        name = getattr(stop, "signal_name", "SIGINT")
        kept = getattr(stop, "kept", "")
        print(f"drake-baxter {command}: stopped by {name}" + (f"; {kept}" if kept else ""), file=sys.stderr)
        return 128 + int(getattr(signal, name))
    finally:
        for number, handler in handlers.items():
            signal.signal(number, handler)


def _with_scenario_source(error: BaseException, args) -> BaseException:
    """``error`` with the scenario's file in front, as load_scenario names it, if the plant refused a
    scenario value (PlantCheckError: the station knows the value, not the file)."""
    if not isinstance(error, PlantCheckError) or args is None:
        return error
    source = getattr(args, "scenario", None)
    text = getattr(args, "scenario_text", None)
    if source is None and text is None:
        return error
    where = " with ".join(part for part in (source, "--scenario-text" if text is not None else None) if part)
    return PlantCheckError(f"invalid scenario {where}: {error}")


def _failed(command: str, error: BaseException) -> int:
    """The exit code for ``error`` after its one line; re-raises what is a bug, not a user's mistake."""
    if isinstance(error, DrakeBaxterError):
        print(f"drake-baxter {command}: error: {error}", file=sys.stderr)
        return 2
    if isinstance(error, BrokenPipeError):  # `drake-baxter info | head`: the reader left; Python's docs' recipe
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 128 + signal.SIGPIPE
    if isinstance(error, OSError):  # what no check can foresee: a disk that fills up, a file removed meanwhile
        where = f": {error.filename}" if error.filename else ""
        print(f"drake-baxter {command}: error: {error.strerror or error}{where}", file=sys.stderr)
        return 1
    if isinstance(error, MemoryError):
        print(f"drake-baxter {command}: error: out of memory", file=sys.stderr)
        return 1
    raise error


if __name__ == "__main__":
    sys.exit(main())
