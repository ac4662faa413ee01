"""What the operator sees in Meshcat during a live run, beside the robot, its targets and forces.

- Each live device's virtual stylus: the Omni's 160 x 120 x 70 mm workspace box and the tip, drawn
  behind the robot in the device frame's orientation (``omni.rpy_BD``); the tip is green while the
  clutch is engaged, grey while it is released.
- Each arm's wrist IR range sensor reading (``{side}.ir_range``: a ray along the gripper's approach
  axis, numerics/ir_range.py) as the thesis's IR range bar (5.4: "as the obstacles get closer to the
  end-effector, the bar raises"), over the sensor's range of 0.4 m. A station without the sensor
  shows the collision feedback's nearest distance instead.
- A status line per arm (clutch, gripper, distance) and one for the run (the achieved real-time
  rate, and a warning when it does not keep up) as labels in the control panel. Meshcat's own
  real-time-rate plot shows the rate too.

Updated by the live loop between slices (about 20 Hz), from the stations' output ports and the
devices' last readings; the status labels change at most twice a second.
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.geometry import Box, Cylinder, Rgba, Sphere
from pydrake.math import RigidTransform, RotationMatrix

from drake_baxter.devices.stylus import OMNI_WORKSPACE_HALF_EXTENTS_M
from drake_baxter.numerics.ir_range import IR_MAX_RANGE_M

__all__ = ["IR_RANGE_M", "OPERATOR_VIEW", "LiveDisplay", "ir_bar_fraction", "ir_text"]

#: Baxter's wrist IR range sensor reads up to 0.4 m (numerics/ir_range.py says where from).
IR_RANGE_M = IR_MAX_RANGE_M
_BAR_HEIGHT_M = 0.3
#: Where the devices are drawn: behind the robot, one per operator hand [m, base frame].
_DEVICE_ORIGINS = {1: [np.array([-0.55, 0.0, 0.3])], 2: [np.array([-0.55, 0.22, 0.3]), np.array([-0.55, -0.22, 0.3])]}
_ENGAGED, _RELEASED = Rgba(0.1, 0.8, 0.2, 1.0), Rgba(0.6, 0.6, 0.6, 1.0)
_STATUS_PERIOD_S = 0.5


def ir_bar_fraction(distance_m: float) -> float:
    """Height of the IR bar as a fraction of full: 1 at contact or nearer than the sensor's minimum
    (-inf), 0 at or beyond its range (+inf: no return) or for NaN."""
    if distance_m == -np.inf:
        return 1.0
    if not np.isfinite(distance_m):
        return 0.0
    return float(np.clip(1.0 - distance_m / IR_RANGE_M, 0.0, 1.0))


def ir_text(distance_m: float) -> str:
    """The IR reading as the status line shows it: centimetres, "none" (no return) or "too close"."""
    if distance_m == -np.inf:
        return "too close"
    return f"{100 * distance_m:.0f} cm" if np.isfinite(distance_m) else "none"


#: The operator's own view in Meshcat (camera position, target) [m]: from behind and above the robot, as the
#: device axes are mapped.
OPERATOR_VIEW = (np.array([-1.45, -0.35, 0.85]), np.array([0.35, 0.0, -0.05]))


class LiveDisplay:
    """Draws the live run's operator display into ``meshcat`` (see the module docstring)."""

    def __init__(self, meshcat, handles, devices=()):
        self._meshcat, self._handles, self._devices = meshcat, handles, list(devices)
        meshcat.SetCameraPose(*OPERATOR_VIEW)
        self._sides = [arm.side for arm in handles.scenario.arms]
        R_BD = RotationMatrix(handles.scenario.omni.R_BD())
        origins = _DEVICE_ORIGINS[min(len(self._devices), 2)] if self._devices else []
        self._X_BD = [RigidTransform(R_BD, origin) for origin in origins]
        for i, X_BD in enumerate(self._X_BD):
            meshcat.SetObject(
                f"/operator/device{i}/workspace", Box(*(2 * OMNI_WORKSPACE_HALF_EXTENTS_M)), Rgba(0.3, 0.5, 0.9, 0.15)
            )
            meshcat.SetTransform(f"/operator/device{i}", X_BD)
            meshcat.SetObject(f"/operator/device{i}/tip", Sphere(0.008), _RELEASED)
            meshcat.SetObject(f"/operator/device{i}/tip/pen", Cylinder(0.003, 0.08), _RELEASED)
            meshcat.SetTransform(f"/operator/device{i}/tip/pen", RigidTransform([0.0, 0.0, 0.04]))
        for i, side in enumerate(self._sides):
            y = 0.45 if side == "left" else -0.45
            meshcat.SetTransform(f"/operator/ir/{side}", RigidTransform([-0.55, y, 0.15]))
            meshcat.SetObject(f"/operator/ir/{side}/frame", Box(0.02, 0.02, _BAR_HEIGHT_M), Rgba(0.2, 0.2, 0.2, 0.2))
            meshcat.SetTransform(f"/operator/ir/{side}/frame", RigidTransform([0.0, 0.0, _BAR_HEIGHT_M / 2]))
            # A unit-height bar, scaled to the reading (cheaper than sending new geometry 20 times a second).
            meshcat.SetObject(f"/operator/ir/{side}/bar", Box(0.03, 0.03, 1.0), Rgba(0.0, 1.0, 0.1, 0.9))
        self._status: dict[str, str] = {}
        self._status_due = 0.0
        self._clutch_drawn: list[bool | None] = [None] * len(self._X_BD)

    def _arm_state(self, context, side: str) -> tuple[float, bool, bool]:
        operator, robot = self._handles.stations["operator"], self._handles.stations["robot"]
        operator_context, robot_context = operator.GetMyContextFromRoot(context), robot.GetMyContextFromRoot(context)
        signal = "ir_range" if robot.HasOutputPort(f"{side}.ir_range") else "distance"
        distance = float(robot.GetOutputPort(f"{side}.{signal}").Eval(robot_context)[0])
        clutch = operator.GetOutputPort(f"{side}.clutch").Eval(operator_context)[0] > 0.5
        gripper = operator.GetOutputPort(f"{side}.gripper").Eval(operator_context)[0] > 0.5
        return distance, clutch, gripper

    def update(self, context, realtime_rate: float, behind: bool = False) -> None:
        for i, device in enumerate(self._devices[: len(self._X_BD)]):
            p, R = device.pose
            self._meshcat.SetTransform(f"/operator/device{i}/tip", RigidTransform(RotationMatrix(R), p))
            engaged = device.clutch
            if engaged != self._clutch_drawn[i]:
                color = _ENGAGED if engaged else _RELEASED
                self._meshcat.SetObject(f"/operator/device{i}/tip", Sphere(0.008), color)
                self._meshcat.SetObject(f"/operator/device{i}/tip/pen", Cylinder(0.003, 0.08), color)
                self._clutch_drawn[i] = engaged
        lines = {}
        for side in self._sides:
            distance, clutch, gripper = self._arm_state(context, side)
            fraction = ir_bar_fraction(distance)
            height = max(fraction * _BAR_HEIGHT_M, 1e-3)
            self._meshcat.SetTransform(f"/operator/ir/{side}/bar", RigidTransform([0.0, 0.0, height / 2]))
            self._meshcat.SetProperty(f"/operator/ir/{side}/bar/<object>", "scale", [1.0, 1.0, height])
            self._meshcat.SetProperty(
                f"/operator/ir/{side}/bar/<object>", "color", [fraction, 1.0 - fraction, 0.1, 0.9]
            )
            lines[side] = (
                f"{side}: clutch {'ON' if clutch else 'off'}, gripper {'shut' if gripper else 'open'}, "
                f"IR {ir_text(distance)}"
            )
        lines["rate"] = f"real-time rate {realtime_rate:.2f}" + (" - NOT KEEPING UP" if behind else "")
        self._last_lines = lines
        now = time.monotonic()
        if now >= self._status_due:
            self._status_due = now + _STATUS_PERIOD_S
            self._show(lines)

    def _show(self, lines: dict[str, str]) -> None:
        for key, text in lines.items():
            if self._status.get(key) == text:
                continue
            if key in self._status:
                self._meshcat.DeleteButton(self._status[key])
            self._meshcat.AddButton(text)
            self._status[key] = text

    def status_text(self) -> str:
        lines = getattr(self, "_last_lines", {})
        return "".join(f"; {text}" for key, text in lines.items() if key != "rate")
