"""RobotStation: Baxter's side of the network, as one Drake Diagram.

The MultibodyPlant (our Baxter, the obstacle boxes and the task scene of robot/scene.py) with
its SceneGraph, and per driven arm the robot-side programs of the thesis (5.2): the
SafetySaturation guard on the command stream, forward kinematics of the measured angles and the
collision-feedback estimator (``collision.estimator``: the sphere-box one, or the
SceneGraphFeedbackEstimator on the scene's geometry), and each arm's electric gripper with its
servo (GripperServo). With a scene, a ContactRecorder (``contact_recorder``) records collisions.
An arm the scenario does not drive holds its ready pose and its gripper open; the head pan
follows its HeadPanServo (holding at 0 until commanded).

Ports, per driven arm (``{side}`` is "right" or "left"):

- inputs ``{side}.q_command`` (7) [rad], the command as it arrives,
  ``{side}.command_age`` (1) [s], how old it is (the guard holds past the timeout), and
  ``{side}.gripper`` (1), the gripper command as it arrives, 0 open .. 1 closed (unconnected:
  the gripper holds, open from the start);
- outputs ``{side}.q_measured`` (7) [rad] (the plant's, or with ``robot.joint_sensing`` through the
  JointAngleSensor), ``{side}.state`` (14, q and v: the plant's own),
  ``{side}.X_WTool`` (7, [p; quaternion wxyz] of the tool), ``{side}.force_W`` (3) [N],
  ``{side}.distance`` (1) [m], ``{side}.ir_range`` (1) [m], the wrist IR range sensor's reading
  (WristRangeSensor: a ray, +inf with no return), ``{side}.contact`` (1), ``{side}.collision_feedback`` (5: the
  three stacked, as the feedback packet carries them), ``{side}.desired_state`` (14, what
  the plant is sent), ``{side}.safety_rejected`` and ``{side}.timed_out`` (1 each),
  ``{side}.gripper_state`` (4: the fingers' [q_l, q_r, v_l, v_r], m and m/s) and
  ``{side}.gripper_desired_state`` (4, what the fingers' PD is sent), ``{side}.effort`` (7, the
  arm's joint torques: the plant's net actuation output) [N m] and ``{side}.contact_torque`` (7,
  the plant's generalized contact forces on the arm's joints) [N m];
- input ``head.pan_command`` (2: target [rad], speed_ratio [0, 1]; unconnected: the head holds) and
  output ``head.pan_state`` (2: pan [rad], is_turning), of the HeadPanServo on head_pan;
- outputs ``query_object`` (SceneGraph's, for visualizers) and ``body_poses`` (the plant's, for a simulated
  operator).
- with ``scenario.cameras``, outputs ``camera.{name}.rgb`` (and ``.depth``): stations/cameras.py.

Built alone from its part of the scenario (the robot, plant, scene, collision and arms),
it can be driven by anything at these ports: the NetworkLink, a test, a bridge. Building it checks
the scene's start on its plant (robot.scene.check_scene_at_start): the one plant a run builds.
"""

from __future__ import annotations

import numpy as np
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import Diagram, DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource, MatrixGain

from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import READY_POSE, BaxterInstances, start_poses
from drake_baxter.robot.plant import build_robot_plant
from drake_baxter.robot.scene import SceneInstances, check_obstacles_at_start, check_scene_at_start
from drake_baxter.scenario import Scenario, oriented_boxes
from drake_baxter.stations.cameras import add_cameras
from drake_baxter.stations.kinect import add_kinect
from drake_baxter.stations.robot_safety import add_robot_safety
from drake_baxter.stations.timing import TimingPlan, plan_timing
from drake_baxter.systems.arm_kinematics import ArmForwardKinematics
from drake_baxter.systems.collision_feedback import CollisionFeedbackEstimator
from drake_baxter.systems.gripper_servo import GripperServo, finger_desired_state
from drake_baxter.systems.head_pan import HeadPanServo
from drake_baxter.systems.ir_range_sensor import WristRangeSensor, ray_shapes
from drake_baxter.systems.joint_angle_sensor import JointAngleSensor
from drake_baxter.systems.safety_saturation import SafetySaturation
from drake_baxter.systems.scene_feedback import ContactRecorder, SceneGraphFeedbackEstimator, body_roles

__all__ = ["add_head_pan", "add_robot_plant", "held_robot_station", "make_robot_station"]

#: How the scene's errors are named: as the scenario's fields, as validate() names the others.
_SCENE_FIELD = "scenario field scene"


def add_robot_plant(builder: DiagramBuilder, scenario: Scenario, hold_head: bool = True):
    """The finalized plant (robot.plant.build_robot_plant of the scenario's parts) and a hold for every
    desired-state input the teleoperation does not drive (the head's too, unless ``hold_head`` is False).
    Returns (plant, scene_graph, instances, scene instances)."""
    plant, scene_graph, instances, scene = build_robot_plant(
        builder,
        scenario.plant,
        servo_bandwidth_rad_s=scenario.robot.servo_bandwidth_rad_s,
        boxes=oriented_boxes(scenario),
        scene=scenario.scene,
        scene_where=_SCENE_FIELD,
    )
    if hold_head:
        head_hold = builder.AddNamedSystem("head_hold", ConstantVectorSource(np.zeros(2)))
        builder.Connect(head_hold.get_output_port(), plant.get_desired_state_input_port(instances.torso))
    driven = {arm.side for arm in scenario.arms}
    for side in spec.SIDES:
        if side not in driven:
            hold = builder.AddNamedSystem(
                f"{side}.hold", ConstantVectorSource(np.concatenate([READY_POSE[side], np.zeros(7)]))
            )
            builder.Connect(hold.get_output_port(), plant.get_desired_state_input_port(instances.arms[side]))
            gripper_hold = builder.AddNamedSystem(
                f"{side}.gripper_hold", ConstantVectorSource(finger_desired_state(0.0, 0.0))
            )
            builder.Connect(
                gripper_hold.get_output_port(), plant.get_desired_state_input_port(instances.grippers[side])
            )
    return plant, scene_graph, instances, scene


def _ignored_by_scene_feedback(plant: MultibodyPlant, instances: BaxterInstances, scene: SceneInstances) -> list:
    """The geometries that are no obstacle to the scene_graph estimator: the robot's and the targets'."""
    owners = [*instances.all(), *(scene.objects[name] for name in scene.targets)]
    bodies = [plant.get_body(index) for instance in owners for index in plant.GetBodyIndices(instance)]
    return [
        geometry
        for body in [*bodies, *scene.target_parts.values()]
        for geometry in plant.GetCollisionGeometriesForBody(body)
    ]


def add_head_pan(
    builder: DiagramBuilder, plant: MultibodyPlant, instances: BaxterInstances, rate_hz: float, offset_s: float
) -> HeadPanServo:
    """The head-pan servo on the plant's head_pan joint (its limits and speed limit), its command
    and state exported as ``head.pan_command`` and ``head.pan_state``."""
    joint = plant.GetJointByName("head_pan", instances.torso)
    head = builder.AddNamedSystem(
        "head.pan_servo",
        HeadPanServo(
            joint.position_lower_limits()[0],
            joint.position_upper_limits()[0],
            joint.velocity_upper_limits()[0],
            rate_hz=rate_hz,
            offset_s=offset_s,
        ),
    )
    builder.Connect(plant.get_state_output_port(instances.torso), head.GetInputPort("head_state"))
    builder.Connect(head.GetOutputPort("desired_state"), plant.get_desired_state_input_port(instances.torso))
    builder.ExportInput(head.GetInputPort("pan_command"), "head.pan_command")
    builder.ExportOutput(head.GetOutputPort("pan_state"), "head.pan_state")
    return head


def make_robot_station(
    scenario: Scenario, timing: TimingPlan, *, frame_wanted=None
) -> tuple[Diagram, MultibodyPlant, BaxterInstances]:
    """The RobotStation of ``scenario`` (validated), named "robot"; returns it, its plant and the
    plant's model instances. ``frame_wanted``: a live console's gate on the colour frames (add_cameras)."""
    builder = DiagramBuilder()
    plant, scene_graph, instances, scene = add_robot_plant(builder, scenario, hold_head=False)
    add_head_pan(builder, plant, instances, scenario.robot.command_rate_hz, timing.safety_offset_s)
    kinect = add_kinect(builder, plant, scene_graph, instances, scenario) if scenario.kinect.enabled else None
    desired = {}  # each arm's command-rate desired state, for the safety systems
    robot_geometries = [
        geometry
        for instance in instances.all()
        for index in plant.GetBodyIndices(instance)
        for geometry in plant.GetCollisionGeometriesForBody(plant.get_body(index))
    ]
    range_shapes = ray_shapes(scene_graph.model_inspector(), robot_geometries)  # what the wrist IR sees
    for arm in scenario.arms:
        desired[arm.side] = _add_arm(
            builder, scenario, timing, plant, scene_graph, instances, scene, kinect, range_shapes, arm
        )
    add_robot_safety(builder, scenario, plant, scene_graph, instances, desired, timing)
    if scenario.scene.models or scenario.scene.objects:  # the collision count of a task (contact_episodes)
        recorder = builder.AddNamedSystem(
            "contact_recorder",
            ContactRecorder(
                plant,
                body_roles(plant, instances.all(), scene.objects, scene.targets, scene.target_parts),
                scenario.log_rate_hz,
            ),
        )
        builder.Connect(plant.get_contact_results_output_port(), recorder.GetInputPort("contact_results"))
    add_cameras(
        builder,
        plant,
        scene_graph,
        scenario.cameras,  # camera.{name}.rgb/.depth; none: no renderer
        frame_wanted=frame_wanted,
        scenario=scenario,
    )
    if kinect is not None:  # the Kinect's image, cloud and boxes
        builder.ExportOutput(kinect.depth.GetOutputPort("depth_image"), "kinect.depth_image")
        builder.ExportOutput(kinect.cloud.point_cloud_output_port(), "kinect.point_cloud")
        builder.ExportOutput(kinect.boxes, "kinect.boxes")
    builder.ExportOutput(scene_graph.get_query_output_port(), "query_object")
    builder.ExportOutput(plant.get_body_poses_output_port(), "body_poses")  # what a simulated operator sees
    station = builder.Build()
    station.set_name("robot")
    check_scene_at_start(
        station,
        plant,
        scene_graph,
        scenario.scene,
        scene,
        instances.arms,
        start_poses(scenario.arms),
        where=_SCENE_FIELD,
    )
    check_obstacles_at_start(
        station, plant, scene_graph, instances.arms, start_poses(scenario.arms), scenario.obstacles
    )
    return station, plant, instances


def _add_arm(builder, scenario, timing, plant, scene_graph, instances, scene, kinect, range_shapes, arm):
    """One arm's systems (command guard, measured angles, forward kinematics, collision feedback, IR
    range, gripper servo) and its exported ports; returns the guard's desired-state port."""
    side, robot, limits = arm.side, scenario.robot, spec.arm_limits()

    def add(name, system):
        return builder.AddNamedSystem(f"{side}.{name}", system)

    # Baxter times out when no command has *arrived* for command_timeout_s; the link's age
    # counts from sending, so the nominal transport delay is added.
    safety = add(
        "safety",
        SafetySaturation(
            np.asarray(arm.q0, dtype=float),
            limits,
            rate_hz=robot.command_rate_hz,
            sender_rate_hz=timing.planner_rate_hz,
            offset_s=timing.safety_offset_s,
            command_timeout_s=robot.command_timeout_s + scenario.command_link.delay_s + scenario.command_link.jitter_s,
        ),
    )
    measured_q = add("measured_q", MatrixGain(np.hstack([np.eye(7), np.zeros((7, 7))])))
    fk = add("fk", ArmForwardKinematics(side, tool=scenario.planner.tool))
    collision = _add_collision_feedback(add, builder, scenario, plant, scene_graph, instances, scene, kinect)
    state = plant.get_state_output_port(instances.arms[side])
    builder.Connect(state, measured_q.get_input_port())
    q_measured = measured_q.get_output_port()
    if robot.joint_sensing != "exact":  # the specification's accuracy (numerics/joint_sensing.py)
        sensor = add(
            "joint_sensor",
            JointAngleSensor(
                limits.lower,
                limits.upper,
                seed=scenario.random_seed,
                stream=spec.SIDES.index(side),
                rate_hz=robot.state_rate_hz,
            ),
        )
        builder.Connect(q_measured, sensor.GetInputPort("q"))
        q_measured = sensor.GetOutputPort("q_measured")
    builder.Connect(q_measured, fk.GetInputPort("q"))
    builder.Connect(fk.GetOutputPort("p_WToolo_W"), collision.GetInputPort("p_WEo_W"))
    hand = plant.GetBodyByName(f"{side}_hand", instances.arms[side])
    ir_range = add("ir_range", WristRangeSensor(plant.GetBodyFrameIdOrThrow(hand.index()), range_shapes))
    builder.Connect(scene_graph.get_query_output_port(), ir_range.GetInputPort("query_object"))
    # The gripper's servo ticks with the guard; it reads the fingers for its anti-windup.
    gripper = add("gripper_servo", GripperServo(rate_hz=robot.command_rate_hz, offset_s=timing.safety_offset_s))
    gripper_state = plant.get_state_output_port(instances.grippers[side])
    builder.Connect(gripper_state, gripper.GetInputPort("finger_state"))
    builder.Connect(
        gripper.GetOutputPort("desired_state"), plant.get_desired_state_input_port(instances.grippers[side])
    )
    builder.ExportInput(gripper.GetInputPort("gripper"), f"{side}.gripper")

    builder.ExportInput(safety.GetInputPort("q_command"), f"{side}.q_command")
    builder.ExportInput(safety.GetInputPort("command_age"), f"{side}.command_age")
    for name, port in (
        ("q_measured", q_measured),
        ("state", state),
        ("X_WTool", fk.GetOutputPort("X_WTool")),
        ("force_W", collision.GetOutputPort("force_W")),
        ("distance", collision.GetOutputPort("distance")),
        ("ir_range", ir_range.GetOutputPort("range")),
        ("contact", collision.GetOutputPort("contact")),
        ("collision_feedback", collision.GetOutputPort("feedback")),
        ("desired_state", safety.GetOutputPort("desired_state")),
        ("safety_rejected", safety.GetOutputPort("rejected_commands")),
        ("timed_out", safety.GetOutputPort("timed_out")),
        ("gripper_state", gripper_state),
        ("gripper_desired_state", gripper.GetOutputPort("desired_state")),
        ("effort", plant.get_net_actuation_output_port(instances.arms[side])),
        ("contact_torque", plant.get_generalized_contact_forces_output_port(instances.arms[side])),
    ):
        builder.ExportOutput(port, f"{side}.{name}")
    return safety.GetOutputPort("desired_state")


def _add_collision_feedback(add, builder, scenario, plant, scene_graph, instances, scene, kinect):
    """The arm's collision-feedback estimator, of the scenario's kind: SceneGraph's distances, or the
    sphere-box model on the scenario's boxes or, with ``obstacles_from: kinect``, on the Kinect's."""
    config = scenario.collision
    forces = dict(
        constant_force_N=config.constant_force_N,
        stiffness_N_per_m=config.stiffness_N_per_m,
        max_force_N=config.max_force_N,
    )
    if config.estimator == "scene_graph":
        ignored = _ignored_by_scene_feedback(plant, instances, scene)
        collision = add(
            "collision", SceneGraphFeedbackEstimator(ignored, config.radius_m, config.force_model, **forces)
        )
        builder.Connect(scene_graph.get_query_output_port(), collision.GetInputPort("query_object"))
        return collision
    boxes = oriented_boxes(scenario)
    collision = add("collision", CollisionFeedbackEstimator(boxes, config.radius_m, config.force_model, **forces))
    if config.obstacles_from == "kinect":
        builder.Connect(kinect.boxes, collision.get_boxes_input_port())
    return collision


def held_robot_station(scenario: Scenario):
    """The RobotStation of ``scenario`` alone in a diagram, each driven arm commanded to hold its q0
    (command age 0), and a context with the arms at q0: a robot standing still, for measuring its
    sensors. Returns (diagram, station, context)."""
    station, plant, instances = make_robot_station(scenario, plan_timing(scenario))
    builder = DiagramBuilder()
    builder.AddSystem(station)
    for arm in scenario.arms:
        hold = builder.AddSystem(ConstantVectorSource(np.asarray(arm.q0, dtype=float)))
        hold.set_name(f"{arm.side}.q_hold")  # fake-kinect moves the held pose (jobs/fake_kinect.py)
        builder.Connect(hold.get_output_port(), station.GetInputPort(f"{arm.side}.q_command"))
        age = builder.AddSystem(ConstantVectorSource(np.zeros(1)))
        builder.Connect(age.get_output_port(), station.GetInputPort(f"{arm.side}.command_age"))
    diagram = builder.Build()
    context = diagram.CreateDefaultContext()
    plant_context = plant.GetMyMutableContextFromRoot(context)
    for arm in scenario.arms:
        plant.SetPositions(plant_context, instances.arms[arm.side], np.asarray(arm.q0, dtype=float))
    return diagram, station, context
