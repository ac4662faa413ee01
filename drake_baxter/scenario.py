"""Scenario files: one dataclass schema for a teleoperation run, loaded with ``yaml_load_typed``.

Every field has a default, so a YAML file names only what it changes. Units
are SI (m, rad, s, Hz, N). ``validate`` checks every field against its type and
its physical range (stated in the field's comment) with the shared validators of
:mod:`drake_baxter.validation`, and names the bad one; ``load_scenario`` calls it,
so a malformed file fails before anything is built. Every text goes through the
bounded pre-parse of :mod:`drake_baxter.yaml_loading` first (file:line:column
errors, repeated keys, size and alias limits), and ``overlay`` layers YAML text
over the file as Drake's hardware_sim ``LoadScenario`` does (``--scenario-text``).
(No ``from __future__ import annotations`` here: ``yaml_load_typed`` needs real
annotations.)
"""

import copy
import copyreg
import dataclasses
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Union, get_args, get_origin, get_type_hints

import numpy as np
import yaml
from pydrake.common.yaml import yaml_dump_typed, yaml_load_typed
from pydrake.math import RollPitchYaw
from pydrake.multibody.plant import MultibodyPlantConfig
from pydrake.systems.analysis import GetIntegrationSchemes, SimulatorConfig

from drake_baxter.devices.recording import RecordedStylus
from drake_baxter.devices.stylus import OMNI_MAX_RATE_HZ, ScriptedStylus, StylusKeyframe, StylusScriptConfig
from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics import vibration
from drake_baxter.numerics.collision import (
    FORCE_MODELS,
    MAX_RENDERED_STIFFNESS_N_PER_M,
    OrientedBox,
    sphere_box_contact,
)
from drake_baxter.numerics.haptics import CONTROL_FRAMES, OMNI_PEAK_FORCE_N
from drake_baxter.numerics.joint_sensing import JOINT_SENSING_MODELS
from drake_baxter.numerics.kinematics import TOOL_L6, BaxterArm
from drake_baxter.numerics.methods import TELEOP_METHODS
from drake_baxter.numerics.planner import JOINT_FEEDBACK
from drake_baxter.perception.kinect_model import look_at_rpy
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.fitted_capsules import FITTED_CAPSULES
from drake_baxter.robot.model import READY_POSE
from drake_baxter.robot.scene import scene_file
from drake_baxter.systems.tick_order import LINK_PHASES
from drake_baxter.validation import (
    choice,
    finite_real,
    finite_vector,
    is_whole_multiple,
    nonnegative_finite,
    positive_finite,
    whole_number,
)
from drake_baxter.yaml_loading import format_yaml_error, load_yaml_text, read_yaml_file

#: Contact models, discrete approximations and contact surfaces MultibodyPlantConfig accepts.
CONTACT_MODELS = ("point", "hydroelastic", "hydroelastic_with_fallback")
DISCRETE_CONTACT_APPROXIMATIONS = ("", "tamsi", "sap", "similar", "lagged")
CONTACT_SURFACE_REPRESENTATIONS = ("triangle", "polygon")
#: Collision-feedback estimators (CollisionConfig.estimator).
COLLISION_ESTIMATORS = ("sphere_box", "scene_graph")
#: Where the sphere-box estimator's boxes come from (CollisionConfig.obstacles_from): "scenario" (the
#: scenario's obstacle boxes, the true ones) or "kinect" (the Kinect's estimate, KinectConfig).
OBSTACLE_SOURCES = ("scenario", "kinect")
#: Where the force the Omni renders is computed (CollisionConfig.render_at).
FORCE_RENDER_SIDES = ("operator", "robot")
#: Integration schemes SimulatorConfig accepts (Drake's list).
INTEGRATION_SCHEMES = tuple(GetIntegrationSchemes())

# Physical ranges of the schema (each field's comment names its own). Values outside them pass
# a type check but exhaust memory or run for days, so validate() refuses them up front.
#: Longest run [s]; longer runs belong in several scenarios.
MAX_DURATION_S = 3600.0
#: Log samples per arm the summary needs at least (the vibration metric's spectrum) and may hold
#: at most (about 2 kB each while running: 0.5 GB per arm).
MIN_LOG_SAMPLES = vibration.MIN_SAMPLES
MAX_LOG_SAMPLES = 250_000
#: Plant step range [s]: 10 kHz at most (nothing here is faster), 50 ms at least a servo step.
PLANT_STEP_RANGE_S = (1e-4, 0.05)
#: Longest link delay or jitter [s]: seconds are a bad teleoperation link (the Moon is 1.3 s away).
MAX_LINK_DELAY_S = 10.0
#: A joint servo's bandwidth [rad/s]: from a 0.4 s rise (63 % of a step), slower than the operator's
#: 2 Hz command band, to a 2/w = 20 ms settling, two of Baxter's 100 Hz command periods.
SERVO_BANDWIDTH_RANGE_RAD_S = (5.0, 100.0)
#: Stylus-to-command gains [1/s]: at 1000/s a 0.25 mm nudge already commands full speed.
MAX_GAIN_PER_S = 1000.0
#: Command saturations: Baxter's end effector is not faster than about 2 m/s (1.5 rad/s shoulder
#: joints, about 1.2 m of reach) nor turns faster than its 4 rad/s wrist joints.
MAX_LINEAR_SPEED_M_S = 2.0
MAX_ANGULAR_SPEED_RAD_S = 4.0
#: Obstacles further from the base, or larger, than this [m] are far beyond Baxter's 1.2 m reach.
MAX_OBSTACLE_DISTANCE_M = 20.0
#: Baxter's cameras, by the official description's frame names (CameraConfig.name; docs/cameras.md).
CAMERA_NAMES = ("right_hand_camera", "left_hand_camera", "head_camera")
#: Camera image sizes [pixels]: 16 at least on each side, at most 1920 x 1200 (a 2015 webcam's
#: largest video mode is 1920 x 1080, Logitech C920; Baxter's cameras' 1280 x 800).
CAMERA_WIDTH_RANGE = (16, 1920)
CAMERA_HEIGHT_RANGE = (16, 1200)
#: Horizontal field of view [rad]: a pinhole camera's, 3 to 143 degrees (the rectilinear image of a
#: wider lens is mostly stretched edge).
CAMERA_FOV_RANGE_RAD = (0.05, 2.5)
#: Frame rate [Hz]: at most 60 (no 2015 USB webcam nor Baxter's cameras stream faster; 30 is usual).
MAX_CAMERA_RATE_HZ = 60.0
#: Clipping range [m]: near in [1 mm, 1 m], far in (near, 100 m].
CAMERA_NEAR_RANGE_M = (0.001, 1.0)
MAX_CAMERA_FAR_M = 100.0
#: A scenario or obstacle name: it becomes a folder name (out/<name>) and a Meshcat path.
SCENARIO_NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.+-]{0,127}")


def default_plant_config() -> MultibodyPlantConfig:
    """The plant: a 2 ms discrete step, point contact (our geometry is primitives) and the
    "lagged" SAP approximation of friction."""
    return MultibodyPlantConfig(time_step=0.002, contact_model="point", discrete_contact_approximation="lagged")


#: Where the shipped scenario files live.
SCENARIO_DIR = Path(__file__).resolve().parents[1] / "diagrams"
DEFAULT_SCENARIO = SCENARIO_DIR / "teleop_dual.yaml"


# Device axes in the robot base frame: the operator faces the way the robot
# faces, so stylus right -> robot right (-y), up -> up (+z), towards the operator -> back (-x).
_RPY_BD_OPERATOR_BEHIND_ROBOT = [math.pi / 2, 0.0, -math.pi / 2]


@dataclass
class OmniConfig:
    """The Phantom Omni model (HapticSource)."""

    # Device servo/sample rate [Hz] (the Omni's is about 1 kHz), in (0, OMNI_MAX_RATE_HZ = 5 kHz].
    rate_hz: float = 1000.0
    # Stylus displacement [m] to end-effector speed [m/s] [1/s], in (0, 1000].
    linear_gain: float = 5.0
    # Stylus rotation [rad] to end-effector angular speed [rad/s] [1/s], in (0, 1000].
    angular_gain: float = 2.0
    # Saturation of the commanded linear speed [m/s], in (0, 2], and angular speed [rad/s], in (0, 4].
    max_linear_speed: float = 0.25
    max_angular_speed: float = 1.0
    # "base": twists in the robot base frame; "end_effector": in the tool's own axes (eq. 3.39).
    control_frame: str = "base"
    # Device frame D in the robot base frame B, roll-pitch-yaw [rad].
    rpy_BD: list[float] = field(default_factory=lambda: list(_RPY_BD_OPERATOR_BEHIND_ROBOT))
    # true: the rendered force moves the stylus (systems/omni_device.py: the Omni's tip mass and damping
    # and the hand's spring and damper of numerics/haptic_device.py; the script is the hand's set-point).
    # false: the stylus follows its script, whatever it feels.
    device_model: bool = False

    def R_BD(self) -> np.ndarray:
        """The device frame's orientation in the base frame (``rpy_BD``), a 3x3 rotation matrix."""
        return RollPitchYaw(self.rpy_BD).ToRotationMatrix().matrix()


@dataclass
class PlannerConfig:
    """The forecast weighted least-norm differential IK (ForecastWLNDiffIK)."""

    # Redundancy-resolution method, one of TELEOP_METHODS (numerics/methods.py's registry: the thesis's
    # eight, our forecast_new_safety_resolve, and drake_qp, Drake's DifferentialInverseKinematicsIntegrator
    # in place of the thesis's planner). Why this default: docs/rate_mismatch.md §6.
    method: str = "forecast_new_safety_resolve"
    # Planner rate [Hz]; null runs it at the haptic rate, as the thesis did. At most the haptic
    # rate, which it must divide.
    rate_hz: float | None = None
    # Which joint angles each step starts from: "measured" (the angles that came back
    # over the link, the thesis's wiring) or "own_command" (the planner's own last command).
    joint_feedback: str = "own_command"
    # true: when the planner is faster than the robot, the target follows the twist at the
    # planner rate but the IK step runs at the robot's command rate, phased to end just
    # before each command is sent (the robot gets commands as fresh, for a tenth of the
    # work at 1 kHz against 100 Hz); the planner rate must then be a whole multiple of
    # robot.command_rate_hz. A planner no faster than the robot steps every tick anyway.
    solve_at_robot_rate: bool = False
    # When the planner's link ends move, LINK_PHASES (systems/tick_order.py): "tick" (a
    # measurement delivered at a tick is used at the next one, a command leaves one tick after it
    # is computed) or "same_tick" (the thesis's read-compute-send: delivered, used and sent in one tick).
    link_phase: str = "tick"
    # own_command only: rate [1/s] of the correction of the command towards the
    # measured angles, in [0, planner rate], and its speed bound [rad/s], in [0, 4] (Baxter's
    # fastest joint); 0 disables the correction.
    correction_rate: float = 0.5
    max_correction_speed: float = 0.05
    # SR-inverse damping schedule (eq. 3.19) in SI units (thesis: w0 = 2e4, k0 = 570 in cm):
    # w0 [m^3] in (0, 1], k0 [m^2] in [0, 1].
    w0: float = 0.02
    k0: float = 0.057
    # Width of the very-close-to-limit band of conditions 4 and 5 [rad], in [0, 0.5].
    band_rad: float = 0.01
    # A command older than this stops the arm [s]: longer than one haptic period (else every
    # twist is stale), at most 3600 s.
    command_timeout_s: float = 0.2
    # The controlled end-effector frame, also the collision sphere's centre: "gripper" ({side}_gripper,
    # the gripper's base, robot/model.py; not the fingertips' {side}_gripper_tip) or "hand".
    tool: str = "gripper"
    # Anti-windup: the target pose may lead the planner's pose by at most this [m], in (0, 1],
    # [rad], in (0, pi].
    max_target_lead_m: float = 0.05
    max_target_lead_rad: float = 0.25


@dataclass
class LinkConfig:
    """One direction of the operator-robot link (RateMismatchDelay)."""

    # Fixed transport delay [s]; a link delay is not longer than the run (duration_s) nor than
    # MAX_LINK_DELAY_S = 10 s.
    delay_s: float = 0.0
    # Extra delay drawn uniformly in [0, jitter_s] per packet [s], in the same range.
    jitter_s: float = 0.0
    # Probability that a packet is lost (the receiver holds the last value), in [0, 1).
    loss_probability: float = 0.0


@dataclass
class RobotConfig:
    """Baxter's side: command and state rates and the servo timeout (the plant step is ``Scenario.plant``)."""

    # Rate at which the robot accepts joint-position commands [Hz] (Baxter SDK default 100); its
    # period is a whole number of plant steps (so at most 1 / plant.time_step).
    command_rate_hz: float = 100.0
    # Rate at which the robot publishes measured joint angles [Hz], likewise.
    state_rate_hz: float = 100.0
    # No new command for this long makes the robot hold position [s] (Baxter SDK: 0.2): longer
    # than the gap between two commands, max(1 / planner rate, 1 / command_rate_hz).
    command_timeout_s: float = 0.2
    # Bandwidth of each arm joint's critically damped PD position servo [rad/s], in
    # SERVO_BANDWIDTH_RANGE_RAD_S = [5, 100] (the model's gains are made for 25; others are rescaled).
    servo_bandwidth_rad_s: float = 25.0
    # How the measured joint angles ({side}.q_measured, what the operator and the robot side's FK get)
    # are sensed, one of JOINT_SENSING_MODELS: "exact" (default: the plant's angles; every existing log
    # unchanged) or "rethink_spec" (an error uniform within +-0.10 deg, +-0.25 deg near a limit, per
    # joint and state sample, seeded by random_seed: thesis 5.2.3, numerics/joint_sensing.py).
    joint_sensing: str = "exact"


@dataclass
class SafetyConfig:
    """Baxter's own safety: self-collision avoidance and the joint-speed governor (docs/safety.md)."""

    # true: no commanded step brings two non-adjacent robot links' capsules closer than margin_m
    # (Baxter's collision avoidance model; false: the arms pass through each other and the body).
    # Off by default (ours: the basket task's two hands meet inside the margin); every live
    # teleop session and fake-baxter turn it on (jobs/teleop.py, jobs/fake_baxter.py).
    collision_avoidance: bool = False
    # The closest two checked robot links may come [m], in SAFETY_MARGIN_RANGE_M = [0, 0.2].
    margin_m: float = 0.02
    # Pairs closer than margin_m + influence_m are linearized and limited each tick [m], in (0, 0.5]:
    # more than one tick's fastest approach (about 2 x 4 rad/s x 0.01 s x 1 m of lever).
    influence_m: float = 0.1
    # Suppress the avoidance of one arm, as the SDK's suppress_collision_avoidance topic does.
    suppress_right: bool = False
    suppress_left: bool = False
    # true: also each arm against the torso, pedestal and head (their parts' convex hulls) and against
    # its own far links; every live teleop session turns it on (jobs/teleop.py). false (default, ours):
    # the two arms against each other only (the body checks, then with capsules standing 30 to 110 mm
    # off its meshes, held the chapter 6 tasks' reaches near the body: docs/safety.md).
    check_body: bool = False
    # Robot links left out of the checks (e.g. a link whose tool is known to fit), by body name:
    # {side}_upper_shoulder .. {side}_wrist, {side}_gripper_base, the fingers, base, head.
    exclude_links: list[str] = field(default_factory=list)
    # true: the joint servo's reference moves at most at each joint's speed limit, plant step by
    # plant step (Baxter's joint controller); false: the 100 Hz command steps straight to the PD.
    # Off by default until the published runs are remade with it (ours: it changes every log; the
    # default run's tracking goes from 2.2 to 3.0 mm max, its lag from 20 to 30 ms: docs/safety.md).
    speed_governor: bool = False
    # true: an impact on an arm (a joint's external torque, estimated by a momentum observer on the
    # measured joint state, above impact_threshold_Nm) stops it for impact_hold_s (Baxter's contact
    # safety, systems/contact_safety.py). Off by default; every live teleop session and fake-baxter
    # turn it on.
    contact_safety: bool = False
    # Suppress one arm's contact safety, as the SDK's suppress_contact_safety topic does.
    suppress_contact_right: bool = False
    suppress_contact_left: bool = False
    # The trip level of each joint's estimated external torque, s0 .. w2 [N m], each in (0, 100]
    # (ours: half of each joint's effort limit, 50 50 50 50 15 15 15 N m; a fifth tripped on the chapter 6
    # bottle grasps: docs/safety.md has the tasks' peaks against both).
    impact_threshold_Nm: list[float] = field(default_factory=lambda: [25.0, 25.0, 25.0, 25.0, 7.5, 7.5, 7.5])
    # How long a trip holds the arm [s], in [0, 10] (the SDK wiki: it "comes to a stop for 2 seconds
    # before attempting to move again").
    impact_hold_s: float = 2.0
    # The momentum observer's gain K [1/s] (its residual is the external torque low-passed with time
    # constant 1 / K), in (0, 1 / plant.time_step] (ours: 100, one command period).
    observer_gain_per_s: float = 100.0


#: Range of SafetyConfig.margin_m [m].
SAFETY_MARGIN_RANGE_M = (0.0, 0.2)


@dataclass
class BoxConfig:
    """An obstacle box (the thesis's Kinect object-pose estimates are boxes)."""

    # Distinct per scenario; letters, digits, '_', '-', '.', '+' (it is a Meshcat path).
    name: str = "box"
    # Box centre in the world (= robot base) frame [m], within 20 m of the base.
    p_WBo_W: list[float] = field(default_factory=lambda: [0.7, 0.0, -0.2])
    # Box orientation in the world frame, roll-pitch-yaw [rad].
    rpy_WB: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    # Half sizes along the box's x, y, z [m], in (0, 20]. The box must not overlap an arm's
    # end-effector sphere at the start (the plant would shove the arm out of it).
    half_extents: list[float] = field(default_factory=lambda: [0.05, 0.05, 0.05])


@dataclass
class CollisionConfig:
    """Collision force feedback (CollisionFeedbackEstimator)."""

    # Sphere radius [m], in (0, 0.5].
    radius_m: float = 0.04
    # "constant" (the thesis's force on contact) or "spring" (stiffness times penetration).
    # The force [N] in (0, 3.3] (the Omni's peak), the stiffness [N/m] in (0, 1e5].
    force_model: str = "spring"
    constant_force_N: float = 0.88
    stiffness_N_per_m: float = 100.0
    # Saturation of the total force [N], in (0, 3.3] (the Omni's peak).
    max_force_N: float = 3.3
    # One of COLLISION_ESTIMATORS: "sphere_box" (the thesis's: the sphere against the obstacle boxes)
    # or "scene_graph" (the sphere against every non-robot geometry, scene and boxes, by SceneGraph's
    # signed distance; the scene's target objects excepted); same force models either way.
    estimator: str = "sphere_box"
    # Where the force the Omni renders is computed, one of FORCE_RENDER_SIDES. "operator" (the local
    # wall): at the Omni's rate on the operator side, the sphere at the planner's commanded tool
    # position against the scenario's boxes (the boxes are static and known to both sides: they are
    # the "last received geometry"); sphere_box only. "robot": the robot side's force from the measured
    # joints, back over the feedback link. Either way the robot side computes and sends its force and
    # distance (the range display, the logs). Empty (default): "operator" for sphere_box, "robot" for
    # scene_graph. Why: docs/force_feedback_stability.md, "In the teleoperation diagram: rate control".
    render_at: str = ""
    # One of OBSTACLE_SOURCES: the sphere_box estimator's boxes are the scenario's obstacles ("scenario",
    # the true boxes) or the Kinect's estimate ("kinect": needs kinect.enabled, estimator sphere_box, and
    # the force computed on the robot side, where the estimate is).
    obstacles_from: str = "scenario"

    def force_side(self) -> str:
        """Where the rendered force is computed, the default resolved: "operator" or "robot"."""
        if self.render_at:
            return self.render_at
        if self.obstacles_from == "kinect":  # the operator side knows only the scenario's boxes
            return "robot"
        return "operator" if self.estimator == "sphere_box" else "robot"


@dataclass
class PoseConfig:
    """A pose in the world (= robot base) frame: position [m] and roll-pitch-yaw [rad]."""

    xyz: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    rpy: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])


#: The Kinect's default mount (ours; the thesis does not say): on a tripod across the table from the
#: robot, 2 m in front of its base and 0.55 m above it, looking back at (0.75, 0, -0.1) m, the table's
#: middle between the hands, so the table, the objects on it, both hands and the torso are in view.
KINECT_P_WK = [2.3, 0.0, 0.9]
KINECT_TARGET_W = [0.7, 0.0, 0.0]


@dataclass
class KinectConfig:
    """A world-mounted Kinect v1 (640 x 480 at 30 Hz) and the object pose estimator on its point cloud."""

    # true: the Kinect, its depth model (systems/kinect_depth.py) and the estimator run (off: today's speed).
    enabled: bool = False
    # The camera frame K in the world: z along the optical axis, x to the image's right, y down.
    X_WK: PoseConfig = field(
        default_factory=lambda: PoseConfig(xyz=list(KINECT_P_WK), rpy=look_at_rpy(KINECT_P_WK, KINECT_TARGET_W))
    )
    # Disparity noise sigma_d [1/8 px raw units], in [0, 10] (0.565: 4 cm at 5 m, Khoshelham and Oude
    # Elberink 2012); the usable range [m], 0 < min_depth_m < max_depth_m <= 10.
    sigma_disparity: float = 0.565
    min_depth_m: float = 0.8
    max_depth_m: float = 4.0
    # Pixels within edge_width_px [px] (in [0, 20]) of a depth step are invalid; colours darker than
    # dark_luminance (relative luminance, in [0, 1]) return no depth.
    edge_width_px: int = 1
    dark_luminance: float = 0.05
    # A frame comes out this many 1/30 s frames late, in [0, 30] (ours: one frame, 33 ms).
    latency_frames: int = 1
    # The object pose estimator's rate [Hz], in (0, 30] (the Kinect's frames).
    estimator_rate_hz: float = 10.0


@dataclass
class SceneModelConfig:
    """A static model of the scene (table, cabinet, ...), welded to the world by its model frame."""

    # A model file of models/scenes/ (its name, e.g. table.sdf), SDFormat.
    file: str = ""
    # Names the model instance; distinct within the scene (letters, digits, '_', '-', '.', '+').
    name: str = ""
    # The model frame's pose in the world; the model must not overlap the robot at the start.
    X_WM: PoseConfig = field(default_factory=PoseConfig)
    # Bodies of this model the task means to touch (a door it opens, by body name): as for a target
    # object, touching them is no collision, they give no force feedback, and an operator watches them.
    targets: list[str] = field(default_factory=list)


@dataclass
class SceneObjectConfig:
    """A free object of the scene (a bottle, a basket): one rigid body with mass and friction."""

    # A single-body model file of models/scenes/ (e.g. bottle_white.sdf).
    file: str = ""
    # Names the model instance; distinct within the scene.
    name: str = ""
    # Its initial pose, not overlapping anything (resting on something is fine), within an arm's reach.
    X_WO: PoseConfig = field(default_factory=PoseConfig)
    # true: the object the task grasps: touching it is no collision and it gives no force feedback.
    target: bool = False


@dataclass
class SceneConfig:
    """A task scene (chapter 6): static models and free objects, added to the robot's plant."""

    models: list[SceneModelConfig] = field(default_factory=list)
    objects: list[SceneObjectConfig] = field(default_factory=list)


@dataclass
class CameraConfig:
    """One of Baxter's cameras, rendered by Drake's RgbdSensor (stations/cameras.py, docs/cameras.md).

    Defaults are Baxter's own cameras as the SDK opens them (baxter_interface CameraController:
    320 x 200 at 20 fps) with the official description's 80 degree horizontal field of view."""

    # One of CAMERA_NAMES: the official frame it sits at (head_camera turns with head_pan); distinct.
    name: str = "right_hand_camera"
    # Image width and height [pixels], in CAMERA_WIDTH_RANGE = [16, 1920] and CAMERA_HEIGHT_RANGE = [16, 1200].
    width: int = 320
    height: int = 200
    # Horizontal field of view [rad], in CAMERA_FOV_RANGE_RAD = [0.05, 2.5] (square pixels, centred
    # principal point; the vertical one follows from the aspect).
    fov_x_rad: float = 1.3962634
    # Frame rate [Hz], in (0, 60]: the images are rendered once per frame period (from t = 0).
    rate_hz: float = 20.0
    # The view's tilt below the camera frame's z axis (about the image's horizontal axis) [rad], in
    # [-pi/2, pi/2]; null: the description's Gazebo sensors' (0 on the hands, 0.771 on the head).
    tilt_rad: float | None = None
    # Clipping (and depth) range [m]: near in [0.001, 1], far in (near, 100]. The near plane is ours:
    # 0.05 m clears our closed screen mesh, whose shell encloses the head camera's lens (0.04 at the defaults).
    near_m: float = 0.05
    far_m: float = 10.0
    # true: also a depth image (camera.{name}.depth, metres along the view axis), one more render a frame.
    depth: bool = False


@dataclass
class ArmConfig:
    """One teleoperated arm and the stylus script that drives it."""

    # "right" or "left".
    side: str = "right"
    # Initial joint angles s0..w2 [rad] (default: Baxter's neutral pose).
    q0: list[float] = field(default_factory=lambda: READY_POSE["right"].tolist())
    # The scripted operator on this arm's Omni.
    stylus: StylusScriptConfig = field(default_factory=StylusScriptConfig)


@dataclass
class Scenario:
    """A teleoperation run: which arms, the operator's scripts, rates, delays, planner, scene."""

    # Names the run and its default output folder out/<name>: 1 to 128 letters, digits, '_', '-',
    # '.' or '+', starting with a letter or digit (so it cannot leave the folder).
    name: str = "teleop"
    # Simulated time [s], in (0, 3600]; at least 8 log samples (8 / log_rate_hz) for the summary,
    # and at most 250 000 log samples (duration_s x log_rate_hz) per arm.
    duration_s: float = 10.0
    # Seeds every random draw of the run (link jitter and loss): an integer >= 0.
    random_seed: int = 0
    arms: list[ArmConfig] = field(default_factory=lambda: [ArmConfig()])
    omni: OmniConfig = field(default_factory=OmniConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    # Operator -> robot (joint commands) and robot -> operator (joint angles, force).
    command_link: LinkConfig = field(default_factory=LinkConfig)
    feedback_link: LinkConfig = field(default_factory=LinkConfig)
    robot: RobotConfig = field(default_factory=RobotConfig)
    # Baxter's own safety (self-collision avoidance, speed governor).
    safety: SafetyConfig = field(default_factory=SafetyConfig)
    obstacles: list[BoxConfig] = field(default_factory=list)
    collision: CollisionConfig = field(default_factory=CollisionConfig)
    # The task scene (models/scenes/); empty: nothing but the obstacle boxes.
    scene: SceneConfig = field(default_factory=SceneConfig)
    # The world-mounted Kinect and the object pose estimator (off by default).
    kinect: KinectConfig = field(default_factory=KinectConfig)
    # Rate of the logs the simulate command writes [Hz], at most 1 / plant.time_step.
    log_rate_hz: float = 200.0
    # Drake's MultibodyPlant settings (as in Drake's hardware_sim): time_step [s] in [1e-4, 0.05]
    # (discrete only: every system here is sampled), contact_model, discrete_contact_approximation, ...
    plant: MultibodyPlantConfig = field(default_factory=default_plant_config)
    # true: both arms follow the first arm's device as one rigid body, keeping their relative pose
    # (``teleop --mode coupled``; its recordings replay with it). Needs two arms and
    # omni.control_frame "base".
    coupled_arms: bool = False
    # Cameras on the robot (CameraConfig, at most one per name); empty (default): nothing is rendered
    # and no renderer is built.
    cameras: list[CameraConfig] = field(default_factory=list)
    # The head pan's commands, each [t_s, target_rad, speed_ratio] (times increasing from 0, target
    # within head_pan's limits +-pi/2, ratio in [0, 1]); empty (default): the head holds at 0. A
    # console session's --record writes them into replay.yaml, so a replay turns the head as the keys did.
    head_pan_commands: list[list[float]] = field(default_factory=list)
    # Drake's Simulator settings: integration_scheme, target_realtime_rate in [0, 1000] (0: as
    # fast as possible; simulate --meshcat runs at 1), publish_every_time_step; start_time 0.
    simulator: SimulatorConfig = field(default_factory=SimulatorConfig)

    @property
    def planner_rate_hz(self) -> float:
        """The planner's rate [Hz], resolving null to the haptic rate."""
        return self.omni.rate_hz if self.planner.rate_hz is None else self.planner.rate_hz


def _fail(field_name: str, message: str):
    raise ConfigurationError(f"scenario field {field_name}: {message}")


def _field(path: str) -> str:
    """The name the shared validators put in front of "must be ...": ``scenario field PATH:``."""
    return f"scenario field {path}:"


def as_flag_error(error: ConfigurationError, flags: dict[str, str]) -> ConfigurationError:
    """``error`` ("scenario field PATH: ...") with PATH replaced by the option that set it
    (``flags``: field path -> e.g. "--haptic-hz 1e9"), so a user sees the flag they gave, not an
    internal field name; unchanged for other fields."""
    text = str(error)
    for path, flag in flags.items():
        prefix = f"scenario field {path}: "
        if text.startswith(prefix):
            return ConfigurationError(f"{flag}: {text[len(prefix) :]}")
    return error


def _within(check, value, path: str, why: str = "", **kwargs):
    """``check(value, name="scenario field PATH:", **kwargs)``, a validator of drake_baxter.validation,
    with the range's reason appended to its message."""
    try:
        return check(value, name=_field(path), **kwargs)
    except ConfigurationError as error:
        raise ConfigurationError(f"{error} ({why})" if why else str(error)) from None


def _overlap_at_start(scenario: Scenario) -> None:
    """Refuses an obstacle that overlaps an arm's end-effector sphere at q0: the estimator would
    report contact from t = 0 and the plant would shove the arm out of the box."""
    if not scenario.obstacles:
        return
    boxes = oriented_boxes(scenario)
    for i, arm in enumerate(scenario.arms):
        p = BaxterArm(arm.side, tool=scenario.planner.tool).fk(arm.q0)[:3, 3]
        for j, box in enumerate(boxes):
            contact = sphere_box_contact(p, scenario.collision.radius_m, box)
            if contact.signed_distance < 0.0:
                _fail(
                    f"obstacles[{j}]",
                    f"box {box.name!r} {'encloses' if contact.region == 'inside' else 'overlaps'} "
                    f"the {arm.side} end-effector sphere (arms[{i}].q0, collision.radius_m = "
                    f"{scenario.collision.radius_m} m) by {-contact.signed_distance * 1000:.1f} mm at the start; "
                    "move the box or the arm's q0 so they start apart",
                )


def oriented_boxes(scenario: Scenario) -> list[OrientedBox]:
    """The scenario's obstacles as collision-feedback boxes."""
    return [OrientedBox.from_xyz_rpy(box.name, box.p_WBo_W, box.rpy_WB, box.half_extents) for box in scenario.obstacles]


def validate(scenario: Scenario) -> Scenario:
    """Checks every field against its type and physical range (the schema's comments), and the
    combinations the diagram needs; raises ConfigurationError naming the first bad field by its
    path ("scenario field omni.rate_hz: ..."). Returns ``scenario``."""
    if not isinstance(scenario, Scenario):
        raise ConfigurationError(f"a scenario must be a Scenario, got {type(scenario).__name__}")
    _check_instance_types(scenario, Scenario, "")  # a wrong-typed section is named, not an AttributeError
    _check_rates(scenario)
    _check_omni(scenario.omni)
    _check_planner(scenario)
    _check_plant_and_simulator(scenario)
    _check_links_and_divisors(scenario)
    _check_arms(scenario)
    _check_obstacles(scenario)
    _check_collision(scenario.collision)
    _overlap_at_start(scenario)
    _validate_scene(scenario)
    _validate_cameras(scenario)
    _validate_head_pan_commands(scenario)
    _validate_kinect(scenario)
    return scenario


def _check_rates(scenario: Scenario) -> None:
    """The name and seed, then the rates and steps (the other ranges are stated in terms of them)."""
    if not isinstance(scenario.name, str) or not SCENARIO_NAME_PATTERN.fullmatch(scenario.name):
        _fail(
            "name",
            f"must be 1 to 128 letters, digits, '_', '-', '.' or '+', starting with a letter or digit "
            f"(it names the output folder), got {scenario.name!r}",
        )
    omni, planner, robot, plant = scenario.omni, scenario.planner, scenario.robot, scenario.plant
    _within(whole_number, scenario.random_seed, "random_seed", minimum=0, maximum=2**63 - 1)
    # Rates and steps first: the other ranges are stated in terms of them.
    _within(
        positive_finite,
        omni.rate_hz,
        "omni.rate_hz",
        maximum=OMNI_MAX_RATE_HZ,
        why="no haptic device samples faster than a few kHz; the Omni's servo loop runs at 1 kHz",
    )
    _within(positive_finite, plant.time_step, "plant.time_step", maximum=PLANT_STEP_RANGE_S[1])
    if plant.time_step < PLANT_STEP_RANGE_S[0]:
        _fail(
            "plant.time_step",
            f"must be at least {PLANT_STEP_RANGE_S[0]:g} s, got {plant.time_step!r} (a shorter "
            "step only multiplies the work: the servo and every sampled system are slower)",
        )
    plant_rate = 1.0 / plant.time_step
    _within(
        positive_finite,
        scenario.log_rate_hz,
        "log_rate_hz",
        maximum=plant_rate,
        why=f"a log faster than the plant step ({plant_rate:g} Hz) records the same state twice",
    )
    _within(
        positive_finite,
        scenario.duration_s,
        "duration_s",
        maximum=MAX_DURATION_S,
        why="longer runs belong in several scenarios",
    )
    samples = scenario.duration_s * scenario.log_rate_hz
    if samples < MIN_LOG_SAMPLES:
        _fail(
            "duration_s",
            f"{scenario.duration_s!r} s at log_rate_hz = {scenario.log_rate_hz:g} Hz gives "
            f"{int(samples) + 1} log samples; the summary needs at least {MIN_LOG_SAMPLES} "
            f"(duration_s >= {MIN_LOG_SAMPLES / scenario.log_rate_hz:g} s)",
        )
    if samples > MAX_LOG_SAMPLES:
        _fail(
            "duration_s",
            f"duration_s x log_rate_hz = {samples:.3g} log samples per arm is more than "
            f"{MAX_LOG_SAMPLES} (about 0.5 GB of logs per arm); shorten the run or lower log_rate_hz",
        )
    for name in ("command_rate_hz", "state_rate_hz"):
        _within(
            positive_finite,
            getattr(robot, name),
            f"robot.{name}",
            maximum=plant_rate,
            why=f"the robot side runs on the plant's clock, 1 / plant.time_step = {plant_rate:g} Hz",
        )
    _within(choice, robot.joint_sensing, "robot.joint_sensing", choices=tuple(JOINT_SENSING_MODELS))
    low, high = SERVO_BANDWIDTH_RANGE_RAD_S
    if not low <= _within(positive_finite, robot.servo_bandwidth_rad_s, "robot.servo_bandwidth_rad_s", maximum=high):
        _fail(
            "robot.servo_bandwidth_rad_s", f"must be in [{low:g}, {high:g}] rad/s, got {robot.servo_bandwidth_rad_s!r}"
        )
    if planner.rate_hz is not None:
        _within(
            positive_finite,
            planner.rate_hz,
            "planner.rate_hz",
            maximum=omni.rate_hz,
            why="the planner decimates the haptic stream",
        )


def _check_omni(omni: OmniConfig) -> None:
    """The Omni's gains, speed limits, control frame, device frame and device model."""
    for name, maximum in (
        ("linear_gain", MAX_GAIN_PER_S),
        ("angular_gain", MAX_GAIN_PER_S),
        ("max_linear_speed", MAX_LINEAR_SPEED_M_S),
        ("max_angular_speed", MAX_ANGULAR_SPEED_RAD_S),
    ):
        _within(positive_finite, getattr(omni, name), f"omni.{name}", maximum=maximum)
    _within(choice, omni.control_frame, "omni.control_frame", choices=CONTROL_FRAMES)
    _within(finite_vector, omni.rpy_BD, "omni.rpy_BD", size=3)
    if not isinstance(omni.device_model, bool):
        _fail("omni.device_model", f"must be true or false, got {omni.device_model!r}")


def _check_planner(scenario: Scenario) -> None:
    """The planner's choices and ranges, and both command timeouts against the command gaps."""
    omni, planner, robot = scenario.omni, scenario.planner, scenario.robot
    _within(choice, planner.method, "planner.method", choices=TELEOP_METHODS)
    _within(choice, planner.joint_feedback, "planner.joint_feedback", choices=JOINT_FEEDBACK)
    _within(choice, planner.tool, "planner.tool", choices=tuple(TOOL_L6))
    _within(choice, planner.link_phase, "planner.link_phase", choices=LINK_PHASES)
    if not isinstance(planner.solve_at_robot_rate, bool):
        _fail("planner.solve_at_robot_rate", f"must be true or false, got {planner.solve_at_robot_rate!r}")
    _within(positive_finite, planner.w0, "planner.w0", maximum=1.0, why="Baxter's manipulability is below 0.1 m^3")
    _within(nonnegative_finite, planner.k0, "planner.k0", maximum=1.0)
    _within(nonnegative_finite, planner.band_rad, "planner.band_rad", maximum=0.5)
    _within(
        nonnegative_finite,
        planner.correction_rate,
        "planner.correction_rate",
        maximum=scenario.planner_rate_hz,
        why="a pull faster than the planner rate overshoots in one tick",
    )
    _within(
        nonnegative_finite,
        planner.max_correction_speed,
        "planner.max_correction_speed",
        maximum=float(np.max(spec.arm_limits().velocity)),
        why="Baxter's fastest joint speed limit",
    )
    _within(positive_finite, planner.max_target_lead_m, "planner.max_target_lead_m", maximum=1.0)
    _within(positive_finite, planner.max_target_lead_rad, "planner.max_target_lead_rad", maximum=math.pi)
    # A timeout no longer than the gap between two fresh commands stops the arm on every tick.
    haptic_period = 1.0 / omni.rate_hz
    _within(positive_finite, planner.command_timeout_s, "planner.command_timeout_s", maximum=MAX_DURATION_S)
    if planner.command_timeout_s <= haptic_period:
        _fail(
            "planner.command_timeout_s",
            f"{planner.command_timeout_s!r} s is not longer than the haptic period "
            f"1/omni.rate_hz = {haptic_period:g} s: every twist would be stale",
        )
    command_gap = max(1.0 / scenario.planner_rate_hz, 1.0 / robot.command_rate_hz)
    _within(positive_finite, robot.command_timeout_s, "robot.command_timeout_s", maximum=MAX_DURATION_S)
    if robot.command_timeout_s <= command_gap:
        _fail(
            "robot.command_timeout_s",
            f"{robot.command_timeout_s!r} s is not longer than the gap between two "
            f"commands, max(1/planner rate, 1/robot.command_rate_hz) = {command_gap:g} s: "
            "the robot would hold position between every two commands",
        )


def _check_plant_and_simulator(scenario: Scenario) -> None:
    """Drake's plant and simulator settings."""
    plant = scenario.plant
    _within(choice, plant.contact_model, "plant.contact_model", choices=CONTACT_MODELS)
    _within(
        choice,
        plant.discrete_contact_approximation,
        "plant.discrete_contact_approximation",
        choices=DISCRETE_CONTACT_APPROXIMATIONS,
    )
    _within(
        choice,
        plant.contact_surface_representation,
        "plant.contact_surface_representation",
        choices=CONTACT_SURFACE_REPRESENTATIONS,
    )
    _within(positive_finite, plant.penetration_allowance, "plant.penetration_allowance", maximum=1.0)
    _within(positive_finite, plant.stiction_tolerance, "plant.stiction_tolerance", maximum=1.0)
    _within(nonnegative_finite, plant.sap_near_rigid_threshold, "plant.sap_near_rigid_threshold", maximum=10.0)
    simulator = scenario.simulator
    _within(choice, simulator.integration_scheme, "simulator.integration_scheme", choices=INTEGRATION_SCHEMES)
    _within(positive_finite, simulator.max_step_size, "simulator.max_step_size", maximum=1.0)
    _within(positive_finite, simulator.accuracy, "simulator.accuracy", maximum=1.0)
    if simulator.start_time != 0.0:
        _fail(
            "simulator.start_time",
            f"must be 0 (the stylus script, the links and the logs are timed from t = 0), got {simulator.start_time!r}",
        )
    _within(nonnegative_finite, simulator.target_realtime_rate, "simulator.target_realtime_rate", maximum=1000.0)


def _check_links_and_divisors(scenario: Scenario) -> None:
    """Both links' delays and losses, and the rates the wiring needs to divide evenly."""
    omni, planner, robot, plant = scenario.omni, scenario.planner, scenario.robot, scenario.plant
    plant_rate = 1.0 / plant.time_step
    for link_name in ("command_link", "feedback_link"):
        link = getattr(scenario, link_name)
        longest = min(MAX_LINK_DELAY_S, scenario.duration_s)
        for name in ("delay_s", "jitter_s"):
            _within(
                nonnegative_finite,
                getattr(link, name),
                f"{link_name}.{name}",
                maximum=longest,
                why=f"a link delay is not longer than the run (duration_s) nor than {MAX_LINK_DELAY_S:g} s",
            )
        _within(nonnegative_finite, link.loss_probability, f"{link_name}.loss_probability", maximum=1.0)
        if link.loss_probability >= 1.0:
            _fail(
                f"{link_name}.loss_probability",
                f"must be in [0, 1), got {link.loss_probability!r} (a link that loses every packet delivers nothing)",
            )
    # Rates the wiring needs to divide evenly: the planner decimates the haptic
    # stream, and the robot side runs on the plant's clock.
    if not is_whole_multiple(omni.rate_hz, scenario.planner_rate_hz):
        _fail(
            "planner.rate_hz",
            f"the haptic rate {omni.rate_hz} Hz must be an integer multiple of the "
            f"planner rate {scenario.planner_rate_hz} Hz",
        )
    if (
        planner.solve_at_robot_rate
        and scenario.planner_rate_hz > robot.command_rate_hz
        and not is_whole_multiple(scenario.planner_rate_hz, robot.command_rate_hz)
    ):
        _fail(
            "planner.solve_at_robot_rate",
            f"the planner rate {scenario.planner_rate_hz} Hz must be a whole "
            f"multiple of robot.command_rate_hz = {robot.command_rate_hz} Hz",
        )
    for name in ("command_rate_hz", "state_rate_hz"):
        rate = getattr(robot, name)
        if not is_whole_multiple(plant_rate, rate):
            _fail(
                f"robot.{name}",
                f"its period 1/{rate} s must be an integer multiple of the plant "
                f"step plant.time_step = {plant.time_step} s",
            )


def _check_arms(scenario: Scenario) -> None:
    """The driven arms: sides, start poses within the limits, styluses; coupled_arms."""
    omni = scenario.omni
    if not isinstance(scenario.arms, list) or not scenario.arms:
        _fail("arms", "must name at least one arm")
    sides = [arm.side for arm in scenario.arms]
    for i, arm in enumerate(scenario.arms):
        _within(choice, arm.side, f"arms[{i}].side", choices=spec.SIDES)
        q0 = _within(finite_vector, arm.q0, f"arms[{i}].q0", size=7)
        try:
            spec.arm_limits().check_within(q0, what=f"arms[{i}].q0")
        except ConfigurationError as error:
            _fail(f"arms[{i}].q0", str(error))
        try:
            ScriptedStylus.from_config(arm.stylus)
            if arm.stylus.recording:
                if arm.stylus.keyframes != [StylusKeyframe()] or arm.stylus.buttons or arm.stylus.nan_intervals:
                    raise ConfigurationError(
                        "a recording replaces the keyframes, buttons and nan_intervals: give one or the other"
                    )
                RecordedStylus(arm.stylus.recording, arm.side, rate_hz=omni.rate_hz)
        except ConfigurationError as error:
            _fail(f"arms[{i}].stylus", str(error))
    if len(set(sides)) != len(sides):
        _fail("arms", f"each side may appear once, got {sides}")
    _validate_safety(scenario.safety)
    if scenario.safety.observer_gain_per_s * scenario.plant.time_step > 1.0:
        _fail(
            "safety.observer_gain_per_s",
            f"must be at most 1 / plant.time_step = {1.0 / scenario.plant.time_step:g} "
            f"1/s (the observer samples every plant step), got {scenario.safety.observer_gain_per_s!r}",
        )
    if not isinstance(scenario.coupled_arms, bool):
        _fail("coupled_arms", f"must be true or false, got {scenario.coupled_arms!r}")
    if scenario.coupled_arms and (len(sides) != 2 or omni.control_frame != "base"):
        _fail("coupled_arms", "needs two arms and omni.control_frame: base (one twist in the base frame moves both)")


def _check_obstacles(scenario: Scenario) -> None:
    """The obstacle boxes: names, poses, sizes."""
    names = [box.name for box in scenario.obstacles]
    for i, box in enumerate(scenario.obstacles):
        _named_pose(f"obstacles[{i}]", box.name, "box in Meshcat", box.p_WBo_W, "p_WBo_W", box.rpy_WB, "rpy_WB")
        half = _within(finite_vector, box.half_extents, f"obstacles[{i}].half_extents", size=3)
        if np.any(half <= 0) or np.any(half > MAX_OBSTACLE_DISTANCE_M):
            _fail(
                f"obstacles[{i}].half_extents",
                f"must each be > 0 and <= {MAX_OBSTACLE_DISTANCE_M:g} m, got {box.half_extents!r}",
            )
    if len(set(names)) != len(names):
        _fail("obstacles", f"box names must be distinct, got {names}")


def _check_collision(collision: CollisionConfig) -> None:
    """The collision feedback's model, ranges, estimator and where the force is rendered."""
    _within(choice, collision.force_model, "collision.force_model", choices=FORCE_MODELS)
    _within(positive_finite, collision.radius_m, "collision.radius_m", maximum=0.5)
    _within(
        positive_finite,
        collision.max_force_N,
        "collision.max_force_N",
        maximum=OMNI_PEAK_FORCE_N,
        why="the Omni's peak force",
    )
    _within(
        positive_finite,
        collision.constant_force_N,
        "collision.constant_force_N",
        maximum=OMNI_PEAK_FORCE_N,
        why="the Omni's peak force",
    )
    _within(
        positive_finite,
        collision.stiffness_N_per_m,
        "collision.stiffness_N_per_m",
        maximum=MAX_RENDERED_STIFFNESS_N_PER_M,
    )
    _within(choice, collision.estimator, "collision.estimator", choices=COLLISION_ESTIMATORS)
    if collision.render_at != "":
        _within(choice, collision.render_at, "collision.render_at", choices=FORCE_RENDER_SIDES)
    if collision.render_at == "operator" and collision.estimator != "sphere_box":
        _fail(
            "collision.render_at",
            f"operator needs collision.estimator: sphere_box (the local wall knows only "
            f"the scenario's boxes), got {collision.estimator!r}",
        )


def _validate_cameras(scenario: Scenario) -> None:
    """Each camera's name, image size, field of view, rate and clipping range (CameraConfig's ranges)."""
    if not isinstance(scenario.cameras, list):
        _fail("cameras", f"must be a list of cameras, got {scenario.cameras!r}")
    names = []
    for i, camera in enumerate(scenario.cameras):
        path = f"cameras[{i}]"
        names.append(_within(choice, camera.name, f"{path}.name", choices=CAMERA_NAMES))
        for name, (low, high) in (("width", CAMERA_WIDTH_RANGE), ("height", CAMERA_HEIGHT_RANGE)):
            _within(whole_number, getattr(camera, name), f"{path}.{name}", minimum=low, maximum=high)
        low, high = CAMERA_FOV_RANGE_RAD
        if _within(positive_finite, camera.fov_x_rad, f"{path}.fov_x_rad", maximum=high) < low:
            _fail(f"{path}.fov_x_rad", f"must be in [{low:g}, {high:g}] rad, got {camera.fov_x_rad!r}")
        _within(
            positive_finite,
            camera.rate_hz,
            f"{path}.rate_hz",
            maximum=MAX_CAMERA_RATE_HZ,
            why="frames per second, at most 60: no webcam of the thesis's time nor Baxter's streams faster",
        )
        if camera.tilt_rad is not None:
            if abs(_within(finite_real, camera.tilt_rad, f"{path}.tilt_rad")) > math.pi / 2:
                _fail(f"{path}.tilt_rad", f"must be in [-pi/2, pi/2] rad, got {camera.tilt_rad!r}")
        low, high = CAMERA_NEAR_RANGE_M
        if _within(positive_finite, camera.near_m, f"{path}.near_m", maximum=high) < low:
            _fail(f"{path}.near_m", f"must be in [{low:g}, {high:g}] m, got {camera.near_m!r}")
        if _within(positive_finite, camera.far_m, f"{path}.far_m", maximum=MAX_CAMERA_FAR_M) <= camera.near_m:
            _fail(f"{path}.far_m", f"must be beyond near_m = {camera.near_m:g} m, got {camera.far_m!r}")
        if not isinstance(camera.depth, bool):
            _fail(f"{path}.depth", f"must be true or false, got {camera.depth!r}")
    if len(set(names)) != len(names):
        _fail("cameras", f"each camera may appear once, got {names}")


def _validate_head_pan_commands(scenario: Scenario) -> None:
    """Each head-pan command's time (increasing, within the duration's range), target (the joint's
    limits) and speed ratio ([0, 1])."""
    commands = scenario.head_pan_commands
    if not isinstance(commands, list):
        _fail("head_pan_commands", f"must be a list of [t_s, target_rad, speed_ratio], got {commands!r}")
    previous = -math.inf
    lower, upper = spec.HEAD_PAN_LIMITS
    for i, row in enumerate(commands):
        path = f"head_pan_commands[{i}]"
        if not isinstance(row, list) or len(row) != 3:
            _fail(path, f"must be [t_s, target_rad, speed_ratio], got {row!r}")
        t, target, ratio = (_within(finite_real, value, path) for value in row)
        if not (0.0 <= t <= MAX_DURATION_S) or t <= previous:
            _fail(path, f"time {t!r} s must be in [0, {MAX_DURATION_S:g}] and after the previous command's")
        if not lower - 1e-9 <= target <= upper + 1e-9:
            _fail(path, f"target {target!r} rad is past head_pan's limits [{lower:g}, {upper:g}]")
        if not 0.0 <= ratio <= 1.0:
            _fail(path, f"speed ratio {ratio!r} must be in [0, 1]")
        previous = t


def _validate_kinect(scenario: Scenario) -> None:
    """The kinect section's ranges, and what obstacles_from: kinect needs."""
    kinect, collision = scenario.kinect, scenario.collision
    _within(choice, collision.obstacles_from, "collision.obstacles_from", choices=OBSTACLE_SOURCES)
    if not isinstance(kinect.enabled, bool):
        _fail("kinect.enabled", f"must be true or false, got {kinect.enabled!r}")
    _named_pose("kinect", "kinect", "camera", kinect.X_WK.xyz, "X_WK.xyz", kinect.X_WK.rpy, "X_WK.rpy")
    _within(nonnegative_finite, kinect.sigma_disparity, "kinect.sigma_disparity", maximum=10.0)
    _within(positive_finite, kinect.max_depth_m, "kinect.max_depth_m", maximum=10.0)
    _within(
        positive_finite,
        kinect.min_depth_m,
        "kinect.min_depth_m",
        maximum=kinect.max_depth_m,
        why="below kinect.max_depth_m",
    )
    if kinect.min_depth_m >= kinect.max_depth_m:
        _fail("kinect.min_depth_m", f"must be below kinect.max_depth_m = {kinect.max_depth_m}")
    _within(whole_number, kinect.edge_width_px, "kinect.edge_width_px", minimum=0, maximum=20)
    _within(nonnegative_finite, kinect.dark_luminance, "kinect.dark_luminance", maximum=1.0)
    _within(whole_number, kinect.latency_frames, "kinect.latency_frames", minimum=0, maximum=30)
    _within(
        positive_finite,
        kinect.estimator_rate_hz,
        "kinect.estimator_rate_hz",
        maximum=30.0,
        why="the Kinect gives 30 frames per second",
    )
    if collision.obstacles_from == "kinect":
        if not kinect.enabled:
            _fail("collision.obstacles_from", "kinect needs kinect.enabled: true")
        if collision.estimator != "sphere_box":
            _fail(
                "collision.obstacles_from",
                f"kinect needs collision.estimator: sphere_box (the estimate is boxes), got {collision.estimator!r}",
            )
        if collision.render_at == "operator":
            _fail(
                "collision.render_at",
                "operator cannot use obstacles_from: kinect (the estimate is on the robot "
                "side); leave it empty or say robot",
            )


def _validate_safety(safety: SafetyConfig) -> None:
    for name in (
        "collision_avoidance",
        "check_body",
        "suppress_right",
        "suppress_left",
        "speed_governor",
        "contact_safety",
        "suppress_contact_right",
        "suppress_contact_left",
    ):
        if not isinstance(getattr(safety, name), bool):
            _fail(f"safety.{name}", f"must be true or false, got {getattr(safety, name)!r}")
    _within(
        nonnegative_finite,
        safety.margin_m,
        "safety.margin_m",
        maximum=SAFETY_MARGIN_RANGE_M[1],
        why="a margin is a distance between two links: at least 0, and 0.2 m keeps the arms apart at the midline",
    )
    _within(positive_finite, safety.influence_m, "safety.influence_m", maximum=0.5)
    for name in safety.exclude_links:
        if name not in FITTED_CAPSULES:
            _fail("safety.exclude_links", f"unknown robot link {name!r}; choose from {', '.join(FITTED_CAPSULES)}")
    threshold = _within(finite_vector, safety.impact_threshold_Nm, "safety.impact_threshold_Nm", size=7)
    if not all(0.0 < value <= 100.0 for value in threshold):
        _fail("safety.impact_threshold_Nm", f"each joint's level must be in (0, 100] N m, got {list(threshold)!r}")
    _within(nonnegative_finite, safety.impact_hold_s, "safety.impact_hold_s", maximum=10.0)
    _within(positive_finite, safety.observer_gain_per_s, "safety.observer_gain_per_s", maximum=1e4)


def _named_pose(path: str, name, names_what: str, xyz, xyz_field: str, rpy, rpy_field: str) -> None:
    """An obstacle's or scene entry's name (it names a ``names_what``) and its pose within reach's range."""
    if not isinstance(name, str) or not SCENARIO_NAME_PATTERN.fullmatch(name):
        _fail(
            f"{path}.name",
            f"must be 1 to 128 letters, digits, '_', '-', '.' or '+' (it names the {names_what}), got {name!r}",
        )
    p = _within(finite_vector, xyz, f"{path}.{xyz_field}", size=3)
    if np.linalg.norm(p) > MAX_OBSTACLE_DISTANCE_M:
        _fail(
            f"{path}.{xyz_field}",
            f"{p.tolist()} is more than {MAX_OBSTACLE_DISTANCE_M:g} m from the robot's base, far beyond its reach",
        )
    _within(finite_vector, rpy, f"{path}.{rpy_field}", size=3)


def _validate_scene(scenario: Scenario) -> None:
    """The scene's entries (names, poses, files); its start is checked on the run's plant, where the robot
    station is built (robot.scene.check_scene_at_start)."""
    scene = scenario.scene
    entries = [(f"scene.models[{i}]", entry, entry.X_WM, "X_WM") for i, entry in enumerate(scene.models)]
    entries += [(f"scene.objects[{i}]", entry, entry.X_WO, "X_WO") for i, entry in enumerate(scene.objects)]
    for path, entry, pose, pose_name in entries:
        _named_pose(path, entry.name, "model instance", pose.xyz, f"{pose_name}.xyz", pose.rpy, f"{pose_name}.rpy")
        scene_file(entry.file, f"scenario field {path}.file")
    names = [entry.name for _, entry, _, _ in entries]
    if len(set(names)) != len(names):
        _fail("scene", f"model and object names must be distinct, got {names}")
    parts = [part for entry in scene.models for part in entry.targets]
    for i, entry in enumerate(scene.models):
        for part in entry.targets:
            if not isinstance(part, str) or not part:
                _fail(f"scene.models[{i}].targets", f"must be body names, got {part!r}")
    if len(set(parts)) != len(parts) or set(parts) & set(names):
        _fail("scene", f"target bodies must be distinct from each other and from the entry names, got {parts}")


def _schema_fields(schema) -> dict | None:
    """Field name -> type of a dataclass, or of a Drake config struct bound with ``__fields__``; else None."""
    if dataclasses.is_dataclass(schema):
        return get_type_hints(schema)
    fields = getattr(schema, "__fields__", None)
    if isinstance(schema, type) and isinstance(fields, tuple):
        return {item.name: item.type for item in fields}
    return None


def _check_types(value, schema, path: str) -> None:
    """Checks plain YAML data against the schema (our dataclasses and Drake's config structs),
    naming the first bad field by its path."""
    where = path or "<root>"
    hints = _schema_fields(schema)
    if hints is not None:
        if not isinstance(value, dict):
            _fail(where, f"must be a mapping of {schema.__name__} fields, got {value!r}")
        for key, item in value.items():
            if key not in hints:
                _fail(f"{path}.{key}" if path else str(key), f"unknown field; {schema.__name__} has {sorted(hints)}")
            _check_types(item, hints[key], f"{path}.{key}" if path else key)
        return
    origin = get_origin(schema)
    if origin is Union:  # Optional[X]
        if value is not None:
            _check_types(value, [a for a in get_args(schema) if a is not type(None)][0], path)
        return
    if origin is list:
        if not isinstance(value, list):
            _fail(where, f"must be a list, got {value!r}")
        for i, item in enumerate(value):
            _check_types(item, get_args(schema)[0], f"{path}[{i}]")
        return
    if schema in (float, int, bool, str) and not _converts(value, schema):
        _fail(where, f"must be of type {schema.__name__}, got {value!r}")


def _check_instance_types(value, schema, path: str) -> None:
    """Checks a Scenario built in Python (not from YAML) section by section: every dataclass or
    Drake config field holds an instance of its type, every list a list of them, naming the first
    wrong one by its path. Scalars are left to validate's range checks, which name them too."""
    hints = _schema_fields(schema)
    if hints is not None:
        if not isinstance(value, schema):
            _fail(path or "<root>", f"must be of type {schema.__name__}, got {type(value).__name__} {value!r:.60}")
        for key, hint in hints.items():
            _check_instance_types(getattr(value, key), hint, f"{path}.{key}" if path else key)
        return
    origin = get_origin(schema)
    if origin is Union:  # Optional[X]
        if value is not None:
            _check_instance_types(value, [a for a in get_args(schema) if a is not type(None)][0], path)
        return
    if origin is list:
        item_schema = get_args(schema)[0]
        if _schema_fields(item_schema) is None:
            return  # a list of numbers (q0, a size): validate checks it
        if not isinstance(value, list):
            _fail(path, f"must be a list of {item_schema.__name__}, got {type(value).__name__} {value!r:.60}")
        for i, item in enumerate(value):
            _check_instance_types(item, item_schema, f"{path}[{i}]")


def _converts(value, schema) -> bool:
    """Whether yaml_load_typed turns this plain YAML scalar into ``schema`` without loss (its rules:
    int -> float, whole float -> int, a number in a string (YAML 1.1 reads 1e7 as one), "true" and
    "false" for bools), and the float fits."""
    if isinstance(value, bool) or schema is bool:
        return value in (True, False, "true", "false") if schema is bool else False
    if schema is str:
        return isinstance(value, str)
    if not isinstance(value, (int, float, str)):
        return False
    try:
        if schema is float:
            float(value)  # raises for a string that is no number, or an int too large for a float
            return True
        return isinstance(value, int) or (isinstance(value, float) and value.is_integer()) or bool(str(int(value)))
    except (ValueError, OverflowError):
        return False


def _typed(text: str, source: str, defaults: Scenario | None) -> Scenario:
    """One YAML document over ``defaults`` (or the schema's defaults): checked by yaml_loading, then
    against the schema, then merged by ``yaml_load_typed`` (lists are replaced whole, as there)."""
    try:
        plain = load_yaml_text(text, source)
    except ConfigurationError as error:  # already "source:line:column: problem"
        raise ConfigurationError(f"malformed scenario {error}") from None
    if plain is None:  # an empty document changes nothing (pydrake would read data="" as no data)
        return copy.deepcopy(defaults) if defaults is not None else Scenario()
    if isinstance(plain, dict):  # yaml_load_typed ignores root keys starting with "_" (anchors, templates)
        plain = {key: value for key, value in plain.items() if not (isinstance(key, str) and key.startswith("_"))}
    try:
        _check_types(plain, Scenario, "")
        return yaml_load_typed(schema=Scenario, data=text, defaults=defaults)
    except ConfigurationError as error:
        raise ConfigurationError(f"malformed scenario {source}: {error}") from None
    except yaml.YAMLError as error:  # pydrake's pure-Python parser refusing what libyaml took
        raise ConfigurationError(f"malformed scenario {format_yaml_error(error, source)}") from None
    except (RuntimeError, TypeError, ValueError, KeyError, AssertionError, OverflowError) as error:
        raise ConfigurationError(f"malformed scenario {source}: {error}") from None


def load_scenario(
    filename: Path | None = None,
    *,
    data: str | None = None,
    overlay: str | None = None,
    overlay_source: str = "--scenario-text",
) -> Scenario:
    """Loads and validates a scenario: a YAML file or string (default: the dual-arm scenario), then
    optionally ``overlay``, YAML text layered over it as Drake's hardware_sim LoadScenario does
    (``yaml_load_typed(data=overlay, defaults=scenario)``: mappings merge field by field, lists
    are replaced whole).

    Every document goes through :func:`drake_baxter.yaml_loading.load_yaml_text` (size, aliases,
    repeated keys, ``file:line:column`` errors) and the schema's types before it is merged, and
    the result through :func:`validate`.

    Raises:
        ConfigurationError: "malformed scenario FILE:LINE:COLUMN: ..." for text that is not a
            scenario, "invalid scenario FILE: scenario field PATH: ..." for a value out of range.
    """
    if filename is not None and data is not None:
        raise ConfigurationError("load_scenario takes a filename or data, not both")
    if filename is None and data is None:
        filename = DEFAULT_SCENARIO
    if filename is not None:
        source = str(filename)
        text = read_yaml_file(filename, what="scenario file")
    else:
        source = "<string>"
        text = data
        if not isinstance(text, str):
            raise ConfigurationError(f"scenario data must be YAML text (a str), got {type(data).__name__}")
    scenario = _typed(text, source, None)
    if overlay is not None:
        scenario = _typed(overlay, overlay_source, scenario)
        source = f"{source} with {overlay_source}"
    if filename is not None:
        for arm in scenario.arms:  # a recording beside its scenario file travels with it
            if isinstance(arm.stylus.recording, str) and arm.stylus.recording:
                arm.stylus.recording = str(Path(filename).parent / Path(arm.stylus.recording).expanduser())
    try:
        return validate(scenario)
    except ConfigurationError as error:
        raise ConfigurationError(f"invalid scenario {source}: {error}") from None


def overlay_scenario(scenario: Scenario, overlay: str | None, overlay_source: str = "--scenario-text") -> Scenario:
    """``scenario`` with ``overlay`` (YAML text) layered over it as :func:`load_scenario`'s overlay, validated
    (the input is not mutated; None: a validated copy)."""
    merged = copy.deepcopy(scenario) if overlay is None else _typed(overlay, overlay_source, scenario)
    try:
        return validate(merged)
    except ConfigurationError as error:
        raise ConfigurationError(f"invalid scenario with {overlay_source}: {error}") from None


def with_overrides(scenario: Scenario, **changes) -> Scenario:
    """A validated copy of ``scenario`` with top-level fields replaced (the input is not mutated)."""
    return validate(dataclasses.replace(scenario, **changes))


def _reduce_drake_config(config):
    """Drake's config structs do not pickle; a scenario crossing to a sweep worker carries them as YAML."""
    return _load_drake_config, (type(config), yaml_dump_typed(config))


def _load_drake_config(schema, text: str):
    return yaml_load_typed(schema=schema, data=text)


for _schema in (MultibodyPlantConfig, SimulatorConfig):
    copyreg.pickle(_schema, _reduce_drake_config)
