"""ConsoleTap: the LeafSystem that reads what the console shows from the stations' ports.

A periodic publish at ``rate_hz`` (the cameras' frame rate) reads each camera's last frame
(``camera.{name}.rgb`` inputs, ImageRgba8U) and per arm the wrist IR range sensor's reading [m]
(``{side}.ir_range``: +inf no return, -inf too close), the force [N, world], the clutch and the
gripper, and hands them to ``sink(sim_t, epoch_ms, frames, arms)``: a copy of each frame (RGB, height x width x 3
uint8) and the arms' readings. The sink must not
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
from drake_baxter.validation import positive_finite

__all__ = ["ConsoleTap"]


class ConsoleTap(LeafSystem):
    """Inputs ``camera.{name}.rgb`` per camera and ``{side}.ir_range``, ``{side}.force_W``,
    ``{side}.clutch``, ``{side}.gripper`` per arm; no outputs (a publish event feeds ``sink``)."""

    def __init__(self, cameras: dict[str, tuple[int, int]], sides, rate_hz: float, sink):
        super().__init__()
        self._sink, self._sides = sink, list(sides)
        self._cameras = [
            (name, self.DeclareAbstractInputPort(f"camera.{name}.rgb", AbstractValue.Make(ImageRgba8U(width, height))))
            for name, (width, height) in cameras.items()
        ]
        self._arms = {
            side: {
                name: self.DeclareVectorInputPort(f"{side}.{name}", size)
                for name, size in (("ir_range", 1), ("force_W", 3), ("clutch", 1), ("gripper", 1))
            }
            for side in self._sides
        }
        period = 1.0 / positive_finite(rate_hz, "console rate_hz")
        self.DeclarePeriodicPublishEvent(period, 0.0, self._publish)

    def _publish(self, context) -> None:
        frames = [(i, port.Eval(context).data[:, :, :3].copy()) for i, (_, port) in enumerate(self._cameras)]
        arms = {}
        for side, ports in self._arms.items():
            distance = float(ports["ir_range"].Eval(context)[0])  # the status's distance_m: null unless finite
            arms[side] = {
                "distance_m": distance,
                "ir_fraction": ir_bar_fraction(distance),
                "force_W": np.asarray(ports["force_W"].Eval(context), dtype=float).tolist(),
                "clutch": bool(ports["clutch"].Eval(context)[0] > 0.5),
                "gripper": bool(ports["gripper"].Eval(context)[0] > 0.5),
            }
        self._sink(context.get_time(), 1e3 * time.time(), frames, arms)
