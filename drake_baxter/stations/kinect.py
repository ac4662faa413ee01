"""The world-mounted Kinect and the object pose estimator, added to the robot station's diagram.

An RgbdSensor (640 x 480, square pixels of the Kinect's 57 degree horizontal field, its own
RenderEngineVtk named "kinect") at the scenario's ``kinect.X_WK``; KinectDepth turns its ideal depth into
the Kinect's (rendering only the frames the estimator reads, when its rate divides the Kinect's 30 Hz); Drake's
DepthImageToPointCloud makes the world-frame cloud; the ObjectPoseEstimator reads it
with both arms' measured joint angles and offers ``kinect.boxes``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.geometry import (
    ClippingRange,
    ColorRenderCamera,
    DepthRange,
    DepthRenderCamera,
    MakeRenderEngineVtk,
    RenderCameraCore,
    RenderEngineVtkParams,
)
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.perception import BaseField, DepthImageToPointCloud
from pydrake.systems.framework import DiagramBuilder, OutputPort
from pydrake.systems.primitives import ConstantValueSource, MatrixGain
from pydrake.systems.sensors import CameraInfo, PixelType, RgbdSensor

from drake_baxter.perception.kinect_model import (
    KINECT_FRAME_RATE_HZ,
    KINECT_HEIGHT,
    KINECT_WIDTH,
    KinectModel,
    focal_length_px,
)
from drake_baxter.perception.object_pose import EstimatorSettings
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.systems.kinect_depth import KinectDepth
from drake_baxter.systems.object_pose_estimator import ObjectPoseEstimator

__all__ = [
    "KINECT_RENDERER",
    "KinectParts",
    "add_kinect",
    "frames_per_estimate",
    "kinect_camera_info",
    "kinect_model",
    "kinect_pose",
]

#: The Kinect's renderer's name in SceneGraph (its own, beside any other camera's).
KINECT_RENDERER = "kinect"
#: What the renderer sees [m]: nearer and farther than the Kinect's range (KinectDepth cuts to it).
_CLIPPING_M = (0.1, 12.0)


@dataclass(frozen=True)
class KinectParts:
    """The systems :func:`add_kinect` added, and its ``boxes`` output."""

    sensor: RgbdSensor
    depth: KinectDepth
    cloud: DepthImageToPointCloud
    estimator: ObjectPoseEstimator

    @property
    def boxes(self) -> OutputPort:
        return self.estimator.GetOutputPort("boxes")


def kinect_camera_info() -> CameraInfo:
    """640 x 480, f = 589.4 px (the 57 degree horizontal field), the principal point at the centre."""
    f = focal_length_px()
    return CameraInfo(KINECT_WIDTH, KINECT_HEIGHT, f, f, (KINECT_WIDTH - 1) / 2.0, (KINECT_HEIGHT - 1) / 2.0)


def kinect_model(config) -> KinectModel:
    """The error model of a scenario's KinectConfig."""
    return KinectModel(
        sigma_disparity=config.sigma_disparity,
        min_depth_m=config.min_depth_m,
        max_depth_m=config.max_depth_m,
        edge_width_px=config.edge_width_px,
        dark_luminance=config.dark_luminance,
    )


def kinect_pose(config) -> RigidTransform:
    """X_WK of a scenario's KinectConfig."""
    return RigidTransform(
        RollPitchYaw(np.asarray(config.X_WK.rpy, dtype=float)), np.asarray(config.X_WK.xyz, dtype=float)
    )


def frames_per_estimate(estimator_rate_hz: float) -> int:
    """How many Kinect frame periods lie between two estimator frames, when whole (3 at 10 Hz): the Kinect
    then renders only the frames the estimator reads (KinectDepth's ``read_every``); 1 otherwise."""
    ratio = KINECT_FRAME_RATE_HZ / estimator_rate_hz
    return int(round(ratio)) if abs(ratio - round(ratio)) < 1e-9 else 1


def add_kinect(builder: DiagramBuilder, plant, scene_graph, instances, scenario) -> KinectParts:
    """Adds the Kinect chain (see the module docstring) for ``scenario.kinect`` to ``builder``, whose
    ``plant`` (finalized) and ``scene_graph`` hold the robot (``instances``) and the scene."""
    config = scenario.kinect
    scene_graph.AddRenderer(KINECT_RENDERER, MakeRenderEngineVtk(RenderEngineVtkParams()))
    X_WK = kinect_pose(config)
    core = RenderCameraCore(KINECT_RENDERER, kinect_camera_info(), ClippingRange(*_CLIPPING_M), RigidTransform())
    sensor = builder.AddNamedSystem(
        "kinect.sensor",
        RgbdSensor(
            scene_graph.world_frame_id(),
            X_WK,
            ColorRenderCamera(core, False),
            DepthRenderCamera(core, DepthRange(*_CLIPPING_M)),
        ),
    )
    builder.Connect(scene_graph.get_query_output_port(), sensor.query_object_input_port())
    depth = builder.AddNamedSystem(
        "kinect.depth",
        KinectDepth(
            KINECT_WIDTH,
            KINECT_HEIGHT,
            kinect_model(config),
            seed=scenario.random_seed,
            latency_frames=config.latency_frames,
            read_every=frames_per_estimate(config.estimator_rate_hz),
        ),
    )
    builder.Connect(sensor.depth_image_32F_output_port(), depth.GetInputPort("depth_image_ideal"))
    if config.dark_luminance > 0:  # the colour image only for the dark surfaces: it is a second render
        builder.Connect(sensor.color_image_output_port(), depth.GetInputPort("color_image"))
    cloud = builder.AddNamedSystem(
        "kinect.point_cloud", DepthImageToPointCloud(kinect_camera_info(), PixelType.kDepth32F, 1.0, BaseField.kXYZs)
    )
    builder.Connect(depth.GetOutputPort("depth_image"), cloud.depth_image_input_port())
    pose = builder.AddNamedSystem("kinect.X_WK", ConstantValueSource(AbstractValue.Make(X_WK)))
    builder.Connect(pose.get_output_port(), cloud.camera_pose_input_port())
    estimator = builder.AddNamedSystem(
        "kinect.estimator",
        ObjectPoseEstimator(EstimatorSettings(), rate_hz=config.estimator_rate_hz, seed=scenario.random_seed),
    )
    builder.Connect(cloud.point_cloud_output_port(), estimator.GetInputPort("point_cloud"))
    for side in spec.SIDES:  # the measured joint angles: q of the arm's state
        measured = builder.AddNamedSystem(f"kinect.{side}_q", MatrixGain(np.hstack([np.eye(7), np.zeros((7, 7))])))
        builder.Connect(plant.get_state_output_port(instances.arms[side]), measured.get_input_port())
        builder.Connect(measured.get_output_port(), estimator.GetInputPort(f"{side}.q"))
    return KinectParts(sensor=sensor, depth=depth, cloud=cloud, estimator=estimator)
