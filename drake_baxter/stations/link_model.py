"""The operator's 3D model over the two-process link: Baxter in a Meshcat of the operator's own, posed by
what the link carries.

The arms stand at the joint angles of the feedback frames (the robot's measured angles, as the
thesis's monitor showed the live Baxter model), the fingers as the operator commands them, the head at
the pan of the newest camera view; the scene's fixed parts (its welded models, the scenario's
obstacle boxes) where the operator's scenario puts them. What the link does not carry is not drawn:
the free objects (a carried bottle). The overlay is the one-process
console's: each arm's planner target (a triad) and the force that came back (an arrow at the tool of
the measured angles).
"""

from __future__ import annotations

import copy

from pydrake.geometry import MeshcatVisualizer, MeshcatVisualizerParams, Role, SceneGraph
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.rendering import MultibodyPositionToGeometryPose

from drake_baxter.robot.model import READY_POSE, add_baxter
from drake_baxter.robot.plant import add_obstacles
from drake_baxter.robot.scene import add_scene
from drake_baxter.scenario import Scenario, oriented_boxes
from drake_baxter.stations.live_display import OPERATOR_VIEW
from drake_baxter.stations.visualization import TeleopOverlay
from drake_baxter.systems.arm_kinematics import ArmForwardKinematics
from drake_baxter.systems.linked_positions import LinkedRobotPositions

__all__ = ["LINK_MODEL_NOTE", "MODEL_PUBLISH_PERIOD_S", "add_linked_model"]

#: What the page says under the model.
LINK_MODEL_NOTE = (
    "the arms at the angles that came back over the link, the fingers as commanded; "
    "the free objects are not on the link"
)

#: The model's publish period [s] (ours: the overlay's 30 Hz; the page's view is no faster in software).
MODEL_PUBLISH_PERIOD_S = 1.0 / 30.0


def _fixed_scene(scenario: Scenario):
    """The scenario's scene without its free objects (their motion is not on the link)."""
    scene = copy.deepcopy(scenario.scene)
    scene.objects = []
    return scene


def add_linked_model(builder, meshcat, scenario: Scenario, operator, end, head_pan_port) -> LinkedRobotPositions:
    """Adds the model to ``builder``: a plant that is never simulated (it only turns positions into
    geometry poses), its SceneGraph, a MeshcatVisualizer on ``meshcat`` and the overlay, fed from the
    ``operator`` station (``{side}.gripper``, ``{side}.target_pose``), its link ``end``
    (``{side}.q_measured``, ``{side}.force_W``) and ``head_pan_port`` (1, [rad], NaN until known).
    Returns the positions system."""
    sides = [arm.side for arm in scenario.arms]
    scene_graph = builder.AddNamedSystem("link_model.scene_graph", SceneGraph())
    plant = MultibodyPlant(time_step=scenario.plant.time_step)
    plant.set_name("link_model.plant")
    plant.RegisterAsSourceForSceneGraph(scene_graph)
    add_baxter(plant, grippers=True)
    add_obstacles(plant, oriented_boxes(scenario))
    add_scene(plant, _fixed_scene(scenario), "scenario field scene")
    plant.Finalize()
    rest = {side: READY_POSE[side] for side in READY_POSE if side not in sides}  # as the robot holds them
    positions = builder.AddNamedSystem("link_model.positions", LinkedRobotPositions(plant, sides, rest))
    to_pose = builder.AddNamedSystem("link_model.to_pose", MultibodyPositionToGeometryPose(plant))
    builder.Connect(positions.GetOutputPort("positions"), to_pose.get_input_port())
    builder.Connect(to_pose.get_output_port(), scene_graph.get_source_pose_port(plant.get_source_id()))
    builder.Connect(head_pan_port, positions.GetInputPort("head.pan"))
    meshcat.SetCameraPose(*OPERATOR_VIEW)  # the one-process console's view
    params = MeshcatVisualizerParams(role=Role.kIllustration, prefix="visual", publish_period=MODEL_PUBLISH_PERIOD_S)
    MeshcatVisualizer.AddToBuilder(builder, scene_graph.get_query_output_port(), meshcat, params)
    overlay = builder.AddNamedSystem("link_model.overlay", TeleopOverlay(meshcat, sides, MODEL_PUBLISH_PERIOD_S))
    for side in sides:
        q_measured = end.GetOutputPort(f"{side}.q_measured")
        builder.Connect(q_measured, positions.GetInputPort(f"{side}.q_measured"))
        builder.Connect(operator.GetOutputPort(f"{side}.gripper"), positions.GetInputPort(f"{side}.gripper"))
        tool = builder.AddNamedSystem(f"link_model.{side}.fk", ArmForwardKinematics(side, scenario.planner.tool))
        builder.Connect(q_measured, tool.GetInputPort("q"))
        builder.Connect(tool.GetOutputPort("X_WTool"), overlay.GetInputPort(f"{side}.ee_pose"))
        builder.Connect(operator.GetOutputPort(f"{side}.target_pose"), overlay.GetInputPort(f"{side}.target_pose"))
        builder.Connect(end.GetOutputPort(f"{side}.force_W"), overlay.GetInputPort(f"{side}.force_W"))
    return positions
