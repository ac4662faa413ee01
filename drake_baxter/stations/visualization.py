"""Meshcat view of a teleoperation run: the robot and obstacles, each arm's target pose and force arrow,
and Baxter's own safety (the closest self-collision pair, the held arms)."""

from __future__ import annotations

import numpy as np
from pydrake.common.eigen_geometry import Quaternion
from pydrake.common.value import AbstractValue
from pydrake.geometry import Box, Cylinder, Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Rgba, Role, Sphere
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import LeafSystem

__all__ = ["KinectBoxesOverlay", "SafetyOverlay", "TeleopOverlay", "add_meshcat_visualization", "add_safety_overlay"]

#: Length of the drawn force arrow per newton [m/N].
_ARROW_M_PER_N = 0.05
_AXIS_LENGTH_M = 0.08


def _pose(vector7: np.ndarray) -> RigidTransform:
    quaternion = vector7[3:]
    return RigidTransform(Quaternion(quaternion / np.linalg.norm(quaternion)), vector7[:3])


class TeleopOverlay(LeafSystem):
    """Draws, per arm, the planner's target pose (a triad) and the feedback force (an arrow), at 30 Hz.

    .. pydrake_system::

        name: TeleopOverlay
        input_ports:
        - {side}.target_pose
        - {side}.ee_pose
        - {side}.force_W
    """

    def __init__(self, meshcat: Meshcat, sides, publish_period: float = 1.0 / 30.0):
        super().__init__()
        self._meshcat = meshcat
        self._ports = {}
        for side in sides:
            self._ports[side] = (
                self.DeclareVectorInputPort(f"{side}.target_pose", 7),
                self.DeclareVectorInputPort(f"{side}.ee_pose", 7),
                self.DeclareVectorInputPort(f"{side}.force_W", 3),
            )
            # Cylinders run along their z axis; each is turned onto its triad axis once (Meshcat keeps it).
            rotations = (
                RotationMatrix.MakeYRotation(np.pi / 2),
                RotationMatrix.MakeXRotation(-np.pi / 2),
                RotationMatrix(),
            )
            for axis, (color, R) in enumerate(zip((Rgba(1, 0, 0, 1), Rgba(0, 1, 0, 1), Rgba(0, 0, 1, 1)), rotations)):
                path = f"/teleop/{side}/target/axis{axis}"
                meshcat.SetObject(path, Cylinder(0.004, _AXIS_LENGTH_M), color)
                meshcat.SetTransform(path, RigidTransform(R, np.eye(3)[axis] * _AXIS_LENGTH_M / 2))
            meshcat.SetObject(f"/teleop/{side}/target/origin", Sphere(0.01), Rgba(1, 0.8, 0, 0.8))
        self.DeclarePeriodicPublishEvent(publish_period, 0.0, self._draw)
        self.DeclareForcedPublishEvent(self._draw)

    def _draw(self, context):
        for side, (target_port, ee_port, force_port) in self._ports.items():
            X_WT = _pose(target_port.Eval(context))
            self._meshcat.SetTransform(f"/teleop/{side}/target", X_WT)
            p_WE = ee_port.Eval(context)[:3]
            force = force_port.Eval(context)
            tip = p_WE + _ARROW_M_PER_N * force
            self._meshcat.SetLine(f"/teleop/{side}/force", np.column_stack([p_WE, tip]), 6.0, Rgba(1.0, 0.2, 0.8, 1.0))


class KinectBoxesOverlay(LeafSystem):
    """Draws the Kinect's estimated boxes (translucent green, under ``/kinect/boxes``) beside the real objects,
    at 10 Hz; a box no longer estimated is deleted.

    .. pydrake_system::

        name: KinectBoxesOverlay
        input_ports:
        - boxes
    """

    def __init__(self, meshcat: Meshcat, publish_period: float = 0.1):
        super().__init__()
        self._meshcat = meshcat
        self._boxes = self.DeclareAbstractInputPort("boxes", AbstractValue.Make(()))
        self.DeclarePeriodicPublishEvent(publish_period, 0.0, self._draw)
        self.DeclareForcedPublishEvent(self._draw)

    def _draw(self, context):
        boxes = self._boxes.Eval(context)
        self._meshcat.Delete("/kinect/boxes")
        for box in boxes:
            path = f"/kinect/boxes/{box.name}"
            self._meshcat.SetObject(path, Box(*(2.0 * np.asarray(box.half_extents))), Rgba(0.1, 0.9, 0.3, 0.35))
            self._meshcat.SetTransform(path, box.X_WB)


class SafetyOverlay(LeafSystem):
    """Baxter's own safety in Meshcat, at 30 Hz: when two checked robot links come within
    ``show_within_m``, the segment between their closest points (``/safety/closest``, red inside
    ``margin_m``, orange outside); each arm held by the self-collision avoidance gets a translucent
    red ball at its tool (``/safety/{side}/held``), an arm stopped by contact safety a magenta one
    (``/safety/{side}/impact``). Hidden otherwise.

    .. pydrake_system::

        name: SafetyOverlay
        input_ports:
        - closest_pair
        - {side}.X_WTool
        - {side}.avoidance_state
        - {side}.collision_detection_state
    """

    def __init__(
        self, meshcat: Meshcat, sides, *, margin_m: float, show_within_m: float, publish_period: float = 1.0 / 30.0
    ):
        super().__init__()
        self._meshcat, self._margin, self._show_within = meshcat, float(margin_m), float(show_within_m)
        self._closest = self.DeclareVectorInputPort("closest_pair", 7)
        self._shown: dict[str, bool] = {}  # each path's visibility as last sent (Meshcat keeps it)
        self._ports = {
            side: (
                self.DeclareVectorInputPort(f"{side}.X_WTool", 7),
                self.DeclareVectorInputPort(f"{side}.avoidance_state", 5),
                self.DeclareVectorInputPort(f"{side}.collision_detection_state", 4),
            )
            for side in sides
        }
        for side in sides:
            meshcat.SetObject(f"/safety/{side}/held", Sphere(0.1), Rgba(1.0, 0.1, 0.1, 0.35))
            meshcat.SetObject(f"/safety/{side}/impact", Sphere(0.12), Rgba(1.0, 0.0, 1.0, 0.35))
        self.DeclarePeriodicPublishEvent(publish_period, 0.0, self._draw)
        self.DeclareForcedPublishEvent(self._draw)

    def _draw(self, context):
        meshcat = self._meshcat
        if self._closest.HasValue(context):
            closest = self._closest.Eval(context)
            near = closest[0] < self._show_within
            if near:
                color = Rgba(1.0, 0.0, 0.0, 1.0) if closest[0] < self._margin else Rgba(1.0, 0.6, 0.0, 1.0)
                meshcat.SetLine("/safety/closest", np.column_stack([closest[1:4], closest[4:7]]), 8.0, color)
            self._show("/safety/closest", bool(near))
        for side, (tool, avoidance, detection) in self._ports.items():
            X_WT = None
            for name, on in (("held", avoidance.Eval(context)[0] > 0.5), ("impact", detection.Eval(context)[0] > 0.5)):
                if on:  # a hidden ball's pose does not show: sent while it is visible
                    X_WT = _pose(tool.Eval(context)) if X_WT is None else X_WT
                    meshcat.SetTransform(f"/safety/{side}/{name}", X_WT)
                self._show(f"/safety/{side}/{name}", bool(on))

    def _show(self, path: str, visible: bool) -> None:
        """Sets ``path``'s visibility, sending it only when it changes."""
        if self._shown.get(path) != visible:
            self._meshcat.SetProperty(path, "visible", visible)
            self._shown[path] = visible


def add_safety_overlay(builder, meshcat: Meshcat, robot, sides, safety) -> SafetyOverlay:
    """The SafetyOverlay on the RobotStation ``robot``'s ports (``safety``: the scenario's SafetyConfig)."""
    overlay = builder.AddNamedSystem(
        "meshcat_safety",
        SafetyOverlay(meshcat, sides, margin_m=safety.margin_m, show_within_m=safety.margin_m + safety.influence_m),
    )
    if robot.HasOutputPort("self_collision.closest_pair"):
        builder.Connect(robot.GetOutputPort("self_collision.closest_pair"), overlay.GetInputPort("closest_pair"))
    for side in sides:
        for name in ("X_WTool", "avoidance_state", "collision_detection_state"):
            builder.Connect(robot.GetOutputPort(f"{side}.{name}"), overlay.GetInputPort(f"{side}.{name}"))
    return overlay


def add_meshcat_visualization(
    builder, meshcat: Meshcat, stations: dict, sides, *, publish_period_s: float | None = None, safety=None
) -> None:
    """Adds the illustration and proximity views of the robot station's scene and the
    teleoperation overlay (operator's target, robot's tool pose and force). ``publish_period_s``:
    the illustration's (default Drake's 1/64 s); the hidden proximity view goes at a third of its rate.
    ``safety``: the scenario's SafetyConfig, for the SafetyOverlay (None: no overlay)."""
    query = stations["robot"].GetOutputPort("query_object")
    illustration = MeshcatVisualizerParams(role=Role.kIllustration, prefix="visual")
    proximity = MeshcatVisualizerParams(role=Role.kProximity, prefix="collision", visible_by_default=False)
    if publish_period_s is not None:
        illustration.publish_period, proximity.publish_period = publish_period_s, 3 * publish_period_s
    MeshcatVisualizer.AddToBuilder(builder, query, meshcat, illustration)
    MeshcatVisualizer.AddToBuilder(builder, query, meshcat, proximity)
    overlay = builder.AddNamedSystem("meshcat_overlay", TeleopOverlay(meshcat, sides))
    for side in sides:
        builder.Connect(
            stations["operator"].GetOutputPort(f"{side}.target_pose"), overlay.GetInputPort(f"{side}.target_pose")
        )
        builder.Connect(stations["robot"].GetOutputPort(f"{side}.X_WTool"), overlay.GetInputPort(f"{side}.ee_pose"))
        builder.Connect(stations["robot"].GetOutputPort(f"{side}.force_W"), overlay.GetInputPort(f"{side}.force_W"))
    if safety is not None and sides and stations["robot"].HasOutputPort(f"{sides[0]}.collision_detection_state"):
        add_safety_overlay(builder, meshcat, stations["robot"], sides, safety)
    if stations["robot"].HasOutputPort("kinect.boxes"):  # the Kinect's estimate beside the real objects
        kinect = builder.AddNamedSystem("meshcat_kinect_boxes", KinectBoxesOverlay(meshcat))
        builder.Connect(stations["robot"].GetOutputPort("kinect.boxes"), kinect.GetInputPort("boxes"))
