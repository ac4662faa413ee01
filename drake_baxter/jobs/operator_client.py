"""``drake-baxter operator``: the operator's side of the thesis's two programs (5.2), as a TCP (or UDP) client.

The thesis's operator side was a C++ client with the Omni and the motion planner. Here it is the
OperatorStation (HapticSource with the scenario's scripted stylus, or with ``--input omni-ros`` the
Phantom Omnis of the ROS 1 driver, :mod:`drake_baxter.ros.omni`, whose force feedback it publishes
back; the planner) with the
operator's link end (:mod:`drake_baxter.stations.socket_ends`) in place of the simulated link,
paced at real time. It connects to ``drake-baxter robot-server`` at ``--connect HOST:PORT``
(retrying for up to ``--wait`` seconds; with ``--transport udp`` it announces itself instead, see
:func:`_announce`), reads the robot's feedback for a moment to learn its clock,
starts its own at the phase that puts each frame mid-way between the other side's ticks
(:func:`start_time`), runs the scenario's duration and disconnects.

Writes ``log.npz`` (per arm: the Omni's command signals, ``q_command``, ``target_pose``,
``diagnostics``, ``rendered_force``, what came back over the link: ``q_measured``, ``force_W``,
``distance``, ``contact``, ``feedback_age``, the link's counters; ``ee_pose`` computed from the
angles that came back, and ``commanded_path``; the gripper command, sent with the joints, is
``gripper``) and ``summary.json`` (see :func:`operator_summary`)
into ``--out`` (default ``out/<scenario name>_operator``), under the output-folder rule.

Exit codes: 0 the scenario ran to its end, 1 no robot answered or it went away during the run
(the log so far is kept), 2 a refused input, 128 + N on a signal (the log so far is kept).
"""

from __future__ import annotations

import argparse
import math
import select
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from drake_baxter.analysis.run_metrics import commanded_path, tracking_lag
from drake_baxter.console.keyboard import HEAD_KEYS, ConsoleKeyboard, ConsoleKeys, half_codes
from drake_baxter.console.link_views import NOT_ON_LINK, OperatorViews
from drake_baxter.console.live import safety_hello, scenario_with_cameras
from drake_baxter.console.server import ConsoleServer
from drake_baxter.devices.live_input import LiveStylus
from drake_baxter.devices.meshcat_input import KEY_MAPS
from drake_baxter.errors import ConfigurationError, DrakeBaxterError, Interrupted, interruption, signals_deferred
from drake_baxter.jobs.link_common import (
    DEFAULT_PORT,
    LINK_LOG_CHUNK_S,
    UDP_SILENCE_S,
    LinkFailure,
    PacedRun,
    PacingMonitor,
    add_key_argument,
    add_transport_argument,
    link_security,
    missed_ticks,
    parse_address,
    peer_gone,
    warn,
)
from drake_baxter.network.transport import Endpoint, TcpClient, TransportError, UdpEndpoint, is_loopback
from drake_baxter.numerics.kinematics import BaxterArm, pose_to_vector
from drake_baxter.outputs import RunFolder, contained_path, write_json
from drake_baxter.ros.node import MasterWatch, RosMasterError, add_master_argument, master_uri, shutdown, start_node
from drake_baxter.ros.omni import OmniRosConfig, connect_omni_ros, parse_prefixes
from drake_baxter.runs.log import PARTS_NAME, ChunkedRunLog, RunLogError
from drake_baxter.scenario import Scenario, as_flag_error, load_scenario, with_overrides
from drake_baxter.stations.arm_log import ArmLog, add_arm_logger, add_port_logger
from drake_baxter.stations.link_model import LINK_MODEL_NOTE, add_linked_model
from drake_baxter.stations.network import FEEDBACK_FIELDS
from drake_baxter.stations.operator import make_operator_station, styluses_of
from drake_baxter.stations.socket_ends import (
    OPERATOR_END_COUNTERS,
    connect_operator_link_end,
    make_operator_link_end,
    operator_clock_phase,
)
from drake_baxter.stations.timing import plan_timing, styluses_in_batches
from drake_baxter.validation import port_number, positive_finite

__all__ = ["Q0_MISMATCH_RAD", "add_arguments", "operator_summary", "run"]

COMMAND = "operator"
_DEFAULT_WAIT_S = 10.0
#: How long the robot's feedback is read to estimate its clock, from the first frame (every arm's
#: first frame must come within it) [s]; short enough that the first command arrives well inside the
#: robot's command timeout.
_CLOCK_SAMPLE_S = 0.06
#: Time to leave for starting the simulator after the estimate [s].
_START_MARGIN_S = 0.01
#: The robot's first angles differ from this scenario's q0 by more than this: warn [rad].
Q0_MISMATCH_RAD = 1e-3


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the ``drake-baxter operator`` options (after the scenario arguments) to ``parser``."""
    parser.add_argument(
        "--connect",
        default=f"127.0.0.1:{DEFAULT_PORT}",
        metavar="HOST:PORT",
        help=f"the robot-server's address (default 127.0.0.1:{DEFAULT_PORT})",
    )
    add_transport_argument(parser)
    add_key_argument(parser)
    parser.add_argument("--duration", type=float, help="override the scenario's duration [s]")
    parser.add_argument(
        "--wait",
        type=float,
        default=_DEFAULT_WAIT_S,
        help=f"seconds to keep trying to reach the robot-server (default {_DEFAULT_WAIT_S:g})",
    )
    parser.add_argument(
        "--input",
        choices=["script", "omni-ros", "console"],
        default="script",
        help="script: the scenario's scripted stylus (default); omni-ros: the Phantom Omni ROS "
        "driver's topics (see docs/ros.md), force feedback published back; console: the console "
        "page's keys (needs --console), as teleop --console's",
    )
    parser.add_argument(
        "--console",
        action="store_true",
        help="serve the operator's console (docs/console.md) fed from the link: the robot's camera views "
        "(robot-server --cameras), forces, clutch, gripper; its arrow keys pan the robot's head",
    )
    parser.add_argument(
        "--console-port",
        type=int,
        default=0,
        help="the console's port (default 0: any free one; it listens on 127.0.0.1 only)",
    )
    parser.add_argument(
        "--no-console-model",
        action="store_true",
        help="with --console: no 3D model (by default the page shows Baxter at the joint angles that come "
        "back over the link, in a Meshcat of this process on 127.0.0.1)",
    )
    add_master_argument(parser, "with --input omni-ros: ")
    parser.add_argument(
        "--omni-topics",
        metavar="SIDE=PREFIX,...",
        default="",
        help="with --input omni-ros: each arm's device topic prefix (default "
        "right=/right_device/phantom,left=/left_device/phantom, the driver's dual launch)",
    )
    parser.add_argument(
        "--omni-position-scale",
        type=float,
        default=1.0,
        metavar="M_PER_UNIT",
        help="with --input omni-ros: metres per unit of the published pose position (default 1: "
        "the driver's default ~units mm, which it publishes in metres)",
    )
    parser.add_argument(
        "--out", help="output folder (default: out/<scenario name>_operator); new or empty, or see --force"
    )
    parser.add_argument("--force", action="store_true", help="replace the run the output folder holds")


def _operator_station(scenario: Scenario, styluses=None):
    """(the OperatorStation, its timing plan), built before any socket exists; ``styluses`` (side ->
    Stylus) replaces the scenario's scripted ones."""
    styluses = styluses_of(scenario) if styluses is None else styluses
    timing = plan_timing(scenario, precomputed_stylus=styluses_in_batches(styluses))
    return make_operator_station(scenario, timing, styluses), timing


def _operator_diagram(scenario: Scenario, operator, timing, endpoint, omni_feedback=None, console=None):
    """(diagram, the link end, side -> (logger, link logger), the PacingMonitor, the OperatorViews or None)
    of the operator process; ``omni_feedback`` (an OmniFeedbackPublisher) gets each arm's rendered force;
    ``console`` (its ConsoleServer, ConsoleKeys, camera rate [Hz] and Meshcat or None) is fed from the
    link, and its Meshcat shows the robot as the link reports it (stations/link_model.py)."""
    builder = DiagramBuilder()
    builder.AddSystem(operator)
    end = builder.AddSystem(make_operator_link_end(scenario, timing, endpoint))
    sides = [arm.side for arm in scenario.arms]
    connect_operator_link_end(builder, operator, end, sides)
    if omni_feedback is not None:
        builder.AddNamedSystem("omni_feedback", omni_feedback)
        for side in sides:
            builder.Connect(
                operator.GetOutputPort(f"{side}.rendered_force"), omni_feedback.GetInputPort(f"{side}.rendered_force")
            )
    views = None
    if console is not None:
        server, keys, rate_hz, meshcat = console
        views = builder.AddNamedSystem(
            "console_views", OperatorViews(endpoint, server, keys, sides, rate_hz, scenario.robot.command_rate_hz)
        )
        if meshcat is not None:
            add_linked_model(builder, meshcat, scenario, operator, end, views.GetOutputPort("head.pan"))
        for side in sides:
            builder.Connect(end.GetOutputPort(f"{side}.force_W"), views.GetInputPort(f"{side}.force_W"))
            for name in ("clutch", "gripper"):
                builder.Connect(operator.GetOutputPort(f"{side}.{name}"), views.GetInputPort(f"{side}.{name}"))
    loggers = {}
    for side in sides:
        # The link end stands where the robot was: the robot's own signals (state, desired state)
        # are not on it, and add_arm_logger logs only the ports a station has.
        arm_logger = add_arm_logger(
            builder,
            side,
            scenario.log_rate_hz,
            {"operator": operator, "robot": end},
            operator.GetSubsystemByName(f"{side}.haptic"),
        )
        ports = {name: end.GetOutputPort(f"{side}.{name}") for name in (*FEEDBACK_FIELDS, *OPERATOR_END_COUNTERS)}
        loggers[side] = (arm_logger, add_port_logger(builder, f"{side}.link_log", ports, scenario.log_rate_hz))
    monitor = builder.AddNamedSystem("pacing", PacingMonitor(scenario.robot.command_rate_hz))
    diagram = builder.Build()
    diagram.set_name(f"operator[{scenario.name}]")
    return diagram, end, loggers, monitor, views


def _console(args, scenario: Scenario):
    """(the ConsoleServer, its ConsoleKeys, the cameras' rate [Hz], side -> LiveStylus of the page's keys
    or None, the 3D model's Meshcat or None) of ``--console``, serving; (None, ...) without it."""
    if args.input == "console" and not args.console:
        raise ConfigurationError("--input console reads the console's keys: add --console")
    if args.no_console_model and not args.console:
        raise ConfigurationError("--no-console-model is an option of --console: add --console or drop it")
    if not args.console:
        return None, None, None, None, None
    port_number(args.console_port, "--console-port")
    cameras = scenario_with_cameras(scenario).cameras  # what the robot's --cameras turns on, if it lists none
    sides = [arm.side for arm in scenario.arms]
    halves = []
    if args.input == "console":
        halves = ["WASD"] if len(sides) == 1 else ["IJKL" if side == "right" else "WASD" for side in sides]
    keys = ConsoleKeys(halves)
    codes = set(HEAD_KEYS).union(*(half_codes(half) for half in halves))
    hello = {
        "cameras": [{"name": c.name, "width": c.width, "height": c.height} for c in cameras],
        "sides": sides,
        "halves": halves,
        "meshcat_url": "",
        "model_note": "",
        "key_codes": sorted(codes),
        "key_map": {half: KEY_MAPS[half] for half in halves},
        "head_keys": list(HEAD_KEYS),
        "stop_key": None,
        "switch_key": None,
        "safety": safety_hello(scenario.safety),  # the robot's: the handshake checks both run one scenario
        "not_on_link": list(NOT_ON_LINK),
    }
    meshcat = None
    if not args.no_console_model:
        meshcat = _start_meshcat()
        hello["meshcat_url"], hello["model_note"] = meshcat.web_url(), LINK_MODEL_NOTE
    server = ConsoleServer(keys, hello, port=args.console_port)
    keys.on_ack = server.ack
    styluses = None
    if halves:
        timeout = scenario.planner.command_timeout_s
        styluses = {
            side: LiveStylus(ConsoleKeyboard(keys, half), timeout_s=timeout) for side, half in zip(sides, halves)
        }
    return server, keys, max(c.rate_hz for c in cameras), styluses, meshcat


def _start_meshcat():
    """The 3D model's Meshcat, on 127.0.0.1 only, at the first free port from 7000 (Drake's rule)."""
    from pydrake.geometry import Meshcat, MeshcatParams

    try:
        return Meshcat(MeshcatParams(host="127.0.0.1"))
    except RuntimeError as error:
        raise ConfigurationError(
            f"--console: the 3D model's Meshcat cannot listen ({error}); try --no-console-model"
        ) from None


def _precompute_stylus(scenario: Scenario, operator) -> None:
    """Computes a scripted stylus's command stream before the clock starts: HapticSource computes it
    in blocks of 10 s on first use (about 45 ms per arm and block), a pause a real-time run must not
    take. It keeps the two blocks used last, so the times are asked for latest first: the first 20 s of
    the run then never wait."""
    times = np.append(np.arange(scenario.duration_s, 0.0, -1.0), 0.5 / scenario.omni.rate_hz)
    for arm in scenario.arms:
        haptic = operator.GetSubsystemByName(f"{arm.side}.haptic")
        if haptic.precomputed:
            haptic.command_rows(times)


def _initial_state(scenario: Scenario, operator):
    def set_state(root_context):
        for arm in scenario.arms:
            if operator.HasSubsystemNamed(f"{arm.side}.drake_diff_ik"):  # Drake's planner keeps its own q
                integrator = operator.GetSubsystemByName(f"{arm.side}.drake_diff_ik")
                integrator.SetPositions(integrator.GetMyMutableContextFromRoot(root_context), np.asarray(arm.q0))

    return set_state


def _reach_robot(client: Endpoint, host: str, port: int, scenario: Scenario, wait_s: float) -> float:
    """Connects and shakes hands (over UDP the handshake is how the robot learns where to answer),
    reads the robot's feedback for a moment and returns the
    monotonic wall time [s] of the robot's t = 0, estimated as the smallest (arrival - stamp) of its
    frames (the stamp is the robot's simulated time; the smallest is the frame least delayed).
    LinkFailure if no robot answers, or it does not drive every arm of this scenario; a warning when
    the robot's arms are not at this scenario's q0."""
    address = f"{host}:{port}"
    started = time.monotonic()
    udp = isinstance(client, UdpEndpoint)
    try:
        client.wait_connected(wait_s)
    except TransportError as error:
        if client.refused is not None:
            raise LinkFailure(client.refused) from None
        cause = str(error).split("; retrying")[0]
        flags = "--transport udp " if udp else ""
        raise LinkFailure(
            f"cannot reach the robot: {cause} (is `drake-baxter robot-server {flags}--listen {address}` running?)"
        ) from None
    sides = [arm.side for arm in scenario.arms]
    first: dict[str, np.ndarray] = {}
    first_at, origin = None, np.inf
    while first_at is None or time.monotonic() - first_at < _CLOCK_SAMPLE_S:
        if client.fileno() >= 0:
            select.select([client.fileno()], [], [], 0.002)  # wake when a frame arrives
        for message in client.poll(kind="feedback"):
            origin = min(origin, time.monotonic() - message.stamp)
            for side, arm in message.arms.items():
                first.setdefault(side, np.asarray(arm.q))
        now = time.monotonic()
        if first and first_at is None:
            first_at = now
        if client.stats.disconnections:
            raise LinkFailure(
                f"the robot at {address} closed the connection before sending feedback (it serves "
                "one operator at a time: is another one connected?)"
            )
        if first_at is None and now - started > wait_s:
            raise LinkFailure(
                f"the robot at {address} accepted the session but sent no feedback within --wait {wait_s:g} s"
            )
    missing = sorted(set(sides) - set(first))
    if missing:
        raise LinkFailure(
            f"the robot at {address} sends no feedback for the {', '.join(missing)} arm: give "
            f"both sides the same scenario (the robot drives {', '.join(sorted(first))})"
        )
    for arm in scenario.arms:
        difference = float(np.max(np.abs(first[arm.side] - np.asarray(arm.q0))))
        if difference > Q0_MISMATCH_RAD:
            warn(
                COMMAND,
                f"the robot's {arm.side} arm started {difference:.3f} rad from this scenario's q0: do both "
                "sides run the same scenario?",
            )
    return origin


def start_time(robot_origin: float, timing, not_before: float) -> float:
    """When the operator's clock starts [s, monotonic]: the first time after ``not_before`` at the
    robot-clock phase :func:`~drake_baxter.stations.socket_ends.operator_clock_phase` asks for."""
    phase, period = operator_clock_phase(timing)
    first = robot_origin + phase
    return first + period * max(0, math.ceil((not_before - first) / period))


class _ArmAndLinkLogger:
    """One arm's two loggers (the arm's signals, the link end's) read as one, at one log rate, for
    :class:`~drake_baxter.runs.log.ChunkedRunLog`."""

    def __init__(self, arm_logger, link_logger):
        self._arm, self._link = arm_logger, link_logger

    def signals(self, root_context, after: float = -np.inf):
        t, signals = self._arm.signals(root_context, after)
        t_link, link = self._link.signals(root_context, after)
        common = min(len(t), len(t_link))  # a signal between the two sinks' publishes
        signals = {name: data[:common] for name, data in signals.items()}
        signals.update({name: data[:common] for name, data in link.items()})
        return t[:common], signals

    def clear(self, root_context) -> None:
        self._arm.clear(root_context)
        self._link.clear(root_context)


def _stream_log(folder: Path, loggers) -> ChunkedRunLog:
    """The run's log, streamed into ``folder/log.parts`` while it runs (a SIGKILL keeps every whole
    part, runs.log.read_parts reads them). The parts hold what was logged; the signals computed
    from it (``ee_pose``, ``commanded_path``) are computed once at the end (during the run, at the
    log rate, they would cost the real-time loop)."""
    merged = {side: _ArmAndLinkLogger(*pair) for side, pair in loggers.items()}
    return ChunkedRunLog(folder / PARTS_NAME, merged, background=True)


def _computed_signals(scenario: Scenario, logs: dict[str, ArmLog]) -> dict[str, np.ndarray]:
    """Adds each arm's ``ee_pose`` (the pose of the angles that came back: all the operator knows of
    where the arm is) to ``logs``; returns it and ``commanded_path`` as log.npz's extra arrays."""
    extra = {}
    for side, log in logs.items():
        arm = BaxterArm(side, tool=scenario.planner.tool)
        log.signals["ee_pose"] = np.array([pose_to_vector(arm.fk(q)) for q in log.signals["q_measured"]]).reshape(-1, 7)
        extra[f"{side}/ee_pose"] = log.signals["ee_pose"]
        extra[f"{side}/commanded_path"] = commanded_path(log, scenario.omni.control_frame)
    return extra


def operator_summary(scenario: Scenario, logs: dict[str, ArmLog]) -> dict:
    """The per-arm part of the operator's ``summary.json``.

    Tracking is measured as the operator sees it: the end-effector pose of the joint angles that
    came back over the link against the pose integrated from the twist command while the clutch is
    held (``commanded_path``, as ``simulate``'s summary), so it includes the feedback path's delay.
    Per arm: ``max_tracking_error_m``, ``rms_tracking_error_m``, ``final_position_error_m``, ``lag_s``,
    ``max_force_N`` (rendered), ``rejected_commands`` (Omni and planner), ``commands_lost`` (injected
    loss, or no peer), ``commands_rejected``, ``feedback_delivered``, ``feedback_rejected``,
    ``missed_feedback_ticks`` (deliveries between the first and the last that brought nothing new),
    ``max_feedback_gap_s`` (the largest time since the newest feedback arrived, after the first).
    """
    feedback_period = plan_timing(scenario).feedback_link.receive[0]
    arms = {}
    for side, log in logs.items():
        s = log.signals
        p_cmd = commanded_path(log, scenario.omni.control_frame)
        error = np.linalg.norm(log.p_ee - p_cmd, axis=1)
        clutch = s["clutch"][:, 0] > 0.5
        held = error[clutch] if clutch.any() else np.zeros(1)
        delivered = s["feedback_delivered"][:, 0] > 0
        arms[side] = {
            "max_tracking_error_m": float(held.max()),
            "rms_tracking_error_m": float(np.sqrt(np.mean(held**2))),
            "final_position_error_m": float(error[-1]),
            "lag_s": tracking_lag(log.t, p_cmd, log.p_ee),
            "max_force_N": float(np.linalg.norm(s["rendered_force"], axis=1).max()),
            "rejected_commands": int(s["haptic_rejected"][-1, 0] + s["planner_rejected"][-1, 0]),
            "commands_lost": int(s["command_lost"][-1, 0]),
            "commands_rejected": int(s["command_rejected"][-1, 0]),
            "feedback_delivered": int(s["feedback_delivered"][-1, 0]),
            "feedback_rejected": int(s["feedback_rejected"][-1, 0]),
            "missed_feedback_ticks": missed_ticks(log.t, s["feedback_delivered"][:, 0], feedback_period),
            "max_feedback_gap_s": float(s["feedback_age"][delivered, 0].max()) if delivered.any() else None,
        }
    return arms


def _status(run: PacedRun, end, context, sides) -> str:
    sub = end.GetMyContextFromRoot(context)
    parts = []
    for side in sides:
        delivered = end.GetOutputPort(f"{side}.feedback_delivered").Eval(sub)[0]
        age = end.GetOutputPort(f"{side}.feedback_age").Eval(sub)[0]
        lost = end.GetOutputPort(f"{side}.command_lost").Eval(sub)[0]
        parts.append(f"{side}: {delivered:5.0f} feedback, newest {1e3 * age:4.0f} ms ago, {lost:.0f} commands lost")
    return "  ".join(parts) + f"  ({1e3 * max(0.0, run.wall_s - run.time):.0f} ms behind real time)"


def run(args: argparse.Namespace) -> int:
    """Runs the operator's side of one session; see the module docstring for outputs and exit codes."""
    try:
        return _operate(args)
    except (LinkFailure, RosMasterError) as failure:
        print(f"drake-baxter {COMMAND}: error: {failure}", file=sys.stderr, flush=True)
        return 1
    finally:
        shutdown("operator done")


def _omni_ros_input(args, scenario: Scenario):
    """(side -> OmniRosStylus, the feedback publisher factory, the MasterWatch) of --input omni-ros, or
    (None, None, None) for the script."""
    if args.input != "omni-ros":
        if args.ros_master is not None or args.omni_topics or args.omni_position_scale != 1.0:
            raise ConfigurationError("--ros-master, --omni-topics and --omni-position-scale need --input omni-ros")
        return None, None, None
    sides = [arm.side for arm in scenario.arms]
    config = OmniRosConfig(
        prefixes=parse_prefixes(args.omni_topics, sides),
        position_scale=positive_finite(args.omni_position_scale, "--omni-position-scale"),
    )
    uri = master_uri(args.ros_master)
    rospy = start_node("drake_baxter_operator", uri)
    styluses, make_feedback = connect_omni_ros(config, sides, rospy, stale_s=scenario.planner.command_timeout_s)
    print(
        f"{COMMAND}: reading the Omni driver on {uri}: "
        + ", ".join(f"{side} {config.prefixes[side]}/pose" for side in sides),
        flush=True,
    )
    return styluses, make_feedback, MasterWatch(uri)


def _operate(args: argparse.Namespace) -> int:
    host, port = parse_address(args.connect, "--connect")
    wait_s = positive_finite(args.wait, "--wait")
    scenario = load_scenario(args.scenario, overlay=args.scenario_text)
    if args.duration is not None:
        try:
            scenario = with_overrides(scenario, duration_s=args.duration)
        except ConfigurationError as error:
            raise as_flag_error(error, {"duration_s": f"--duration {args.duration!r}"}) from None
    out = (
        Path(args.out)
        if args.out is not None
        else contained_path("out", f"{scenario.name}_operator", "scenario field name")
    )
    sides = [arm.side for arm in scenario.arms]
    address = f"{host}:{port}"
    security = link_security(args, scenario)  # a bad key file is refused before anything is written
    server, keys, console_rate, console_styluses, meshcat = _console(args, scenario)
    styluses, make_feedback, watch = _omni_ros_input(args, scenario)  # no master: refused before writing
    styluses = console_styluses or styluses
    meta = {"scenario": scenario.name, "connect": address, "transport": args.transport}
    with RunFolder(out, COMMAND, force=args.force, meta=meta) as folder:
        # Everything slow comes before connecting: the robot's clock starts when we connect.
        operator, timing = _operator_station(scenario, styluses)
        omni_feedback = make_feedback(timing.force_rate_hz) if make_feedback is not None else None
        _precompute_stylus(scenario, operator)
        print(f"{COMMAND}: connecting to {address} ({args.transport}, arms {', '.join(sides)})", flush=True)
        # Over UDP: any local address and port, so a robot on another machine can answer (on loopback,
        # loopback only); either way only the session's robot is heard.
        client = (
            TcpClient(host, port, security=security)
            if args.transport == "tcp"
            else UdpEndpoint("127.0.0.1" if is_loopback(host) else "0.0.0.0", 0, remote=(host, port), security=security)
        )
        client.on_notice = lambda notice: print(f"{COMMAND}: {notice}", flush=True)
        lost_at, cause, ros_lost = None, "", None
        views = None
        try:
            console = None if server is None else (server, keys, console_rate, meshcat)
            diagram, end, loggers, monitor, views = _operator_diagram(
                scenario, operator, timing, client, omni_feedback, console
            )
            if server is not None:
                print(f"drake-baxter {COMMAND}: the operator's console is at {server.start()}", flush=True)
            robot_origin = _reach_robot(client, host, port, scenario, wait_s)
            start = start_time(robot_origin, timing, time.monotonic() + _START_MARGIN_S)
            print(
                f"{COMMAND}: connected to the robot at {address}; running {scenario.duration_s:g} s in real time",
                flush=True,
            )
            run_log = _stream_log(folder.path, loggers)  # once connected: a refused run leaves no folder
            paced = PacedRun.start(
                diagram,
                scenario.simulator,
                "operator",
                COMMAND,
                _initial_state(scenario, operator),
                at=start,
                monitor=monitor,
            )
            clock_offset = start - robot_origin
            context = paced.simulator.get_context()
            next_drain = LINK_LOG_CHUNK_S

            def finish(complete):
                """Writes the summary of what ran; incomplete after a lost link or master, or a signal."""
                return _finish(
                    folder.path,
                    scenario,
                    run_log,
                    context,
                    paced,
                    client,
                    address,
                    lost_at,
                    clock_offset,
                    args.transport,
                    complete=complete,
                )

            try:
                while paced.time < scenario.duration_s - 1e-9:
                    paced.advance(scenario.duration_s)
                    if paced.time >= next_drain - 1e-9:
                        run_log.drain(context)
                        next_drain += LINK_LOG_CHUNK_S
                    # A robot that ends its run as ours ends (its --duration) leaves a complete run.
                    if peer_gone(client) and paced.time < scenario.duration_s - 1e-9:
                        lost_at = paced.time
                        # last_error may already name the first attempt to reconnect, not the loss itself.
                        cause = (
                            f"no feedback for {UDP_SILENCE_S:g} s"
                            if args.transport == "udp"
                            else (client.last_error or "closed").split("; retrying")[0]
                        )
                        print(
                            f"{COMMAND}: lost the connection to the robot by t = {lost_at:.2f} s; stopping", flush=True
                        )
                        break
                    if watch is not None and watch.lost:
                        ros_lost = f"{watch.error} at t = {paced.time:.2f} s"
                        break
                    if paced.line_due():
                        paced.say(_status(paced, end, context, sides))
            except BaseException as error:
                stop = interruption(error)
                if stop is None:
                    raise
                client.close()  # the robot sees the operator go at once
                summary = finish(complete=False)
                raise Interrupted(
                    getattr(stop, "signal_name", "SIGINT"),
                    f"kept the {summary['duration_s']:.2f} s run in {folder.path} (log.npz, summary.json)",
                ) from None
        finally:
            if views is not None:
                views.take_remaining()
            client.close()  # before writing: the robot need not wait for our files
            if server is not None:
                server.stop()
            if omni_feedback is not None:
                omni_feedback.release()  # the driver keeps rendering the last force it got
                watch.close()
        summary = finish(complete=lost_at is None and ros_lost is None)
        if views is not None:
            summary["console"] = {
                **views.summary(),
                "page_messages_refused": server.rejected,
                "page_updates_failed": server.updates_failed,
            }
            write_json(folder.path / "summary.json", summary)
        if styluses is not None and console_styluses is None:
            summary["omni_ros"] = {
                side: {"rejects": stylus.rejects, "stale_episodes": stylus.stale_episodes}
                for side, stylus in styluses.items()
            }
            write_json(folder.path / "summary.json", summary)
        for side, arm in summary["arms"].items():
            print(
                f"  {side}: tracking error (from the feedback) max {1e3 * arm['max_tracking_error_m']:.2f} mm, "
                f"rms {1e3 * arm['rms_tracking_error_m']:.2f} mm, lag {1e3 * arm['lag_s']:.0f} ms; "
                f"{arm['feedback_delivered']} feedback, {arm['commands_lost']} commands lost, "
                f"{arm['commands_rejected'] + arm['feedback_rejected']} rejected"
            )
        print(f"wrote {folder.path}/summary.json and {folder.path}/log.npz")
        if ros_lost is not None:
            raise RosMasterError(f"{ros_lost}; stopped (the robot holds on its own command timeout)")
        if lost_at is not None:
            # Inside the folder's block: its run.json then says the session failed.
            raise LinkFailure(
                f"lost the connection to the robot at {address} by t = {lost_at:.2f} s ({cause}); "
                "stopped, the robot holds on its own command timeout"
            )
    return 0


def _finish(
    out_dir: Path,
    scenario: Scenario,
    run_log: ChunkedRunLog,
    context,
    paced: PacedRun,
    client: Endpoint,
    address: str,
    lost_at,
    clock_offset: float,
    transport: str,
    *,
    complete: bool,
) -> dict:
    # A second Ctrl-C waits for the files (raised after them when the run was otherwise complete).
    with signals_deferred(raise_after=complete):
        try:
            logs = run_log.finish(context)
        except RunLogError:  # nothing was logged
            logs = {}
        summary = {
            "scenario": scenario.name,
            "role": "operator",
            "connect": address,
            "transport": transport,
            "complete": complete,
            "duration_s": paced.time,
            "wall_s": paced.wall_s,
            "realtime_factor": paced.time / paced.wall_s if paced.wall_s > 0 else None,
            "max_behind_real_time_s": max(paced.max_behind_s, paced.monitor.summary()["max_s"]),
            # How late on the wall clock each operator tick ran: the frames' timing the robot saw.
            "pacing_lateness": paced.monitor.summary(),
            "robot_left_at_s": lost_at,
            # The robot's simulated time at the operator's t = 0 (its clock started first), to align the two
            # logs; estimated to within the link's smallest one-way delay.
            "robot_clock_offset_s": clock_offset,
            "tracking_from": "feedback: the robot's joint angles as they came back over the link, through FK",
            "frames_sent": client.stats.frames_sent,
            "frames_received": client.stats.frames_received,
            "frames_rejected": client.stats.rejected,
            "frame_rejects": dict(client.stats.rejects),
            "refusals": dict(client.stats.refusals),
            "authenticated": client.security.keyed,
            "arms": {},
        }
        if logs and len(next(iter(logs.values())).t) >= 2:
            extra = _computed_signals(scenario, logs)
            try:
                summary["arms"] = operator_summary(scenario, logs)
            except DrakeBaxterError:  # too short to summarise: keep the log alone
                pass
            run_log.write_npz(out_dir / "log.npz", extra)
            write_json(out_dir / "summary.json", summary)
        else:
            write_json(out_dir / "summary.json", summary)
        del logs
        run_log.remove()
    return summary
