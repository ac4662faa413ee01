"""ConsoleTap: the LeafSystem that reads what the console shows from the stations' ports.

A periodic publish at ``rate_hz`` (the cameras' frame rate) reads each camera's last frame
(``camera.{name}.rgb`` inputs, ImageRgba8U) and per arm the wrist IR range sensor's reading [m]
(``{side}.ir_range``: +inf no return, -inf too close), the force [N, world], the clutch, the
gripper and Baxter's own safety state (``{side}.avoidance_state``, ``{side}.collision_objects``,
``{side}.collision_detection_state``: docs/safety.md), and hands them to ``sink(sim_t, epoch_ms, frames,
arms)``: per camera ``(index, rgb)``, a copy of its frame (RGB, height x width x 3 uint8, the tap's
time's), and the arms' readings. (Frames rendered in a process of their own reach the console's server
as they come back, not through the tap: console/live.py FrameGate.) The sink must not
block (the console's server keeps the latest and drops the older: latest wins); JPEG encoding
happens on the server's thread, not in the simulation.
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.framework import LeafSystem
from pydrake.systems.sensors import ImageRgba8U

from drake_baxter.stations.live_display import ir_bar_fraction
from drake_baxter.systems.contact_safety import DETECTION_STATE_FIELDS
from drake_baxter.systems.self_collision_avoidance import AVOIDANCE_STATE_FIELDS, NOT_MEASURED_M
from drake_baxter.validation import positive_finite

__all__ = ["ConsoleTap"]


class ConsoleTap(LeafSystem):
    """Inputs ``camera.{name}.rgb`` per camera and ``{side}.ir_range``, ``{side}.force_W``,
    ``{side}.clutch``, ``{side}.gripper``, ``{side}.avoidance_state``, ``{side}.collision_detection_state``
    and ``{side}.collision_objects`` (abstract tuple of body names; unconnected with the avoidance off)
    per arm; no outputs (a publish event feeds ``sink``)."""

    def __init__(self, cameras: dict[str, tuple[int, int]], sides, rate_hz: float, sink):
        super().__init__()
        self._sink, self._sides = sink, list(sides)
        self._cameras = [
            self.DeclareAbstractInputPort(f"camera.{name}.rgb", AbstractValue.Make(ImageRgba8U(width, height)))
            for name, (width, height) in cameras.items()
        ]
        self._arms = {
            side: {
                name: self.DeclareVectorInputPort(f"{side}.{name}", size)
                for name, size in (
                    ("ir_range", 1),
                    ("force_W", 3),
                    ("clutch", 1),
                    ("gripper", 1),
                    ("avoidance_state", len(AVOIDANCE_STATE_FIELDS)),
                    ("collision_detection_state", len(DETECTION_STATE_FIELDS)),
                )
            }
            for side in self._sides
        }
        for side in self._sides:
            self._arms[side]["collision_objects"] = self.DeclareAbstractInputPort(
                f"{side}.collision_objects", AbstractValue.Make(())
            )
        period = 1.0 / positive_finite(rate_hz, "console rate_hz")
        self.DeclarePeriodicPublishEvent(period, 0.0, self._publish)

    def _publish(self, context) -> None:
        frames = [(i, port.Eval(context).data[:, :, :3].copy()) for i, port in enumerate(self._cameras)]
        arms = {}
        for side, ports in self._arms.items():
            distance = float(ports["ir_range"].Eval(context)[0])  # the status's distance_m: null unless finite
            arms[side] = {
                "distance_m": distance,
                "ir_fraction": ir_bar_fraction(distance),
                "force_W": np.asarray(ports["force_W"].Eval(context), dtype=float).tolist(),
                "clutch": bool(ports["clutch"].Eval(context)[0] > 0.5),
                "gripper": bool(ports["gripper"].Eval(context)[0] > 0.5),
                "safety": _safety(context, ports),
            }
        self._sink(context.get_time(), 1e3 * time.time(), frames, arms)


def arm_safety(avoidance, detection) -> dict:
    """One arm's safety state from its ``avoidance_state`` (AVOIDANCE_STATE_FIELDS) and
    ``collision_detection_state`` (DETECTION_STATE_FIELDS) vectors: held, the other arm among what holds
    it, the smallest checked distance [m] (None before the first tick or with nothing checked), stopped
    by an impact, impacts so far (as protocol.ArmSafety carries it over the link)."""
    distance = float(avoidance[AVOIDANCE_STATE_FIELDS.index("min_distance_m")])
    return {
        "held": bool(avoidance[AVOIDANCE_STATE_FIELDS.index("held")] > 0.5),
        "other_arm": bool(avoidance[AVOIDANCE_STATE_FIELDS.index("other_arm")] > 0.5),
        "min_distance_m": distance if distance < NOT_MEASURED_M else None,
        "impact": bool(detection[DETECTION_STATE_FIELDS.index("collision_state")] > 0.5),
        "impacts": int(detection[DETECTION_STATE_FIELDS.index("impacts")]),
    }


def _safety(context, ports) -> dict:
    """One arm's safety state for the status: :func:`arm_safety` and the names of what holds it."""
    objects = ports["collision_objects"]
    state = arm_safety(ports["avoidance_state"].Eval(context), ports["collision_detection_state"].Eval(context))
    return {**state, "collision_objects": list(objects.Eval(context)) if objects.HasValue(context) else []}
