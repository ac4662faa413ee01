"""``drake-baxter robot-server``: Baxter's side of the thesis's two programs (5.2), behind a TCP (or UDP) socket.

The thesis's robot side was a Python server in ROS on Baxter's side of a TCP/IP socket. Here,
with ``--backend sim``, it is the RobotStation (the plant, SafetySaturation, FK, the collision
feedback) with the robot's link end (:mod:`drake_baxter.stations.socket_ends`) in place of the
simulated link, paced at real time. With ``--backend ros`` the plant is a Baxter over ROS 1 (or
``drake-baxter fake-baxter``) on the master ``--ros-master``: the operator's commands, through the
same SafetySaturation, are published on ``/robot/limb/{side}/joint_command`` at the command rate,
and the measured angles of ``/robot/joint_states`` (checked; refused ones counted) go back with the
collision feedback computed from them (:mod:`drake_baxter.ros.baxter_bridge`). Before the operator
is waited for, the robot must publish joint states with its arms at the scenario's q0. It listens on
``--listen HOST:PORT`` (``--transport tcp``, the default, or ``udp``: the same frames, one per
datagram), serves one operator (``drake-baxter operator``), starts its clock when the operator
connects (over UDP: when its first frame comes), and runs until the operator leaves (TCP: the
connection closes; UDP: no frame for ``UDP_SILENCE_S``; then a little longer, to log the hold), a
signal, ``--duration`` or the scenario's duration (plus a second, so an operator running the same
scenario ends first). The operator's gripper command goes to the robot's gripper (the sim's servo,
or over ROS Baxter's gripper topic) and holds with the arm.

When commands stop arriving (the operator was killed, the network went down) the guard holds
the arm once the newest command arrived more than ``robot.command_timeout_s`` ago (0.2 s); over ROS
the commands stop being published then, and Baxter holds on its own 0.2 s timeout.

Writes ``log.npz`` (per arm: ``state``, ``desired_state``, ``timed_out``, ``safety_rejected``, the
delivered ``q_command`` and its ``command_age``, the link's counters, and the recomputed
``ee_pose``, ``force_W``, ``distance``, ``contact``) and ``summary.json`` (see :func:`robot_summary`)
into ``--out`` (default ``out/<scenario name>_robot``), under the output-folder rule.

Exit codes: 0 a run the operator ended at its end (by its own clock, even with this side behind real
time; or ``--duration`` reached), 1 the operator left early or never came (the arm held), or (ros)
the master cannot be reached or went away, or the robot sent no usable joint states or is not at q0,
2 a refused input (a port in use, a bad address), 128 + N on a signal (the log so far is kept).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from pydrake.systems.framework import DiagramBuilder

from drake_baxter.console.link_views import RobotViews, warm_up_cameras
from drake_baxter.console.live import scenario_with_cameras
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
)
from drake_baxter.network.transport import Endpoint, TcpServer, UdpEndpoint, check_exposure
from drake_baxter.numerics.vibration import oscillation_metrics
from drake_baxter.outputs import RunFolder, contained_path, write_json
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.ros.baxter_bridge import BridgeFailure, make_ros_robot_station, wait_for_robot
from drake_baxter.ros.node import MasterWatch, RosMasterError, add_master_argument, master_uri, shutdown, start_node
from drake_baxter.runs.log import PARTS_NAME, ChunkedRunLog, RunLogError
from drake_baxter.scenario import Scenario, as_flag_error, load_scenario, oriented_boxes, with_overrides
from drake_baxter.stations.arm_log import LOGGED_SIGNALS, ArmLog, add_port_logger, robot_side_signals
from drake_baxter.stations.robot import make_robot_station
from drake_baxter.stations.socket_ends import (
    ROBOT_END_COUNTERS,
    connect_robot_link_end,
    make_robot_link_end,
    socket_robot_scenario,
)
from drake_baxter.stations.teleop import set_initial_state
from drake_baxter.stations.timing import plan_timing
from drake_baxter.validation import positive_finite

__all__ = ["END_GRACE_S", "HOLD_LOG_S", "add_arguments", "left_early", "robot_summary", "run"]

COMMAND = "robot-server"
#: Beyond the run's duration, so that an operator running the same scenario ends first [s].
END_GRACE_S = 1.0
#: Logged after the command timeout once the operator has left, to show the hold [s].
HOLD_LOG_S = 0.3
#: An operator that leaves this much before the run's end left early (its clock starts a few
#: milliseconds after the robot's, so one running the same duration leaves after it) [s].
_EARLY_MARGIN_S = 0.25
_DEFAULT_WAIT_S = 60.0
#: The RobotStation's logged signals (the operator's are on the other side of the link).
_ROBOT_SIGNALS = {name: port for name, (station, port) in LOGGED_SIGNALS.items() if station == "robot"}
#: The ROS station's counters, logged per arm with the ros backend.
_ROS_SIGNALS = ("state_delivered", "state_rejected", "state_age", "commands_published", "gripper_commands_published")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the ``drake-baxter robot-server`` options (after the scenario arguments) to ``parser``."""
    parser.add_argument(
        "--listen",
        default=f"127.0.0.1:{DEFAULT_PORT}",
        metavar="HOST:PORT",
        help=f"address to listen on (default 127.0.0.1:{DEFAULT_PORT}; 0.0.0.0:PORT for other "
        "machines, which needs --key-file; port 0: any free port, printed)",
    )
    add_transport_argument(parser)
    add_key_argument(parser)
    parser.add_argument(
        "--backend",
        choices=["sim", "ros"],
        default="sim",
        help="sim: our RobotStation paced at real time (default); ros: a Baxter over ROS 1 "
        "(or drake-baxter fake-baxter) on --ros-master",
    )
    add_master_argument(parser, "with --backend ros: ")
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        help="robot seconds to run (default: until the operator leaves or a signal, at most "
        "the scenario's duration plus 1 s)",
    )
    parser.add_argument(
        "--wait",
        type=float,
        default=_DEFAULT_WAIT_S,
        help=f"seconds to wait for the operator to connect, and (ros) for the robot's first "
        f"joint states (default {_DEFAULT_WAIT_S:g})",
    )
    parser.add_argument(
        "--cameras",
        action="store_true",
        help="the scenario's cameras, or the three at their defaults if it lists none, as views for an "
        "operator with --console (docs/console.md); a scenario that lists cameras has them without it",
    )
    parser.add_argument(
        "--out", help="output folder (default: out/<scenario name>_robot); new or empty, or see --force"
    )
    parser.add_argument("--force", action="store_true", help="replace the run the output folder holds")


def _robot_diagram(scenario: Scenario, endpoint, rospy=None):
    """(diagram, the robot station, the link end, side -> logger, the PacingMonitor, the initial-state
    setter, the ROS joint-state filter or None, the RobotViews or None) of the robot process: the
    RobotStation, or with ``rospy`` (the ros backend) the ROS station; with the scenario's cameras, the
    views for an operator's console (console/link_views.py)."""
    timing = plan_timing(scenario)
    builder = DiagramBuilder()
    sides = [arm.side for arm in scenario.arms]
    views = (
        RobotViews(
            {c.name: (c.width, c.height) for c in scenario.cameras},
            endpoint,
            max(c.rate_hz for c in scenario.cameras),
            scenario.robot.command_rate_hz,
            sides,
        )
        if scenario.cameras
        else None
    )
    if rospy is None:
        robot, plant, instances = make_robot_station(
            socket_robot_scenario(scenario), timing, frame_wanted=None if views is None else views.frame_wanted
        )
        joint_filter = None

        def set_state(context):
            set_initial_state({}, plant, instances, scenario, context)
            if views is not None:
                warm_up_cameras(robot, scenario.cameras, context)
    else:
        robot, joint_filter = make_ros_robot_station(scenario, timing, rospy, head=views is not None)
        set_state = None
    end = make_robot_link_end(scenario, timing, endpoint)
    builder.AddSystem(robot)
    builder.AddSystem(end)
    connect_robot_link_end(builder, end, robot, sides)
    if views is not None:
        builder.AddNamedSystem("views", views)
        for c in scenario.cameras:
            builder.Connect(robot.GetOutputPort(f"camera.{c.name}.rgb"), views.GetInputPort(f"camera.{c.name}.rgb"))
            if robot.HasOutputPort(f"camera.{c.name}.rendered"):  # rendered in a process of its own: its stamps
                builder.Connect(
                    robot.GetOutputPort(f"camera.{c.name}.rendered"), views.GetInputPort(f"camera.{c.name}.rendered")
                )
        if robot.HasInputPort("head.pan_command"):
            builder.Connect(views.GetOutputPort("head.pan_command"), robot.GetInputPort("head.pan_command"))
            builder.Connect(robot.GetOutputPort("head.pan_state"), views.GetInputPort("head.pan_state"))
        for side in sides:  # the wrist IR sensors (the ray, or over ROS the robot's range topics)
            if robot.HasOutputPort(f"{side}.ir_range"):
                builder.Connect(robot.GetOutputPort(f"{side}.ir_range"), views.GetInputPort(f"{side}.ir_range"))
            for name in ("avoidance_state", "collision_detection_state", "collision_objects"):  # not over ROS
                if robot.HasOutputPort(f"{side}.{name}"):
                    builder.Connect(robot.GetOutputPort(f"{side}.{name}"), views.GetInputPort(f"{side}.{name}"))
    loggers = {}
    for side in sides:
        # The ROS station has no avoidance_state: a real Baxter's own avoidance reports on its topics.
        ports = {
            name: robot.GetOutputPort(f"{side}.{port}")
            for name, port in _ROBOT_SIGNALS.items()
            if robot.HasOutputPort(f"{side}.{port}")
        }
        ports["q_command"] = end.GetOutputPort(f"{side}.q_command")
        ports["command_age"] = end.GetOutputPort(f"{side}.command_age")
        ports.update({name: end.GetOutputPort(f"{side}.{name}") for name in ROBOT_END_COUNTERS})
        if scenario.collision.obstacles_from == "kinect":  # the feedback from the estimate: not a function of q
            ports.update({name: robot.GetOutputPort(f"{side}.{name}") for name in ("force_W", "distance", "contact")})
        if rospy is not None:
            builder.Connect(
                end.GetOutputPort(f"{side}.command_delivered"), robot.GetInputPort(f"{side}.command_delivered")
            )
            ports.update({name: robot.GetOutputPort(f"{side}.{name}") for name in _ROS_SIGNALS})
        loggers[side] = add_port_logger(builder, f"{side}.log", ports, scenario.log_rate_hz)
    monitor = builder.AddNamedSystem("pacing", PacingMonitor(scenario.robot.command_rate_hz))
    diagram = builder.Build()
    diagram.set_name(f"robot_server[{scenario.name}]")
    return diagram, robot, end, loggers, monitor, set_state, joint_filter, views


def _robot_silent(robot, context, sides, scenario: Scenario) -> bool:
    """(ros) True while some arm's newest joint state is older than the command timeout."""
    sub = robot.GetMyContextFromRoot(context)
    return any(
        robot.GetOutputPort(f"{side}.state_age").Eval(sub)[0] > scenario.robot.command_timeout_s for side in sides
    )


def _has_operator(endpoint: Endpoint) -> bool:
    return endpoint.connected


def _operator_name(endpoint: Endpoint) -> str:
    if isinstance(endpoint, UdpEndpoint):
        host, port = endpoint.peer
        return f"{host}:{port}"
    return endpoint.peer_description


def _wait_for_operator(endpoint: Endpoint, wait_s: float, transport: str) -> None:
    """Accepts the operator (polling the endpoint without taking any command: its handshake runs in
    poll), or LinkFailure. Strangers are refused meanwhile (the endpoint prints a line per reason)."""
    deadline = time.monotonic() + wait_s
    while not _has_operator(endpoint):
        endpoint.poll(kind="feedback")  # a robot receives no feedback: this only accepts and shakes hands
        if time.monotonic() > deadline:
            host, port = endpoint.address
            refused = endpoint.stats.refusals
            tried = (
                (
                    f"; refused {sum(refused.values())} peer(s): "
                    + ", ".join(f"{n} {reason}" for reason, n in sorted(refused.items()))
                )
                if refused
                else ""
            )
            raise LinkFailure(
                f"no operator connected to {host}:{port} ({transport}) within --wait {wait_s:g} s{tried} "
                f"(start one with: drake-baxter operator --transport {transport} --connect "
                f"{host}:{port})"
            )
        time.sleep(0.005)


def _stream_log(folder: Path, loggers) -> ChunkedRunLog:
    """The run's log, streamed into ``folder/log.parts`` while it runs (a SIGKILL keeps every whole
    part: runs.log.read_parts reads them). The parts hold what was logged; the robot-side
    signals recomputed from it (tool pose, collision feedback: ~1 ms a sample) are computed once at
    the end, where they cannot cost the real-time loop."""
    return ChunkedRunLog(folder / PARTS_NAME, loggers, background=True)


def _computed_signals(scenario: Scenario, logs: dict[str, ArmLog]) -> dict[str, np.ndarray]:
    """Adds the robot-side signals (``ee_pose``, ``force_W``, ``distance``, ``contact``) to ``logs``;
    returns them as log.npz's extra arrays."""
    boxes, extra = oriented_boxes(scenario), {}
    for side, log in logs.items():
        computed = robot_side_signals(side, log.signals["state"][:, :7], scenario, boxes)
        log.signals.update(computed)
        extra.update({f"{side}/{name}": data for name, data in computed.items()})
    return extra


def _command_times(log: ArmLog) -> tuple[float | None, float | None]:
    """(first, last) log time at which a new command had arrived, or None."""
    delivered = log.signals["command_delivered"][:, 0]
    changed = np.flatnonzero(np.diff(delivered, prepend=0.0) > 0)
    if changed.size == 0:
        return None, None
    return float(log.t[changed[0]]), float(log.t[changed[-1]])


def robot_summary(scenario: Scenario, logs: dict[str, ArmLog], operator_left_at_s: float | None = None) -> dict:
    """The per-arm part of the robot's ``summary.json``: what the robot did with the commands it got.

    Per arm: ``commands_delivered``, ``commands_rejected`` (frames refused by the link: malformed, or out
    of order after injected jitter), ``missed_command_ticks`` (robot ticks between the first and the last
    command that took no new one: a frame later than half a robot period, or lost), ``first_command_s``,
    ``last_command_s`` (log times a new command had arrived by), ``max_command_gap_s`` (the largest
    ``command_age``, time since the newest command arrived, while commands flowed: the link's jitter as
    the robot saw it), ``held_from_s`` (the first time after the last command the guard timed out),
    ``hold_after_last_command_s``, ``timed_out_s`` (from the first command on: before it the arm waits
    at q0), ``final_max_speed_rad_s``, ``feedback_lost`` (while the operator was connected: after it
    left, every frame is lost for want of a peer),
    ``feedback_rejected``, ``safety_rejected``, ``limit_violations``, ``command_limit_violations``,
    ``max_joint_speed_ratio``, ``contacts``, ``max_force_N`` (the collision model's force),
    ``min_distance_m``, and ``oscillation_index``, ``vibrating`` while commands came (the hold is no
    vibration; None for too short a stretch).
    """
    limits = spec.arm_limits()
    command_period = plan_timing(scenario).command_link.receive[0]
    arms = {}
    for side, log in logs.items():
        t, signals = log.t, log.signals
        first, last = _command_times(log)
        age = signals["command_age"][:, 0]
        timed_out = signals["timed_out"][:, 0] > 0.5
        flowing = (t >= first) & (t <= last) if first is not None else np.zeros(len(t), bool)
        held = np.flatnonzero(timed_out & (t >= last)) if last is not None else np.flatnonzero(timed_out)
        held_from = float(t[held[0]]) if held.size else None
        q, qdot = log.q, log.qdot
        desired = signals["desired_state"][:, :7]
        contact = signals["contact"][:, 0] > 0.5
        connected = t <= operator_left_at_s if operator_left_at_s is not None else np.ones(len(t), bool)
        try:
            oscillation = oscillation_metrics(t[flowing], qdot[flowing])
            index, vibrating = float(oscillation["oscillation_index"]), bool(oscillation["vibrating"])
        except DrakeBaxterError:  # a log too short for a spectrum
            index, vibrating = None, None
        arms[side] = {
            "commands_delivered": int(signals["command_delivered"][-1, 0]),
            "commands_rejected": int(signals["command_rejected"][-1, 0]),
            "missed_command_ticks": missed_ticks(t, signals["command_delivered"][:, 0], command_period),
            "first_command_s": first,
            "last_command_s": last,
            "max_command_gap_s": float(age[flowing].max()) if flowing.any() else None,
            "held_from_s": held_from,
            "hold_after_last_command_s": None if held_from is None or last is None else held_from - last,
            "timed_out_s": float(timed_out[t >= (first or 0.0)].sum() / scenario.log_rate_hz),
            "final_max_speed_rad_s": float(np.abs(qdot[-1]).max()),
            "feedback_lost": int(signals["feedback_lost"][connected, 0].max(initial=0.0)),
            "feedback_rejected": int(signals["feedback_rejected"][-1, 0]),
            "safety_rejected": int(signals["safety_rejected"][-1, 0]),
            "limit_violations": int(((q < limits.lower) | (q > limits.upper)).any(axis=1).sum()),
            "command_limit_violations": int(((desired < limits.lower) | (desired > limits.upper)).any(axis=1).sum()),
            "max_joint_speed_ratio": float(np.max(np.abs(qdot) / limits.velocity)),
            "contacts": int(np.count_nonzero(contact[1:] & ~contact[:-1]) + int(contact[0])),
            "max_force_N": float(np.linalg.norm(signals["force_W"], axis=1).max()),
            "min_distance_m": float(signals["distance"][:, 0].min()),
            "oscillation_index": index,
            "vibrating": vibrating,
        }
    return arms


def _status(run: PacedRun, robot, end, context, sides) -> str:
    parts = []
    sub, robot_sub = end.GetMyContextFromRoot(context), robot.GetMyContextFromRoot(context)
    for side in sides:
        delivered = end.GetOutputPort(f"{side}.command_delivered").Eval(sub)[0]
        age = end.GetOutputPort(f"{side}.command_age").Eval(sub)[0]
        holding = ", holding" if robot.GetOutputPort(f"{side}.timed_out").Eval(robot_sub)[0] > 0.5 else ""
        parts.append(f"{side}: {delivered:6.0f} commands, newest {1e3 * age:5.0f} ms ago{holding}")
    return "  ".join(parts) + f"  ({1e3 * max(0.0, run.wall_s - run.time):.0f} ms behind real time)"


def run(args: argparse.Namespace) -> int:
    """Serves one operator; see the module docstring for what is written and the exit codes."""
    try:
        return _serve(args)
    except (LinkFailure, RosMasterError, BridgeFailure) as failure:
        print(f"drake-baxter {COMMAND}: error: {failure}", file=sys.stderr, flush=True)
        return 1
    finally:
        shutdown("robot-server done")


def _serve(args: argparse.Namespace) -> int:
    ros = args.backend == "ros"
    if args.ros_master is not None and not ros:
        raise ConfigurationError("--ros-master needs --backend ros")
    uri = master_uri(args.ros_master) if ros else None
    host, port = parse_address(args.listen, "--listen", allow_any_port=True)
    wait_s = positive_finite(args.wait, "--wait")
    scenario = load_scenario(args.scenario, overlay=args.scenario_text)
    security = link_security(args, scenario)  # a bad key file is refused before anything is written
    check_exposure(host, port, security, "listen on")
    if getattr(args, "cameras", False):  # after the fingerprint: the operator's scenario need not list them
        scenario = scenario_with_cameras(scenario)
    explicit = args.duration is not None
    if explicit:
        try:
            scenario = with_overrides(scenario, duration_s=args.duration)
        except ConfigurationError as error:
            raise as_flag_error(error, {"duration_s": f"--duration {args.duration!r}"}) from None
    out = (
        Path(args.out)
        if args.out is not None
        else contained_path("out", f"{scenario.name}_robot", "scenario field name")
    )
    duration = scenario.duration_s
    sides = [arm.side for arm in scenario.arms]
    meta = {"scenario": scenario.name, "listen": args.listen, "transport": args.transport, "backend": args.backend}
    if ros:
        meta["ros_master"] = uri
    # A master that does not answer is refused before anything is written.
    rospy = start_node("drake_baxter_robot_server", uri) if ros else None
    watch = MasterWatch(uri) if ros else None
    with RunFolder(out, COMMAND, force=args.force, meta=meta) as folder:
        # A port in use is a TransportError: one line, exit 2.
        endpoint = (
            TcpServer(host, port, security=security)
            if args.transport == "tcp"
            else UdpEndpoint(host, port, security=security)
        )
        endpoint.on_notice = lambda notice: print(f"{COMMAND}: {notice}", flush=True)
        views = None
        try:
            diagram, robot, end, loggers, monitor, set_state, joint_filter, views = _robot_diagram(
                scenario, endpoint, rospy
            )
            if ros:
                print(f"{COMMAND}: waiting up to {wait_s:g} s for /robot/joint_states on {uri}", flush=True)
                wait_for_robot(joint_filter, scenario, wait_s)
            bound_host, bound_port = endpoint.address
            keyed = "key from the key file" if security.keyed else "no key: loopback only"
            print(
                f"{COMMAND}: listening on {bound_host}:{bound_port} ({args.transport}, backend {args.backend}, "
                f"arms {', '.join(sides)}, {keyed}); waiting up to {wait_s:g} s for the operator",
                flush=True,
            )
            _wait_for_operator(endpoint, wait_s, args.transport)
            operator = _operator_name(endpoint)
            print(f"{COMMAND}: operator {operator} connected; running in real time", flush=True)
            run_log = _stream_log(folder.path, loggers)  # once the operator came: a refused run leaves no folder
            paced = PacedRun.start(diagram, scenario.simulator, "robot", COMMAND, set_state, monitor=monitor)
            if views is not None:
                views.origin = paced.wall_start  # views are shed while the loop is behind real time
            context = paced.simulator.get_context()
            until = duration + (0.0 if explicit else END_GRACE_S)
            left_at, silent, udp = None, False, args.transport == "udp"
            next_drain = LINK_LOG_CHUNK_S

            def finish(complete):
                """Writes the summary of what ran; incomplete after a lost master or a signal."""
                return _finish(
                    folder.path,
                    scenario,
                    run_log,
                    context,
                    paced,
                    operator,
                    left_at,
                    endpoint,
                    args,
                    complete=complete,
                    joint_filter=joint_filter,
                    views=views,
                )

            try:
                while paced.time < until - 1e-9:
                    paced.advance(until)
                    if paced.time >= next_drain - 1e-9:
                        run_log.drain(context)
                        next_drain += LINK_LOG_CHUNK_S
                    if ros and _robot_silent(robot, context, sides, scenario) != silent:
                        silent = not silent
                        print(
                            f"{COMMAND}: "
                            + (
                                f"no joint states for over {scenario.robot.command_timeout_s:g} s "
                                f"at t = {paced.time:.2f} s: commands withheld, the robot holds"
                                if silent
                                else f"joint states flow again at t = {paced.time:.2f} s"
                            ),
                            flush=True,
                        )
                    if watch is not None and watch.lost:
                        endpoint.close()
                        summary = finish(complete=False)
                        raise RosMasterError(
                            f"{watch.error} at t = {paced.time:.2f} s; stopped publishing commands "
                            f"(Baxter holds on its own 0.2 s timeout); kept the "
                            f"{summary['duration_s']:.2f} s run in {folder.path}"
                        )
                    if left_at is None and peer_gone(endpoint):
                        # Over UDP it went with its last frame, UDP_SILENCE_S ago or more.
                        left_at = paced.time - (time.monotonic() - endpoint.last_received_at if udp else 0.0)
                        cause = f"no frame for {UDP_SILENCE_S:g} s" if udp else endpoint.last_error
                        print(
                            f"{COMMAND}: the operator went away at t = {left_at:.2f} s "
                            f"({cause}); the arm holds its last safe command once the newest "
                            f"command is {scenario.robot.command_timeout_s:g} s old",
                            flush=True,
                        )
                        if not explicit:
                            until = min(until, left_at + scenario.robot.command_timeout_s + HOLD_LOG_S)
                    if paced.line_due():
                        paced.say(_status(paced, robot, end, context, sides))
            except BaseException as error:
                stop = interruption(error)
                if stop is None:
                    raise
                endpoint.close()
                summary = finish(complete=False)
                raise Interrupted(
                    getattr(stop, "signal_name", "SIGINT"),
                    f"kept the {summary['duration_s']:.2f} s the robot ran in {folder.path} (log.npz, summary.json)",
                ) from None
        finally:
            endpoint.close()
            if views is not None:
                views.close()
            if watch is not None:
                watch.close()
        summary = finish(complete=True)
        for side, arm in summary["arms"].items():
            held = (
                "held from t = {:.2f} s ({:.0f} ms after the last command)".format(
                    arm["held_from_s"], 1e3 * arm["hold_after_last_command_s"]
                )
                if arm["hold_after_last_command_s"] is not None
                else "no hold"
            )
            print(
                f"  {side}: {arm['commands_delivered']} commands, last at t = {arm['last_command_s'] or 0.0:.2f} "
                f"s, {held}, limit violations {arm['limit_violations']}, max speed/limit "
                f"{arm['max_joint_speed_ratio']:.2f}"
            )
        print(f"wrote {folder.path}/summary.json and {folder.path}/log.npz")
        ended_at = endpoint.last_received_stamp  # the operator's own clock at its last frame
        if left_at is not None and ended_at is not None and left_at < ended_at - _EARLY_MARGIN_S:
            print(
                f"{COMMAND}: the operator ran to t = {ended_at:.2f} s on its clock while this side was at "
                f"t = {left_at:.2f} s ({summary['max_behind_real_time_s']:.2f} s behind real time at most)",
                flush=True,
            )
        if left_early(left_at, ended_at, duration):
            # Inside the folder's block: its run.json then says the session failed.
            raise LinkFailure(
                f"the operator left at t = {left_at:.2f} s, before the run's end at {duration:g} s; "
                "the arm held (give both sides the same scenario and --duration)"
            )
    return 0


def left_early(left_at: float | None, ended_at: float | None, duration: float) -> bool:
    """Whether an operator that went at ``left_at`` on our clock, its newest frame stamped ``ended_at``
    on its own (None: none came), left before the run's ``duration``: judged by the later of the two,
    so a robot behind real time (an operator that ran to its end while we lagged) is not an early leave."""
    if left_at is None:
        return False
    return max(left_at, ended_at if ended_at is not None else 0.0) < duration - _EARLY_MARGIN_S


def _ros_summary(logs: dict[str, ArmLog], joint_filter) -> dict:
    """The ros backend's part of the summary: per arm ``commands_published``,
    ``gripper_commands_published``, ``states_delivered``, ``max_state_age_s`` (the longest the newest
    joint state had been waited on), and the refused joint states by reason (over the whole message,
    both arms)."""
    arms = {
        side: {
            "commands_published": int(log.signals["commands_published"][-1, 0]),
            "gripper_commands_published": int(log.signals["gripper_commands_published"][-1, 0]),
            "states_delivered": int(log.signals["state_delivered"][-1, 0]),
            "max_state_age_s": float(log.signals["state_age"][:, 0].max()),
        }
        for side, log in logs.items()
    }
    return {"arms": arms, "joint_states_rejected": dict(joint_filter.rejects)}


def _finish(
    out_dir: Path,
    scenario: Scenario,
    run_log: ChunkedRunLog,
    context,
    run: PacedRun,
    operator: str,
    left_at,
    endpoint: Endpoint,
    args,
    *,
    complete: bool,
    joint_filter=None,
    views=None,
) -> dict:
    # A second Ctrl-C waits for the files (raised after them when the run was otherwise complete).
    with signals_deferred(raise_after=complete):
        try:
            logs, logged = run_log.finish(context), True
            extra = _computed_signals(scenario, logs)
        except RunLogError:  # nothing was logged
            logs, logged, extra = {}, False, {}
        summary = {
            "scenario": scenario.name,
            "role": "robot",
            "backend": args.backend,
            "listen": args.listen,
            "transport": args.transport,
            "operator": operator,
            "complete": complete,
            "duration_s": run.time,
            "wall_s": run.wall_s,
            "realtime_factor": run.time / run.wall_s if run.wall_s > 0 else None,
            "max_behind_real_time_s": max(run.max_behind_s, run.monitor.summary()["max_s"]),
            # How late on the wall clock each robot tick ran: the frames' timing the operator saw.
            "pacing_lateness": run.monitor.summary(),
            "operator_left_at_s": left_at,
            # The operator's clock at its newest frame: how far its run went, whatever our lag.
            "operator_last_stamp_s": endpoint.last_received_stamp,
            "command_timeout_s": scenario.robot.command_timeout_s,
            "refused_operators": endpoint.stats.refused_peers,
            # Peers refused before or instead of a session, by reason (transport.REFUSALS), and frames of
            # the session refused by reason (protocol.REASONS: bad_mac, replayed, ...).
            "refusals": dict(endpoint.stats.refusals),
            "frame_rejects": dict(endpoint.stats.rejects),
            "authenticated": endpoint.security.keyed,
            "frames_received": endpoint.stats.frames_received,
            "frames_sent": endpoint.stats.frames_sent,
            "frames_rejected": endpoint.stats.rejected,
            "arms": robot_summary(scenario, logs, left_at) if logged else {},
        }
        if views is not None:  # the console's views and head pan (console/link_views.py)
            summary["views"] = views.summary()
        if joint_filter is not None:
            summary["ros_master"] = master_uri(args.ros_master)
            ros = _ros_summary(logs, joint_filter) if logged else {"arms": {}, "joint_states_rejected": {}}
            summary["joint_states_rejected"] = ros["joint_states_rejected"]
            for side, extra in ros["arms"].items():
                summary["arms"][side].update(extra)
        if logged:
            run_log.write_npz(out_dir / "log.npz", extra)
        write_json(out_dir / "summary.json", summary)
        del logs
        run_log.remove()
    return summary
