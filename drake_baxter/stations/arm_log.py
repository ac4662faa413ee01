"""What a run logs per arm, and the log of a finished run.

Each arm's signals are stacked by one Multiplexer into one VectorLogSink (one Python-free
sink per arm). Some signals are not logged but recomputed from logged ones (for each part of
a streamed log, runs.log, or after the run), by the same functions the diagram's systems
wrap, so logging them costs nothing:

- a scripted stylus's command signals (``twist_command``, ``clutch``, ``gripper``,
  ``command_stamp``, ``haptic_rejected``): functions of time alone, computed at the log
  times by ``HapticSource.command_rows``;
- the robot side's ``ee_pose``, ``force_W``, ``distance`` and ``contact``: functions of the
  logged joint angles (ArmForwardKinematics, CollisionFeedbackEstimator),
  :func:`robot_side_signals` (with the ``scene_graph`` estimator the last three are logged: they
  depend on where the scene's free objects are).

tests/test_arm_log.py checks both against the diagram's own ports.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from pydrake.systems.primitives import Multiplexer, VectorLogSink

from drake_baxter.numerics.collision import CompiledFeedback
from drake_baxter.numerics.haptics import COMMAND_COLUMNS
from drake_baxter.numerics.kinematics import BaxterArm, pose_to_vector
from drake_baxter.scenario import Scenario
from drake_baxter.systems.forecast_wln_diff_ik import SIGNALS_LAYOUT

__all__ = [
    "ArmLog",
    "ArmLogger",
    "LOGGED_SIGNALS",
    "RECOMPUTED_SIGNALS",
    "add_arm_logger",
    "add_port_logger",
    "robot_side_signals",
]

#: What the loggers record per arm: name -> the station output port ``{side}.{port}``, plus
#: "state" (the plant's q and v).
LOGGED_SIGNALS = {
    "twist_command": ("operator", "twist_command"),
    "clutch": ("operator", "clutch"),
    "gripper": ("operator", "gripper"),
    "command_stamp": ("operator", "command_stamp"),
    "rendered_force": ("operator", "rendered_force"),
    "haptic_rejected": ("operator", "haptic_rejected"),
    "q_command": ("operator", "q_command"),
    "target_pose": ("operator", "target_pose"),
    "diagnostics": ("operator", "diagnostics"),
    "planner_rejected": ("operator", "planner_rejected"),
    "desired_state": ("robot", "desired_state"),
    "safety_rejected": ("robot", "safety_rejected"),
    "timed_out": ("robot", "timed_out"),
    "state": ("robot", "state"),
    "gripper_state": ("robot", "gripper_state"),  # the two fingers' positions then velocities
    "gripper_desired_state": ("robot", "gripper_desired_state"),  # what the fingers' PD is sent
    "avoidance_state": ("robot", "avoidance_state"),  # self-collision avoidance: AVOIDANCE_STATE_FIELDS
    "ir_range": ("robot", "ir_range"),  # the wrist IR range sensor's ray [m], +inf: no return (WristRangeSensor)
    "collision_detection_state": ("robot", "collision_detection_state"),  # contact safety: DETECTION_STATE_FIELDS
    "external_torque": ("robot", "external_torque"),  # the momentum observer's estimate [N m]
}
#: The operator's signals a scripted stylus's HapticSource computes at any time: signal ->
#: its HapticSource output port (a column group of COMMAND_COLUMNS).
_COMMAND_SIGNALS = {
    "twist_command": "twist_command",
    "clutch": "clutch",
    "gripper": "gripper",
    "command_stamp": "command_stamp",
    "haptic_rejected": "rejected_samples",
}
#: The planner's signals our planner stacks into one output (read once per sample): signal -> its rows.
_PLANNER_SIGNALS = {
    "q_command": SIGNALS_LAYOUT["q_command"],
    "target_pose": SIGNALS_LAYOUT["target_pose"],
    "diagnostics": SIGNALS_LAYOUT["diagnostics"],
    "planner_rejected": SIGNALS_LAYOUT["rejected_commands"],
}


#: Signals recomputed after the run from the logged joint angles (robot_side_signals).
RECOMPUTED_SIGNALS = ("ee_pose", "force_W", "distance", "contact")


@dataclass
class ArmLog:
    """One arm's logged signals, sampled at the scenario's log rate (arrays are (n_samples, size); in
    memory, or read-only memory-mapped from a streamed log's files, runs.log)."""

    t: np.ndarray
    signals: dict[str, np.ndarray]

    @property
    def q(self) -> np.ndarray:
        """Measured joint angles [rad]."""
        return self.signals["state"][:, :7]

    @property
    def qdot(self) -> np.ndarray:
        """Measured joint velocities [rad/s]."""
        return self.signals["state"][:, 7:]

    @property
    def p_ee(self) -> np.ndarray:
        """Measured end-effector (tool) position in base [m]."""
        return self.signals["ee_pose"][:, :3]


def robot_side_signals(side: str, q: np.ndarray, scenario: Scenario, boxes) -> dict[str, np.ndarray]:
    """The tool pose and the collision feedback at each logged joint state, as the diagram computes them
    (with the ``scene_graph`` estimator or the Kinect's boxes only the tool pose: the feedback is logged,
    add_arm_logger)."""
    arm = BaxterArm(side, tool=scenario.planner.tool)
    cfg = scenario.collision
    if cfg.estimator == "scene_graph" or cfg.obstacles_from == "kinect":  # boxes not known from q alone
        return {"ee_pose": np.array([pose_to_vector(arm.fk(qi)) for qi in q]).reshape(-1, 7)}
    pose = np.empty((len(q), 7))
    force, distance, contact = np.empty((len(q), 3)), np.empty((len(q), 1)), np.empty((len(q), 1))
    feedback_of = CompiledFeedback(
        cfg.radius_m,
        boxes,
        model=cfg.force_model,
        constant_force_N=cfg.constant_force_N,
        stiffness_N_per_m=cfg.stiffness_N_per_m,
        max_force_N=cfg.max_force_N,
    )
    for i, qi in enumerate(q):
        X = arm.fk(qi)
        pose[i] = pose_to_vector(X)
        feedback = feedback_of(X[:3, 3])
        force[i], distance[i, 0], contact[i, 0] = feedback.force_W, feedback.min_signed_distance, feedback.in_contact
    return {"ee_pose": pose, "force_W": force, "distance": distance, "contact": contact}


@dataclass
class ArmLogger:
    """One arm's logged signals: one VectorLogSink of the signals stacked (``layout``: name ->
    slice of its rows). The HapticSource's command signals of a scripted stylus are functions
    of time alone; they are not logged but computed at the log times (``computed``: name ->
    columns of ``haptic.command_rows``)."""

    sink: VectorLogSink
    layout: dict[str, slice]
    haptic: object = None  # the arm's HapticSource
    computed: dict[str, slice] = field(default_factory=dict)

    def signals(self, root_context, after: float = -np.inf) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """(sample times (n,), name -> samples (n, size)) that the sink in ``root_context`` holds,
        those logged after the time ``after`` [s] only (what a drain has not written yet)."""
        log = self.sink.FindLog(root_context)
        times = log.sample_times()
        newer = times > after
        t, data = times[newer].copy(), log.data()[:, newer]
        signals = {name: data[rows].T.copy() for name, rows in self.layout.items()}
        if self.computed:
            rows = self.haptic.command_rows(t)
            signals.update({name: rows[:, columns].copy() for name, columns in self.computed.items()})
        return t, signals

    def held_samples(self, root_context) -> int:
        """How many samples the sink holds in memory now."""
        return self.sink.FindLog(root_context).num_samples()

    def clear(self, root_context) -> None:
        """Empties the sink (after its samples went to disk: runs.log.ChunkedRunLog)."""
        self.sink.FindMutableLog(root_context).Clear()


def add_arm_logger(
    builder, side: str, rate_hz: float, stations: dict, haptic, *, log_feedback: bool = False
) -> ArmLogger:
    """Logs LOGGED_SIGNALS of one arm from the stations' ``{side}.{port}`` outputs (``stations``:
    "operator"/"robot" -> its Diagram) through one Multiplexer into one sink named
    ``{side}.log``; the command signals of a precomputed stylus (``haptic``) are computed at the
    log times instead. ``log_feedback``: log the robot station's ``force_W``, ``distance`` and
    ``contact`` too (an estimator on the scene's geometry, which the joint angles alone do not give)."""
    ports, computed = {}, {}
    if log_feedback:
        ports.update(
            {
                signal: stations["robot"].GetOutputPort(f"{side}.{signal}")
                for signal in ("force_W", "distance", "contact")
            }
        )
    stacked = stations["operator"].HasOutputPort(f"{side}.planner_signals")
    if stacked:
        ports["planner_signals"] = stations["operator"].GetOutputPort(f"{side}.planner_signals")
    for signal, (station, port_name) in LOGGED_SIGNALS.items():
        if haptic.precomputed and signal in _COMMAND_SIGNALS:
            computed[signal] = COMMAND_COLUMNS[_COMMAND_SIGNALS[signal]]
        elif stacked and signal in _PLANNER_SIGNALS:
            continue
        elif stations[station].HasOutputPort(f"{side}.{port_name}"):  # Drake's planner has no diagnostics
            ports[signal] = stations[station].GetOutputPort(f"{side}.{port_name}")
    logger = add_port_logger(builder, f"{side}.log", ports, rate_hz)
    layout = logger.layout
    if stacked:
        block = layout.pop("planner_signals")
        layout.update(
            {
                signal: slice(block.start + rows.start, block.start + rows.stop)
                for signal, rows in _PLANNER_SIGNALS.items()
            }
        )
    return ArmLogger(logger.sink, layout, haptic, computed)


def add_port_logger(builder, name: str, ports: dict, rate_hz: float) -> ArmLogger:
    """Logs ``ports`` (signal name -> output port) stacked by one Multiplexer into one VectorLogSink
    named ``name`` (no computed signals)."""
    stack = builder.AddNamedSystem(f"{name}.stack", Multiplexer([port.size() for port in ports.values()]))
    sink = builder.AddNamedSystem(name, VectorLogSink(stack.get_output_port().size(), 1.0 / rate_hz))
    builder.Connect(stack.get_output_port(), sink.get_input_port())
    layout, row = {}, 0
    for i, (signal, port) in enumerate(ports.items()):
        builder.Connect(port, stack.get_input_port(i))
        layout[signal] = slice(row, row + port.size())
        row += port.size()
    return ArmLogger(sink, layout)
