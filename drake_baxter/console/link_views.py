"""The console over the two-process link: the robot's camera views to the operator, the head pan back.

Robot side, :class:`RobotViews` (in ``robot-server``'s diagram when its cameras are on): once the
operator has asked for views (its first head pan frame: an operator without ``--console`` never
sends one, so it is sent no view), a publish at the cameras' rate copies each ``camera.{name}.rgb``
(stamped with its render's ``camera.{name}.rendered`` where the station has it) and hands the copies
to an encoder thread (latest wins: a tick's frames not yet encoded are
replaced); the JPEGs encoded since the last tick go out as camera view frames (protocol.py type 3)
when the endpoint's own send queue is empty, so a view never queues ahead of a command or a
feedback frame (a view waiting is replaced by the next of its camera). Its output
``head.pan_command`` is the newest head pan frame's (type 4) target, clamped to the joint's limits
as :class:`~drake_baxter.console.keyboard.HeadPan` clamps (counted in ``head_clamped``), and speed
ratio; [0, 0] (hold) before the first. With the views, at the same publish, each arm's wrist IR
reading (``{side}.ir_range``, where the station has it) goes out as a range frame (type 5), the
thesis's IR bar on the operator's screen.

Operator side, :class:`OperatorViews` (in ``operator --console``'s diagram): a publish at the
cameras' rate takes the views that came (newest per camera) and offers them, as they are, to the
console's server with each arm's force and contact from the feedback frames, its IR reading from the
range frames (none came: the page says it is not on the link) and clutch and gripper from the
operator's station; at a tick of its own (the robot's command rate) the console's head keys
step a HeadPan whose command is sent as a head pan frame (on a change, and every ``HEAD_RESEND_S`` so
a lost datagram heals and the robot knows a console is there). Both run in their simulation's
thread, the thread that owns the endpoint.
"""

from __future__ import annotations

import math
import threading
import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from drake_baxter.console.keyboard import HeadPan
from drake_baxter.console.server import EncodedFrame, encode_jpeg
from drake_baxter.console.tap import arm_safety
from drake_baxter.network.protocol import (
    MAX_HELD_BY,
    MAX_VIEW_PAYLOAD_BYTES,
    VIEW_HEADER,
    ArmSafety,
    CameraView,
    HeadCommand,
    RangeMessage,
    SafetyMessage,
    encode,
)
from drake_baxter.robot.baxter_spec import HEAD_PAN_LIMITS
from drake_baxter.stations.live_display import ir_bar_fraction
from drake_baxter.systems.contact_safety import DETECTION_STATE_FIELDS
from drake_baxter.systems.self_collision_avoidance import AVOIDANCE_STATE_FIELDS
from drake_baxter.validation import positive_finite

__all__ = [
    "HEAD_RESEND_S",
    "NOT_ON_LINK",
    "VIEW_MAX_BEHIND_S",
    "OperatorViews",
    "RobotViews",
    "clamp_head_target",
    "warm_up_cameras",
]

#: The operator repeats its head pan command this often [s] (ours).
HEAD_RESEND_S = 0.5
#: The robot renders no view while its loop runs more than this behind the wall clock [s] (ours: the
#: robot's commands and feedback keep real time first; a view is shed, not late).
VIEW_MAX_BEHIND_S = 0.02
#: ... but after this many camera ticks shed in a row one is rendered anyway (ours: a robot that cannot
#: keep real time still shows its operator a view a second at 20 Hz).
MAX_SHED_IN_A_ROW = 20
#: What the console shows in one process that the link does not carry (the page says so): nothing since
#: the safety frames (with the names of what holds an arm).
NOT_ON_LINK = ()


def clamp_head_target(target: float) -> tuple[float, bool]:
    """(the target within the head_pan joint's limits [rad], whether it had to be clamped)."""
    clamped = float(np.clip(target, *HEAD_PAN_LIMITS))
    return clamped, clamped != target


class _Encoder:
    """One worker thread: JPEG-encodes the newest tick's frames ``(pan, [(index, rgb, sim_t, epoch_ms)])``
    (an older tick not yet started is replaced); ``take()`` returns the views encoded since the last
    call (camera index -> args)."""

    def __init__(self):
        self._lock = threading.Condition()
        self._pending = None
        self._done: dict[int, tuple] = {}
        self._last: dict[int, np.ndarray] = {}
        self.busy = False
        self.too_big = 0  # JPEGs past a view's payload: not sent (counted)
        self._closed = False
        threading.Thread(target=self._work, name="view-encoder", daemon=True).start()

    def offer(self, job) -> None:
        with self._lock:
            self._pending = job
            self._lock.notify()

    def take(self) -> dict[int, tuple]:
        with self._lock:
            done, self._done = self._done, {}
        return done

    def close(self) -> None:
        with self._lock:
            self._closed = True
            self._lock.notify()

    def _work(self) -> None:
        while True:
            with self._lock:
                while self._pending is None and not self._closed:
                    self._lock.wait()
                if self._closed:
                    return
                (pan, frames), self._pending = self._pending, None
                self.busy = True
            try:
                for index, rgb, sim_t, epoch_ms in frames:
                    last = self._last.get(index)
                    if last is not None and last.shape == rgb.shape and np.array_equal(last, rgb):
                        continue  # a held frame: the operator has it
                    if not rgb.any():
                        continue  # the blank before the camera's first render: nothing to show
                    jpeg = encode_jpeg(rgb)
                    self._last[index] = rgb
                    if VIEW_HEADER.size + len(jpeg) > MAX_VIEW_PAYLOAD_BYTES:
                        self.too_big += 1
                        continue
                    with self._lock:
                        self._done[index] = (sim_t, epoch_ms, pan, rgb.shape[1], rgb.shape[0], jpeg)
            finally:
                self.busy = False


class RobotViews(LeafSystem):
    """Inputs ``camera.{name}.rgb`` per camera (``cameras``: name -> (width, height), in the scenario's
    order), optionally ``camera.{name}.rendered`` (2: the simulated time of the positions the frame
    shows [s] and the wall time it was rendered [ms since the epoch], RemoteCameras'; unconnected or
    negative: the tick's time stamps the view), ``head.pan_state`` (2: pan [rad], is_turning;
    unconnected: the views say the pan is not known, as it is while it reads NaN) and per arm of
    ``sides`` ``{side}.ir_range`` (1 [m]; unconnected: no range frame for that arm), ``{side}.avoidance_state``
    and ``{side}.collision_detection_state`` (Baxter's own safety: console/tap.arm_safety; unconnected:
    no safety frame for that arm) with ``{side}.collision_objects`` (the names of what holds the arm;
    unconnected: none); output
    ``head.pan_command`` (2). ``endpoint``: the robot's link endpoint."""

    def __init__(self, cameras: dict[str, tuple[int, int]], endpoint, rate_hz: float, head_rate_hz: float, sides=()):
        super().__init__()
        self._endpoint = endpoint
        self._encoder = _Encoder()
        self._cameras = [
            self.DeclareAbstractInputPort(f"camera.{name}.rgb", AbstractValue.Make(ImageRgba8U(width, height)))
            for name, (width, height) in cameras.items()
        ]
        self._rendered = [self.DeclareVectorInputPort(f"camera.{name}.rendered", 2) for name in cameras]
        self._pan = self.DeclareVectorInputPort("head.pan_state", 2)
        self._ranges = {side: self.DeclareVectorInputPort(f"{side}.ir_range", 1) for side in sides}
        self.ranges_sent = 0
        self._safety = {
            side: (
                self.DeclareVectorInputPort(f"{side}.avoidance_state", len(AVOIDANCE_STATE_FIELDS)),
                self.DeclareVectorInputPort(f"{side}.collision_detection_state", len(DETECTION_STATE_FIELDS)),
                self.DeclareAbstractInputPort(f"{side}.collision_objects", AbstractValue.Make(())),
            )
            for side in sides
        }
        self.safety_sent = 0
        self._command = self.DeclareDiscreteState(np.zeros(2))
        self.DeclareStateOutputPort("head.pan_command", self._command)
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / positive_finite(head_rate_hz, "head rate"), 0.0, self._head)
        self.DeclarePeriodicPublishEvent(1.0 / positive_finite(rate_hz, "camera rate_hz"), 0.0, self._views)
        self.operator_wants_views = False
        self.head_commands = 0
        self.head_clamped = 0
        self.views_sent = 0
        self.view_bytes = 0
        self.views_replaced = 0  # encoded views a newer one of the same camera replaced before they went
        self._waiting: dict[int, tuple] = {}
        self._sequence = 0
        self.head_target = None  # the newest head pan command's target, clamped [rad]
        #: Monotonic wall time [s] of the run's t = 0 (robot-server sets it when its clock starts); None:
        #: no shedding.
        self.origin: float | None = None
        self._behind = 0.0
        self.frames_shed = 0  # camera ticks not rendered: the loop was behind the wall clock
        self._shed_in_a_row = 0

    def frame_wanted(self) -> bool:
        """The camera gate (stations/cameras.py, RemoteCameras): render only when the operator asked for
        views, the encoder is free and the loop keeps real time (within VIEW_MAX_BEHIND_S; one tick in
        MAX_SHED_IN_A_ROW + 1 even when it does not)."""
        if not self.operator_wants_views or self._encoder.busy:
            return False
        if self._behind > VIEW_MAX_BEHIND_S and self._shed_in_a_row < MAX_SHED_IN_A_ROW:
            self.frames_shed += 1
            self._shed_in_a_row += 1
            return False
        self._shed_in_a_row = 0
        return True

    def close(self) -> None:
        self._encoder.close()

    def _head(self, context, discrete_state) -> None:
        if self.origin is not None:
            self._behind = time.monotonic() - self.origin - context.get_time()
        commands = self._endpoint.poll(kind="head")
        if not commands:
            return
        self.operator_wants_views = True
        self.head_commands += len(commands)
        newest = commands[-1]
        target, clamped = clamp_head_target(newest.target_rad)
        self.head_clamped += int(clamped)
        self.head_target = target
        discrete_state.get_mutable_vector(self._command).SetFromVector([target, newest.speed_ratio])

    def _views(self, context) -> None:
        if not self.operator_wants_views or not self._endpoint.connected:
            return
        ranges = {}
        for side, port in self._ranges.items():
            reading = float(port.Eval(context)[0]) if port.HasValue(context) else math.nan
            if not math.isnan(reading):  # NaN (or unconnected): no reading to show
                ranges[side] = reading
        if ranges:  # a few bytes: sent each tick, before the views
            self._sequence += 1
            if self._endpoint.send(encode(RangeMessage(self._sequence, context.get_time(), ranges))):
                self.ranges_sent += 1
        safety = {
            side: ArmSafety(
                **arm_safety(avoidance.Eval(context), detection.Eval(context)),
                # Baxter has fewer bodies than MAX_HELD_BY: the cut never drops one.
                held_by=tuple(objects.Eval(context))[:MAX_HELD_BY] if objects.HasValue(context) else (),
            )
            for side, (avoidance, detection, objects) in self._safety.items()
            if avoidance.HasValue(context) and detection.HasValue(context)
        }
        if safety:  # as the ranges
            self._sequence += 1
            if self._endpoint.send(encode(SafetyMessage(self._sequence, context.get_time(), safety))):
                self.safety_sent += 1
        if self._cameras and not self._encoder.busy:
            pan = float(self._pan.Eval(context)[0]) if self._pan.HasValue(context) else None
            pan = pan if pan is not None and math.isfinite(pan) else None  # (ros) no head state yet
            tick = (context.get_time(), 1e3 * time.time())
            frames = []
            for i, (port, rendered) in enumerate(zip(self._cameras, self._rendered)):
                stamp = rendered.Eval(context) if rendered.HasValue(context) else (-1.0, -1.0)
                sim_t, epoch_ms = (float(stamp[0]), float(stamp[1])) if min(stamp) >= 0.0 else tick
                frames.append((i, port.Eval(context).data[:, :, :3].copy(), sim_t, epoch_ms))
            self._encoder.offer((pan, frames))
        done = self._encoder.take()
        self.views_replaced += len(set(done) & set(self._waiting))
        self._waiting.update(done)
        if self._waiting and self._endpoint.send_backlog_bytes == 0:
            for index, (sim_t, epoch_ms, pan, width, height, jpeg) in sorted(self._waiting.items()):
                self._sequence += 1
                view = CameraView(self._sequence, sim_t, index, width, height, pan, epoch_ms, jpeg)
                frame = encode(view)
                if self._endpoint.send(frame):
                    self.views_sent += 1
                    self.view_bytes += len(frame)
            self._waiting.clear()

    def summary(self) -> dict:
        return {
            "operator_asked_for_views": self.operator_wants_views,
            "views_sent": self.views_sent,
            "ranges_sent": self.ranges_sent,
            "safety_sent": self.safety_sent,
            "view_frame_bytes": self.view_bytes,
            "views_replaced_unsent": self.views_replaced,
            "views_too_big": self._encoder.too_big,
            "camera_ticks_shed_behind_real_time": self.frames_shed,
            "head_commands": self.head_commands,
            "head_clamped": self.head_clamped,
            "head_target_rad": self.head_target,
        }


def warm_up_cameras(station, cameras, root_context) -> None:
    """Renders each of ``cameras`` once in ``root_context`` (the renderer's first frame costs about a
    second: taken before the robot's clock starts, not in its real-time loop); a station without the
    sensors (the ROS one) is left alone."""
    for camera in cameras:
        if station.HasSubsystemNamed(f"camera.{camera.name}"):
            sensor = station.GetSubsystemByName(f"camera.{camera.name}")
            sensor.color_image_output_port().Eval(sensor.GetMyContextFromRoot(root_context))


class OperatorViews(LeafSystem):
    """Inputs per arm ``{side}.force_W`` (3) (the link end's, from the feedback frames), ``{side}.clutch``
    and ``{side}.gripper`` (the operator station's); output ``head.pan`` (1) [rad]: the head pan of the
    newest camera view that carried one, NaN before (for the 3D model, stations/link_model.py), a
    discrete state. Its update at ``rate_hz`` takes the link's views, IR readings and safety states and
    feeds them to ``server`` (a
    ConsoleServer) at ``rate_hz`` and takes the console's head keys from ``keys`` (a ConsoleKeys) at
    ``head_rate_hz`` (a tick of their own, as in one process: console/head_keys.py)."""

    def __init__(self, endpoint, server, keys, sides, rate_hz: float, head_rate_hz: float = 100.0):
        super().__init__()
        self._endpoint, self._server, self._keys, self._sides = endpoint, server, keys, list(sides)
        self.head = HeadPan()
        self._arms = {
            side: {
                name: self.DeclareVectorInputPort(f"{side}.{name}", size)
                for name, size in (("force_W", 3), ("clutch", 1), ("gripper", 1))
            }
            for side in self._sides
        }
        self._pan_state = self.DeclareDiscreteState(np.array([math.nan]))
        # One update both takes the link's frames and offers them to the page: a publish at t sees the
        # state before the update at t, so a publish of its own would show the page a tick late.
        self.DeclarePeriodicDiscreteUpdateEvent(1.0 / positive_finite(rate_hz, "console rate_hz"), 0.0, self._update)
        self.DeclarePeriodicPublishEvent(1.0 / positive_finite(head_rate_hz, "head keys rate_hz"), 0.0, self._head_tick)
        self.DeclareStateOutputPort("head.pan", self._pan_state)
        self._views: dict[int, EncodedFrame] = {}
        self._ranges: dict[str, float] = {}  # the newest IR reading per arm [m]
        self.ranges_received = 0
        self._safety: dict[str, ArmSafety] = {}  # the newest safety state per arm
        self.safety_received = 0
        self._sent_command, self._sent_at, self._sequence = None, -np.inf, 0
        self._second, self._rate = (time.monotonic(), 0.0), 1.0
        self.views_received = 0
        self.view_bytes = 0
        self.head_frames_sent = 0

    def _head_tick(self, context) -> None:
        t = context.get_time()
        for code, page_ms in self._keys.take("head") + self._keys.take("console"):
            self.head.press(code)
            self._server.ack(page_ms, code)  # the command goes out below, in this same tick
        command = self.head.command()
        now = time.monotonic()
        changed = self._sent_command is None or not np.array_equal(command, self._sent_command)
        if changed or now - self._sent_at > HEAD_RESEND_S:
            self._sequence += 1
            if self._endpoint.send(encode(HeadCommand(self._sequence, t, float(command[0]), float(command[1])))):
                self.head_frames_sent += 1
                self._sent_command, self._sent_at = command, now

    def _take(self) -> float | None:
        """Takes the link's new views, IR readings and safety states; the newest head pan a view carried."""
        pan = None
        for view in self._endpoint.poll(kind="camera"):
            self.views_received += 1
            self.view_bytes += len(view.jpeg)
            self._views[view.camera] = EncodedFrame(view.jpeg, view.width, view.height, view.stamp, view.taken_epoch_ms)
            pan = view.head_pan_rad if view.head_pan_rad is not None else pan
        for reading in self._endpoint.poll(kind="range"):
            self.ranges_received += 1
            self._ranges.update(reading.arms)
        for message in self._endpoint.poll(kind="safety"):
            self.safety_received += 1
            self._safety.update(message.arms)
        return pan

    def take_remaining(self) -> None:
        """At the run's end: takes what came after the last update (the Simulator stops at the end time before
        the updates due there), so the summary counts all that arrived."""
        self._take()

    def _update(self, context, state) -> None:
        t, now = context.get_time(), time.monotonic()
        pan = self._take()
        if pan is None:
            pan = float(context.get_discrete_state(self._pan_state)[0])
        state.get_mutable_vector().SetAtIndex(0, pan)
        second_wall, second_t = self._second
        if now - second_wall >= 1.0:
            self._rate, self._second = (t - second_t) / (now - second_wall), (now, t)
        arms = {}
        for side, ports in self._arms.items():
            distance = self._ranges.get(side, math.nan)  # none came yet: the page says not on the link
            safety = self._safety.get(side)  # as the IR reading (the ROS station sends none)
            arms[side] = {
                "distance_m": distance,
                "ir_fraction": math.nan if math.isnan(distance) else ir_bar_fraction(distance),
                "force_W": np.asarray(ports["force_W"].Eval(context), dtype=float).tolist(),
                "clutch": bool(ports["clutch"].Eval(context)[0] > 0.5),
                "gripper": bool(ports["gripper"].Eval(context)[0] > 0.5),
                "safety": None
                if safety is None
                else {
                    "held": safety.held,
                    "other_arm": safety.other_arm,
                    "collision_objects": list(safety.held_by),
                    "min_distance_m": safety.min_distance_m,
                    "impact": safety.impact,
                    "impacts": safety.impacts,
                },
            }
        self._server.set_run_status(self._rate, False, pan)
        self._server.offer(t, 1e3 * time.time(), sorted(self._views.items()), arms)

    def summary(self) -> dict:
        return {
            "views_received": self.views_received,
            "ranges_received": self.ranges_received,
            "safety_received": self.safety_received,
            "view_jpeg_bytes": self.view_bytes,
            "head_frames_sent": self.head_frames_sent,
            "head_target_rad": float(self.head.target),
        }
