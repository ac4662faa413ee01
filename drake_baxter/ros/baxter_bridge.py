"""The robot side over ROS 1: a real (or fake) Baxter behind the robot-server, and the fake Baxter itself.

:func:`make_ros_robot_station` is what ``robot-server --backend ros`` puts where the sim backend puts
the RobotStation: the same ports towards the link end (``{side}.q_command``, ``{side}.command_age``
in; ``{side}.q_measured``, ``{side}.collision_feedback`` out, plus the logged ``state``,
``desired_state``, ``safety_rejected``, ``timed_out``, ``force_W``, ``distance``, ``contact``, and
``ir_range``: the newest reading of the robot's ``/robot/range/{side}_hand_range/state``), and
two more inputs, ``{side}.command_delivered`` (the link end's count: nothing is published before the
operator's first command) and ``{side}.gripper`` (the operator's gripper command, 0 open .. 1
closed), and the gripper's outputs ``{side}.gripper_state`` (the fingers as /robot/joint_states
lists them), ``{side}.gripper_desired_state`` (of the last position sent) and
``{side}.gripper_commands_published``; with the scenario's cameras, each one's ``camera.{name}.rgb``
from the robot's ``/cameras/{name}/image`` (:func:`~drake_baxter.ros.camera_bridge.add_camera_receiver`:
the simulated station's camera ports, refusals counted on ``camera.{name}.rejected``). Inside, per arm:
SafetySaturation (the same guard as the simulated
robot's: no NaN, no step past a limit or faster than the joint's speed limit, a hold once the
operator's newest command is ``robot.command_timeout_s`` old, counted from arrival), the
:class:`~drake_baxter.ros.joint_bridge.JointCommandPublisher` (publishing stops with the hold, so
Baxter's own 0.2 s timeout takes over, and while the robot's newest joint state is older than that
timeout: a robot that stopped answering is not driven blind), and from the measured joint states (checked by
:class:`~drake_baxter.ros.joint_bridge.JointStateFilter`) the forward kinematics and the
collision-feedback estimator, as the RobotStation computes them. The gripper command goes to
``/robot/end_effector/{side}_gripper/command`` as the SDK sends it, and a "stop" with the guard's
hold (:class:`~drake_baxter.ros.gripper_bridge.GripperCommandPublisher`).

:func:`make_fake_baxter` is the RobotStation (our plant) serving the Baxter SDK's topics: joint
commands in through :class:`~drake_baxter.ros.limb_bridge.LimbCommandReceiver` (the SDK's modes,
timeout and speed ratio; its hold comes with the SDK's timeout, 0.2 s by default), joint states
(with the fingers, the head and the efforts of :class:`~drake_baxter.systems.joint_torque.MeasuredJointTorque`) and
each arm's endpoint state out at the robot's state
rate; the gripper commands in through :class:`~drake_baxter.ros.gripper_bridge.GripperCommandReceiver`
(a "stop" keeps the fingers where they are, through the same GripperHold as the robot-server's),
each gripper's EndEffectorState and (latched) EndEffectorProperties out; the robot's state and
switches (:mod:`~drake_baxter.ros.robot_state`), the head (:mod:`~drake_baxter.ros.head_bridge`), the
wrist IR range sensors (:mod:`~drake_baxter.ros.range_bridge`), the scenario's cameras
(:mod:`~drake_baxter.ros.camera_bridge`), the IK service (:mod:`~drake_baxter.ros.ik_service`), each
arm's joint trajectory action (:mod:`~drake_baxter.ros.trajectory_action`) and the navigators
(:mod:`~drake_baxter.ros.navigator`).
"""

from __future__ import annotations

import time

import numpy as np
from pydrake.systems.framework import Diagram, DiagramBuilder

from drake_baxter.errors import DrakeBaxterError
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.ros import messages
from drake_baxter.ros.camera_bridge import add_camera_publisher, add_camera_receiver
from drake_baxter.ros.gripper_bridge import (
    EndEffectorInbox,
    GripperCommandPublisher,
    GripperCommandReceiver,
    GripperStatePublisher,
    gripper_command_topic,
    gripper_properties,
    gripper_properties_topic,
    gripper_state_topic,
)
from drake_baxter.ros.head_bridge import (
    HEAD_NOD_TOPIC,
    HEAD_PAN_TOPIC,
    HEAD_STATE_TOPIC,
    HeadCommandReceiver,
    HeadInbox,
    HeadPanPublisher,
    HeadStatePublisher,
    HeadStateReceiver,
)
from drake_baxter.ros.ik_service import IkService, ik_service_name
from drake_baxter.ros.joint_bridge import (
    JOINT_STATES_TOPIC,
    JointCommandPublisher,
    JointStateFilter,
    JointStatePublisher,
    JointStateReceiver,
    Latest,
    command_topic,
    max_difference,
)
from drake_baxter.ros.limb_bridge import EndpointStatePublisher, LimbCommandReceiver, LimbInbox, limb_topic
from drake_baxter.ros.navigator import add_navigators
from drake_baxter.ros.range_bridge import RangeInbox, RangeReceiver, add_range_publishers, range_topic
from drake_baxter.ros.robot_state import STATE_TOPIC, RobotStatePublisher, RobotSwitches
from drake_baxter.ros.safety_bridge import SAFETY_STATE_RATE_HZ, add_safety_topics
from drake_baxter.ros.sim_clock import add_sim_clock
from drake_baxter.ros.trajectory_action import start_trajectory_servers
from drake_baxter.scenario import Scenario, oriented_boxes
from drake_baxter.stations.robot import make_robot_station
from drake_baxter.stations.socket_ends import add_gripper_hold, socket_robot_scenario
from drake_baxter.stations.timing import TimingPlan
from drake_baxter.systems.arm_kinematics import ArmForwardKinematics
from drake_baxter.systems.collision_feedback import CollisionFeedbackEstimator
from drake_baxter.systems.joint_torque import MeasuredJointTorque
from drake_baxter.systems.safety_saturation import SafetySaturation
from drake_baxter.systems.tick_order import LINK_SHIFT_S

__all__ = ["START_TOLERANCE_RAD", "BridgeFailure", "make_fake_baxter", "make_ros_robot_station", "wait_for_robot"]

#: The robot's arms must start this close to the scenario's q0, or the robot-server refuses to
#: drive them (the operator's planner starts there; a jump would be at full joint speed) [rad].
START_TOLERANCE_RAD = 0.05
#: Messages queued per topic and connection: the receivers take only the newest, but a process
#: that stalls for a moment (a busy machine) must not lose the ones in between.
_QUEUE = 10
#: The rosparam the SDK's RobotEnable(versioned=True) reads, and the robot software version our fake
#: says it runs (the SDK's own, settings.VERSIONS_SDK2ROBOT).
SOFTWARE_VERSION_PARAM, SOFTWARE_VERSION = "/rethink/software_version", "1.2.0"
#: /robot/state's rate (ours) [Hz].
ROBOT_STATE_RATE_HZ = 20.0
#: What makes a node a robot: it publishes /robot/state (a Baxter, or a fake-baxter). Two on one
#: master would alternate in /robot/joint_states; other publishers of joint states (a test's, a
#: joint_state_publisher) are not robots and are judged message by message.
ROBOT_TOPICS = (STATE_TOPIC,)


class BridgeFailure(DrakeBaxterError):
    """The robot over ROS is not there or not ready (no joint states, arms away from q0)."""


def _joint_state_class():
    messages.ensure_ros_python(("sensor_msgs",))
    from sensor_msgs.msg import JointState

    return JointState


def make_ros_robot_station(
    scenario: Scenario, timing: TimingPlan, rospy, *, head: bool = False
) -> tuple[Diagram, JointStateFilter]:
    """The robot-server's ROS station (named "robot"; ports in the module docstring) and the filter
    its joint-state subscription feeds (for :func:`wait_for_robot` and the counters). With ``head``
    (the console's views), also the input ``head.pan_command`` (published on
    ``/robot/head/command_head_pan`` when it changes) and the output ``head.pan_state`` (from
    ``/robot/head/head_state``; NaN before the first)."""
    robot = socket_robot_scenario(scenario).robot
    sides = [arm.side for arm in scenario.arms]
    q0 = {arm.side: np.asarray(arm.q0, dtype=float) for arm in scenario.arms}
    joint_filter = JointStateFilter(sides, max_age_s=robot.command_timeout_s)
    JointCommand = messages.message_class("baxter_core_msgs/JointCommand")
    publishers = {
        side: rospy.Publisher(command_topic(side), JointCommand, queue_size=_QUEUE, tcp_nodelay=True) for side in sides
    }
    EndEffectorCommand = messages.message_class("baxter_core_msgs/EndEffectorCommand")
    gripper_publishers = {
        side: rospy.Publisher(gripper_command_topic(side), EndEffectorCommand, queue_size=_QUEUE, tcp_nodelay=True)
        for side in sides
    }
    rospy.Subscriber(JOINT_STATES_TOPIC, _joint_state_class(), joint_filter, queue_size=_QUEUE, tcp_nodelay=True)
    range_inboxes = {side: RangeInbox(side) for side in sides}  # the wrist IR sensors, as the robot reports them
    for side, inbox in range_inboxes.items():
        rospy.Subscriber(range_topic(side), messages.message_class("sensor_msgs/Range"), inbox, queue_size=_QUEUE)
    # Our guard already keeps each step within the joint speed limits: position mode at the full
    # speed (Baxter's default ratio, 0.3, would lag the operator). Latched, as the SDK sets it.
    from std_msgs.msg import Float64

    speed_ratios = [
        rospy.Publisher(limb_topic(side, "set_speed_ratio"), Float64, queue_size=1, latch=True) for side in sides
    ]
    for publisher in speed_ratios:
        publisher.publish(Float64(1.0))

    builder = DiagramBuilder()
    period = 1.0 / robot.command_rate_hz
    # Taken just before each tick of the state rate, where the link end sends the feedback.
    state_offset = (-LINK_SHIFT_S) % (1.0 / robot.state_rate_hz)
    receiver = builder.AddNamedSystem(
        "joint_states", JointStateReceiver(joint_filter, q0, rate_hz=robot.state_rate_hz, offset_s=state_offset)
    )
    publisher = builder.AddNamedSystem(
        "joint_commands",
        JointCommandPublisher(
            sides,
            lambda side, message: publishers[side].publish(message),
            rate_hz=robot.command_rate_hz,
            max_state_age_s=robot.command_timeout_s,
            offset_s=(timing.safety_offset_s + LINK_SHIFT_S) % period,
        ),
    )
    grippers = builder.AddNamedSystem(
        "gripper_commands",
        GripperCommandPublisher(
            sides,
            lambda side, message: gripper_publishers[side].publish(message),
            rate_hz=robot.command_rate_hz,
            offset_s=(timing.safety_offset_s + LINK_SHIFT_S) % period,
        ),
    )
    limits, collision_cfg, boxes = spec.arm_limits(), scenario.collision, oriented_boxes(scenario)
    ranges = builder.AddNamedSystem(
        "range_states", RangeReceiver(range_inboxes, rate_hz=robot.state_rate_hz, offset_s=state_offset)
    )
    for side in sides:
        safety = builder.AddNamedSystem(
            f"{side}.safety",
            SafetySaturation(
                q0[side],
                limits,
                rate_hz=robot.command_rate_hz,
                sender_rate_hz=timing.planner_rate_hz,
                offset_s=timing.safety_offset_s,
                command_timeout_s=robot.command_timeout_s,
            ),
        )
        fk = builder.AddNamedSystem(f"{side}.fk", ArmForwardKinematics(side, tool=scenario.planner.tool))
        collision = builder.AddNamedSystem(
            f"{side}.collision",
            CollisionFeedbackEstimator(
                boxes,
                collision_cfg.radius_m,
                collision_cfg.force_model,
                constant_force_N=collision_cfg.constant_force_N,
                stiffness_N_per_m=collision_cfg.stiffness_N_per_m,
                max_force_N=collision_cfg.max_force_N,
            ),
        )
        builder.Connect(receiver.GetOutputPort(f"{side}.q_measured"), fk.GetInputPort("q"))
        builder.Connect(receiver.GetOutputPort(f"{side}.state_age"), publisher.GetInputPort(f"{side}.state_age"))
        builder.Connect(fk.GetOutputPort("p_WToolo_W"), collision.GetInputPort("p_WEo_W"))
        for name in ("desired_state", "timed_out"):
            builder.Connect(safety.GetOutputPort(name), publisher.GetInputPort(f"{side}.{name}"))
        builder.Connect(safety.GetOutputPort("timed_out"), grippers.GetInputPort(f"{side}.timed_out"))
        builder.ExportInput(safety.GetInputPort("q_command"), f"{side}.q_command")
        builder.ExportInput(safety.GetInputPort("command_age"), f"{side}.command_age")
        builder.ExportInput(publisher.GetInputPort(f"{side}.command_delivered"), f"{side}.command_delivered")
        builder.ConnectInput(f"{side}.command_delivered", grippers.GetInputPort(f"{side}.command_delivered"))
        builder.ExportInput(grippers.GetInputPort(f"{side}.gripper"), f"{side}.gripper")
        outputs = {
            "q_measured": receiver,
            "state": receiver,
            "state_age": receiver,
            "state_delivered": receiver,
            "state_rejected": receiver,
            "gripper_state": receiver,
            "commands_published": publisher,
            "gripper_desired_state": grippers,
            "gripper_commands_published": grippers,
        }
        for name, system in outputs.items():
            builder.ExportOutput(system.GetOutputPort(f"{side}.{name}"), f"{side}.{name}")
        for name, port in (
            ("force_W", "force_W"),
            ("distance", "distance"),
            ("contact", "contact"),
            ("collision_feedback", "feedback"),
        ):
            builder.ExportOutput(collision.GetOutputPort(port), f"{side}.{name}")
        builder.ExportOutput(ranges.GetOutputPort(f"{side}.ir_range"), f"{side}.ir_range")
        for name, port in (
            ("desired_state", "desired_state"),
            ("safety_rejected", "rejected_commands"),
            ("timed_out", "timed_out"),
        ):
            builder.ExportOutput(safety.GetOutputPort(port), f"{side}.{name}")
    add_camera_receiver(builder, scenario.cameras, rospy)
    if head:
        pan = rospy.Publisher(HEAD_PAN_TOPIC, messages.message_class("baxter_core_msgs/HeadPanCommand"), queue_size=1)
        state = Latest()
        rospy.Subscriber(
            HEAD_STATE_TOPIC,
            messages.message_class("baxter_core_msgs/HeadState"),
            lambda message: state.put((float(message.pan), bool(message.isTurning))),
            queue_size=_QUEUE,
        )
        commands = builder.AddNamedSystem("head_commands", HeadPanPublisher(pan.publish, rate_hz=robot.command_rate_hz))
        states = builder.AddNamedSystem("head_states", HeadStateReceiver(state, rate_hz=robot.state_rate_hz))
        builder.ExportInput(commands.GetInputPort("head.pan_command"), "head.pan_command")
        builder.ExportOutput(states.GetOutputPort("head.pan_state"), "head.pan_state")
    station = builder.Build()
    station.set_name("robot")
    return station, joint_filter


def wait_for_robot(joint_filter: JointStateFilter, scenario: Scenario, wait_s: float) -> dict[str, np.ndarray]:
    """Waits up to ``wait_s`` for an accepted /robot/joint_states and checks every driven arm is
    within START_TOLERANCE_RAD of its q0; returns {side: q}. BridgeFailure otherwise, saying why."""
    deadline = time.monotonic() + wait_s
    while True:
        _, value = joint_filter.latest.take()
        if value is not None:
            break
        if time.monotonic() > deadline:
            refused = dict(joint_filter.rejects)
            raise BridgeFailure(
                f"no usable {JOINT_STATES_TOPIC} within --wait {wait_s:g} s"
                + (
                    f" (refused: {refused})"
                    if refused
                    else " (is the robot, or `drake-baxter fake-baxter`, running on this master?)"
                )
            )
        time.sleep(0.01)
    measured = {side: q for side, (q, _) in value.items()}
    for arm in scenario.arms:
        difference = max_difference(measured[arm.side], arm.q0)
        if difference > START_TOLERANCE_RAD:
            raise BridgeFailure(
                f"the robot's {arm.side} arm is {difference:.3f} rad from the scenario's q0 (tolerance "
                f"{START_TOLERANCE_RAD} rad): move it to q0 = {np.round(arm.q0, 4).tolist()} rad first"
            )
    return measured


def _guard_timeout_s(scenario: Scenario) -> float:
    """The RobotStation guard's hold time (make_robot_station's: the timeout plus the link's delay)."""
    return scenario.robot.command_timeout_s + scenario.command_link.delay_s + scenario.command_link.jitter_s


def make_fake_baxter(scenario: Scenario, timing: TimingPlan, rospy):
    """(diagram, the RobotStation, the LimbCommandReceiver, the GripperCommandReceiver, the plant, its
    instances) of a fake Baxter: our plant serving the Baxter SDK's topics and IK service (module
    docstring, docs/ros.md)."""
    scenario = socket_robot_scenario(scenario)
    builder = DiagramBuilder()
    robot, plant, instances = make_robot_station(scenario, timing)
    builder.AddSystem(robot)
    sides = [arm.side for arm in scenario.arms]
    q0 = {arm.side: np.asarray(arm.q0, dtype=float) for arm in scenario.arms}
    rospy.set_param(SOFTWARE_VERSION_PARAM, SOFTWARE_VERSION)
    switches, robot_state = _robot_switches(rospy)
    limbs = _LimbTopics(rospy, sides, switches)
    head_joint = plant.GetJointByName("head_pan", instances.torso)
    head_inbox = HeadInbox(head_joint.position_lower_limits()[0], head_joint.position_upper_limits()[0])
    Message = messages.message_class
    rospy.Subscriber(HEAD_PAN_TOPIC, Message("baxter_core_msgs/HeadPanCommand"), head_inbox.pan, queue_size=_QUEUE)
    rospy.Subscriber(HEAD_NOD_TOPIC, _std_msg("Bool"), head_inbox.nod, queue_size=_QUEUE)
    head_state = rospy.Publisher(HEAD_STATE_TOPIC, Message("baxter_core_msgs/HeadState"), queue_size=_QUEUE)
    joints = _JointStateMessages(rospy, sides, q0)
    _serve_ik(rospy, sides, q0, joints)
    start_trajectory_servers(builder, rospy, limbs.inboxes, joints.latest, switches.enabled)

    period, offset = timing.command_link.receive
    command_offset = (offset + LINK_SHIFT_S) % period
    commands = builder.AddNamedSystem(
        "joint_commands",
        LimbCommandReceiver(
            limbs.inboxes,
            q0,
            rate_hz=1.0 / period,
            offset_s=command_offset,
            guard_timeout_s=_guard_timeout_s(scenario),
            enabled=switches.enabled,
        ),
    )
    grippers = builder.AddNamedSystem(
        "gripper_commands", GripperCommandReceiver(limbs.gripper_inboxes, rate_hz=1.0 / period, offset_s=command_offset)
    )
    head = builder.AddNamedSystem(
        "head_commands", HeadCommandReceiver(head_inbox, rate_hz=1.0 / period, offset_s=command_offset)
    )
    state_rate = scenario.robot.state_rate_hz
    states = builder.AddNamedSystem(
        "joint_states",
        JointStatePublisher(sides, joints.publish, joints.make_state, rate_hz=state_rate, clock=rospy.get_time),
    )
    endpoints = builder.AddNamedSystem(
        "endpoint_states",
        EndpointStatePublisher(
            sides, limbs.publish_endpoint, _endpoint_message(rospy), rate_hz=state_rate, clock=rospy.get_time
        ),
    )
    gripper_state = builder.AddNamedSystem(
        "gripper_states", GripperStatePublisher(limbs.gripper_inboxes, limbs.publish_gripper, rate_hz=state_rate)
    )
    head_states = builder.AddNamedSystem(
        "head_states", HeadStatePublisher(head_inbox, head_state.publish, rate_hz=state_rate)
    )
    builder.AddNamedSystem(
        "robot_state", RobotStatePublisher(switches, robot_state.publish, rate_hz=ROBOT_STATE_RATE_HZ)
    )
    add_navigators(builder, rospy)
    add_sim_clock(builder, rospy)  # /clock, when the master's /use_sim_time is true
    torques = builder.AddNamedSystem("joint_torques", MeasuredJointTorque(sides))  # the efforts: PD + weight
    builder.Connect(head.GetOutputPort("head.pan_command"), robot.GetInputPort("head.pan_command"))
    add_range_publishers(builder, robot, sides, rospy, queue_size=_QUEUE)  # /robot/range/{side}_hand_range/state
    add_camera_publisher(builder, robot, scenario.cameras, rospy)
    for system in (states, head_states):
        builder.Connect(robot.GetOutputPort("head.pan_state"), system.GetInputPort("head.pan_state"))
    for side in sides:
        _connect_limb(builder, side, robot, commands, grippers, states, endpoints, gripper_state, torques)
    add_safety_topics(
        builder,
        robot,
        sides,
        rospy,
        rate_hz=SAFETY_STATE_RATE_HZ,
        command_rate_hz=1.0 / period,
        command_offset_s=command_offset,
        queue_size=_QUEUE,
    )  # docs/safety.md
    diagram = builder.Build()
    diagram.set_name(f"fake_baxter[{scenario.name}]")
    return diagram, robot, commands, grippers, plant, instances


def _std_msg(name: str):
    """std_msgs' message class ``name`` (rospy's, imported once the ROS Python is on the path)."""
    import std_msgs.msg

    return getattr(std_msgs.msg, name)


def _robot_switches(rospy):
    """Baxter's enable, reset and stop switches on their SDK topics, and the /robot/state publisher."""
    switches = RobotSwitches(enabled=True)
    rospy.Subscriber("/robot/set_super_enable", _std_msg("Bool"), switches.set_enable, queue_size=_QUEUE)
    rospy.Subscriber("/robot/set_super_reset", _std_msg("Empty"), switches.reset, queue_size=_QUEUE)
    rospy.Subscriber("/robot/set_super_stop", _std_msg("Empty"), switches.stop, queue_size=_QUEUE)
    AssemblyState = messages.message_class("baxter_core_msgs/AssemblyState")
    return switches, rospy.Publisher(STATE_TOPIC, AssemblyState, queue_size=_QUEUE, latch=True)


class _LimbTopics:
    """Each limb's SDK topics: its joint commands, timeout and speed ratio, its gripper's commands into
    inboxes; its endpoint and gripper states and the gripper's (latched) properties out."""

    def __init__(self, rospy, sides, switches):
        Message = messages.message_class
        self.inboxes = {side: LimbInbox(side, switches.enabled) for side in sides}
        self.gripper_inboxes = {side: EndEffectorInbox(side) for side in sides}
        self._grippers = {
            side: rospy.Publisher(
                gripper_state_topic(side), Message("baxter_core_msgs/EndEffectorState"), queue_size=_QUEUE
            )
            for side in sides
        }
        EndpointState = Message("baxter_core_msgs/EndpointState")
        self._endpoints = {
            side: rospy.Publisher(
                limb_topic(side, "endpoint_state"), EndpointState, queue_size=_QUEUE, tcp_nodelay=True
            )
            for side in sides
        }
        Properties, Float64 = Message("baxter_core_msgs/EndEffectorProperties"), _std_msg("Float64")
        JointCommand, EndEffectorCommand = (
            Message("baxter_core_msgs/JointCommand"),
            Message("baxter_core_msgs/EndEffectorCommand"),
        )
        for side in sides:
            inbox = self.inboxes[side]
            rospy.Subscriber(command_topic(side), JointCommand, inbox.command, queue_size=_QUEUE, tcp_nodelay=True)
            rospy.Subscriber(limb_topic(side, "joint_command_timeout"), Float64, inbox.set_timeout, queue_size=_QUEUE)
            rospy.Subscriber(limb_topic(side, "set_speed_ratio"), Float64, inbox.set_speed_ratio, queue_size=_QUEUE)
            gripper = self.gripper_inboxes[side]
            rospy.Subscriber(
                gripper_command_topic(side), EndEffectorCommand, gripper, queue_size=_QUEUE, tcp_nodelay=True
            )
            properties = rospy.Publisher(gripper_properties_topic(side), Properties, queue_size=_QUEUE, latch=True)
            properties.publish(gripper_properties())

    def publish_endpoint(self, side, message) -> None:
        self._endpoints[side].publish(message)

    def publish_gripper(self, side, message) -> None:
        self._grippers[side].publish(message)


class _JointStateMessages:
    """/robot/joint_states' messages and publisher; keeps each arm's newest published angles and speeds
    for the IK service's SEED_CURRENT and the trajectory servers' stopped velocity."""

    def __init__(self, rospy, sides, q0):
        self.JointState = _joint_state_class()
        self._publisher = rospy.Publisher(JOINT_STATES_TOPIC, self.JointState, queue_size=_QUEUE, tcp_nodelay=True)
        self._stamp, self._sides = rospy.Time.from_sec, sides
        self.q = {side: q0[side].copy() for side in sides}
        self.v = {side: np.zeros(7) for side in sides}

    def publish(self, message) -> None:
        self._publisher.publish(message)

    def latest(self, side):
        return self.q[side], self.v[side]

    def make_state(self, names, position, velocity, effort, now):
        message = self.JointState(name=names, position=position, velocity=velocity, effort=effort)
        message.header.stamp = self._stamp(now)
        for side in self._sides:
            self.q[side] = np.array([position[names.index(name)] for name in spec.arm_joint_names(side)])
            self.v[side] = np.array([velocity[names.index(name)] for name in spec.arm_joint_names(side)])
        return message


def _endpoint_message(rospy):
    """The EndpointState builder: pose [x y z qx qy qz qw], twist and wrench (each [linear, angular])."""
    EndpointState, stamp = messages.message_class("baxter_core_msgs/EndpointState"), rospy.Time.from_sec

    def make_endpoint(pose, twist, wrench, now):
        message = EndpointState()
        message.header.stamp, message.header.frame_id = stamp(now), "base"
        position, orientation = message.pose.position, message.pose.orientation
        position.x, position.y, position.z = (float(value) for value in pose[:3])
        orientation.x, orientation.y, orientation.z, orientation.w = (float(value) for value in pose[3:])
        for vector, values in (
            (message.twist.linear, twist[:3]),
            (message.twist.angular, twist[3:]),
            (message.wrench.force, wrench[:3]),
            (message.wrench.torque, wrench[3:]),
        ):
            vector.x, vector.y, vector.z = (float(value) for value in values)
        return message

    return make_endpoint


def _serve_ik(rospy, sides, q0, joints: _JointStateMessages) -> None:
    """Each limb's SolvePositionIK service, seeded (SEED_CURRENT) from the newest published angles."""
    SolvePositionIK = messages.service_class("baxter_core_msgs/SolvePositionIK")
    for side in sides:
        service = IkService(
            side,
            lambda side=side: joints.q[side],
            SolvePositionIK._response_class,
            lambda names, position: joints.JointState(name=names, position=position),
        )
        service.warm_up(q0[side])  # the kinematics' and the solver's compiled kernels, before real time starts
        rospy.Service(ik_service_name(side), SolvePositionIK, service)


def _connect_limb(builder, side, robot, commands, grippers, states, endpoints, gripper_state, torques) -> None:
    """One limb's wiring between the RobotStation and the fake's receivers and publishers."""
    for name in ("q_command", "command_age"):
        builder.Connect(commands.GetOutputPort(f"{side}.{name}"), robot.GetInputPort(f"{side}.{name}"))
    builder.Connect(robot.GetOutputPort(f"{side}.q_measured"), commands.GetInputPort(f"{side}.q_measured"))
    for system, names in ((states, ("q_measured", "state")), (endpoints, ("state", "contact_torque"))):
        for name in names:
            builder.Connect(robot.GetOutputPort(f"{side}.{name}"), system.GetInputPort(f"{side}.{name}"))
    for name, port in (("state", "state"), ("gripper_state", "gripper_state"), ("actuation", "effort")):
        builder.Connect(robot.GetOutputPort(f"{side}.{port}"), torques.GetInputPort(f"{side}.{name}"))
    builder.Connect(torques.GetOutputPort(f"{side}.effort"), states.GetInputPort(f"{side}.effort"))
    for system in (states, gripper_state):
        builder.Connect(robot.GetOutputPort(f"{side}.gripper_state"), system.GetInputPort(f"{side}.gripper_state"))
    builder.Connect(grippers.GetOutputPort(f"{side}.gripper"), gripper_state.GetInputPort(f"{side}.gripper_command"))
    builder.Connect(
        robot.GetOutputPort(f"{side}.gripper_desired_state"),
        gripper_state.GetInputPort(f"{side}.gripper_desired_state"),
    )
    add_gripper_hold(
        builder, side, robot, grippers.GetOutputPort(f"{side}.gripper"), grippers.GetOutputPort(f"{side}.gripper_hold")
    )
