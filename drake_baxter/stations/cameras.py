"""Baxter's cameras in the robot station: Drake RgbdSensors on the official camera frames.

Each camera of ``scenario.cameras`` (CameraConfig) is an ``RgbdSensor`` fixed to its frame of our
model (``right_hand_camera`` and ``left_hand_camera`` on the hands, ``head_camera`` on the head,
which turns with the ``head_pan`` joint; tools/make_baxter_models.py places them as the official
description does), rendered by one ``RenderEngineVtk`` (headless: no display, no GPU needed) and
sampled by a ZeroOrderHold at the camera's frame rate, so the scene is rendered once per frame
whoever reads the image. Exported ports, per camera:

- ``camera.{name}.rgb``: ImageRgba8U (height x width), the last frame;
- ``camera.{name}.depth``: ImageDepth32F [m] along the view axis, the last frame (only with
  ``depth: true``: it is a second render per frame).

With ``frame_wanted`` (a live session's gate: a callable), the colour frames are rendered in a process
of their own (stations/camera_process.py, which says why) and held by a RemoteCameras
(systems/remote_cameras.py): a camera's frame is asked for at its frame time only when
``frame_wanted()`` is true (someone will see it) and the process is free, none rendered for nobody, and
this SceneGraph gets no renderer (unless a camera wants depth). Before the first frame the held images
are blank. Without cameras nothing is added: no renderer, no sensor, the station as before. Docs:
docs/cameras.md.
"""

from __future__ import annotations

import math

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    LightParameter,
    MakeRenderEngineVtk,
    RenderCameraCore,
    RenderEngineVtkParams,
    Rgba,
    SceneGraph,
)
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ZeroOrderHold
from pydrake.systems.sensors import CameraInfo, ImageDepth32F, ImageRgba8U, RgbdSensor

from drake_baxter.robot import baxter_spec as spec
from drake_baxter.scenario import CameraConfig
from drake_baxter.stations.camera_process import CameraProcess
from drake_baxter.systems.remote_cameras import RemoteCameras

__all__ = ["RENDERER_NAME", "X_FC", "add_cameras", "camera_info", "fov_y_rad", "renderer_params"]

#: The SceneGraph renderer the cameras share.
RENDERER_NAME = "baxter_vtk"


def renderer_params() -> RenderEngineVtkParams:
    """VTK's renderer with our lights (ours: a room's ceiling light straight down and a dimmer light at
    the camera, so a floor seen at a grazing angle is not black as under the camera's light alone)."""
    return RenderEngineVtkParams(
        lights=[
            LightParameter(
                type="directional",
                frame="world",
                direction=[0.0, 0.0, -1.0],
                intensity=0.8,
                color=Rgba(1.0, 1.0, 1.0, 1.0),
            ),
            LightParameter(
                type="directional",
                frame="camera",
                direction=[0.0, 0.0, 1.0],
                intensity=0.5,
                color=Rgba(1.0, 1.0, 1.0, 1.0),
            ),
        ]
    )


def X_FC(config: CameraConfig) -> RigidTransform:
    """The camera's optical frame C (x right, y down in the image, z along the view: Drake's) in the
    description's camera frame F of the same name: the head's turned half a turn about z (its frame is
    the screen's, x left, y up), then the view tilted ``tilt_rad`` down about the image's x axis."""
    head = config.name == "head_camera"
    default_tilt = spec.HEAD_CAMERA_TILT_RAD if head else 0.0
    tilt = default_tilt if config.tilt_rad is None else config.tilt_rad
    R_FC = RotationMatrix.MakeZRotation(np.pi if head else 0.0) @ RotationMatrix.MakeXRotation(-tilt)
    return RigidTransform(R_FC, np.zeros(3))


def fov_y_rad(fov_x_rad: float, width: int, height: int) -> float:
    """The vertical field of view [rad] of a pinhole camera with square pixels and a centred principal
    point: tan(fov_y / 2) = tan(fov_x / 2) * height / width."""
    return 2.0 * math.atan(math.tan(0.5 * fov_x_rad) * height / width)


def camera_info(config: CameraConfig) -> CameraInfo:
    """The camera's intrinsics (Drake's CameraInfo: focal length fx = fy, principal point at the centre)."""
    return CameraInfo(config.width, config.height, fov_y_rad(config.fov_x_rad, config.width, config.height))


def _sensor(plant: MultibodyPlant, config: CameraConfig) -> RgbdSensor:
    """An RgbdSensor at the plant's frame named ``config.name``, turned to its optical frame (X_FC)."""
    frame = plant.GetFrameByName(config.name)
    parent = plant.GetBodyFrameIdOrThrow(frame.body().index())
    core = RenderCameraCore(
        RENDERER_NAME, camera_info(config), ClippingRange(config.near_m, config.far_m), RigidTransform()
    )
    return RgbdSensor(
        parent,
        frame.GetFixedPoseInBodyFrame() @ X_FC(config),
        ColorRenderCamera(core, False),
        DepthRenderCamera(core, DepthRange(config.near_m, config.far_m)),
    )


def add_cameras(
    builder: DiagramBuilder,
    plant: MultibodyPlant,
    scene_graph: SceneGraph,
    cameras: list[CameraConfig],
    *,
    frame_wanted=None,
    scenario=None,
) -> dict[str, RgbdSensor]:
    """Adds the renderer (once), and per camera its sensor ``camera.{name}`` and frame holds, and exports
    ``camera.{name}.rgb`` (and ``.depth``); returns the sensors by name. No cameras: adds nothing.
    ``frame_wanted``: the colour frames are rendered by a CameraProcess of ``scenario`` (the station's,
    which its plant was built from) and held by ``camera_frames``, a RemoteCameras asking
    ``frame_wanted`` (the depth, a user's request, is rendered here every frame); no sensors are returned
    for them."""
    sensors = {}
    remote = frame_wanted is not None and bool(cameras)
    if remote:
        _add_remote_cameras(builder, plant, cameras, frame_wanted, scenario)
    local = [c for c in cameras if c.depth or not remote]
    if local and not scene_graph.HasRenderer(RENDERER_NAME):
        scene_graph.AddRenderer(RENDERER_NAME, MakeRenderEngineVtk(renderer_params()))
    for config in local:
        name = config.name
        sensor = builder.AddNamedSystem(f"camera.{name}", _sensor(plant, config))
        builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
        period = 1.0 / config.rate_hz
        images = [] if remote else [("rgb", sensor.color_image_output_port(), ImageRgba8U(config.width, config.height))]
        if config.depth:
            images.append(("depth", sensor.depth_image_32F_output_port(), ImageDepth32F(config.width, config.height)))
        for kind, port, blank in images:
            hold = builder.AddNamedSystem(
                f"camera.{name}.{kind}_frame", ZeroOrderHold(period, AbstractValue.Make(blank))
            )
            builder.Connect(port, hold.get_input_port(0))
            builder.ExportOutput(hold.get_output_port(0), f"camera.{name}.{kind}")
        if not remote:
            sensors[name] = sensor
    return sensors


def _add_remote_cameras(builder, plant, cameras, frame_wanted, scenario) -> None:
    """The colour frames of ``cameras`` from a CameraProcess, held by a RemoteCameras."""
    if scenario is None:
        raise ValueError("add_cameras: a gated camera is rendered from the scenario; pass scenario=")
    renderer = CameraProcess(scenario, plant.GetPositionNames())
    frames = builder.AddNamedSystem(
        "camera_frames",
        RemoteCameras(
            [(c.name, c.width, c.height, c.rate_hz) for c in cameras],
            plant.num_positions(),
            plant.num_velocities(),
            renderer,
            frame_wanted,
        ),
    )
    frames.renderer = renderer  # the session's handle on it (closed with the station, or by close())
    builder.Connect(plant.get_state_output_port(), frames.GetInputPort("state"))
    for c in cameras:
        builder.ExportOutput(frames.GetOutputPort(f"camera.{c.name}.rgb"), f"camera.{c.name}.rgb")
        builder.ExportOutput(frames.GetOutputPort(f"camera.{c.name}.rendered"), f"camera.{c.name}.rendered")
