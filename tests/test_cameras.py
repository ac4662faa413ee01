"""Baxter's cameras (stations/cameras.py): frames against the official description, images against the
pinhole model, the head pan, determinism, every scene, and bad input."""

import math
import re
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.multibody.tree import BodyIndex
from pydrake.systems.analysis import Simulator

from drake_baxter.errors import ConfigurationError
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.model import READY_POSE
from drake_baxter.scenario import CAMERA_NAMES, CameraConfig, load_scenario
from drake_baxter.stations.cameras import RENDERER_NAME, X_FC, camera_info
from drake_baxter.stations.robot import make_robot_station
from drake_baxter.stations.timing import plan_timing

ROOT = Path(__file__).resolve().parents[1]
TASK_SCENARIOS = sorted((ROOT / "diagrams").glob("task_*.yaml"))
ALL_CAMERAS = "cameras: [{name: right_hand_camera}, {name: left_hand_camera}, {name: head_camera}]"


@pytest.fixture(scope="module")
def official(official_urdf_text):
    """The official description in a plant (its base at the world), with a context."""
    plant = MultibodyPlant(0.0)
    Parser(plant).AddModelsFromString(official_urdf_text, "urdf")
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("base"))
    plant.Finalize()
    return plant, plant.CreateDefaultContext()


def _station(overlay: str, scenario_file=None):
    """The robot station of the scenario with ``overlay``, and a context with the arms at the ready pose."""
    scenario = load_scenario(scenario_file, overlay=overlay)
    station, plant, instances = make_robot_station(scenario, plan_timing(scenario))
    context = station.CreateDefaultContext()
    for side in spec.SIDES:
        plant.SetPositions(plant.GetMyMutableContextFromRoot(context), instances.arms[side], READY_POSE[side])
    return scenario, station, plant, context


def _render(station, context, name: str, port: str = "color"):
    """The image the sensor ``camera.{name}`` renders now (its unsampled output), as an array copy."""
    sensor = station.GetSubsystemByName(f"camera.{name}")
    output = {
        "color": sensor.color_image_output_port(),
        "depth": sensor.depth_image_32F_output_port(),
        "label": sensor.label_image_output_port(),
    }[port]
    return np.array(output.Eval(sensor.GetMyContextFromRoot(context)).data)


def _official_X_WC(official, config: CameraConfig, head_pan: float = 0.0) -> RigidTransform:
    """The camera's optical frame in the world from the official description's frame (and our X_FC)."""
    plant, context = official
    plant.GetJointByName("head_pan").set_angle(context, head_pan)
    for side in spec.SIDES:
        for name, angle in zip(spec.arm_joint_names(side), READY_POSE[side]):
            plant.GetJointByName(name).set_angle(context, angle)
    return plant.GetFrameByName(config.name).CalcPoseInWorld(context) @ X_FC(config)


def _set_head_pan(station, plant, context, angle: float) -> None:
    plant.GetJointByName("head_pan").set_angle(plant.GetMyMutableContextFromRoot(context), angle)


def test_camera_frames_equal_official(baxter_plant, official):
    """Each camera frame's pose in base equals the official description's at 50 random configurations
    (head pan included) to 1e-9."""
    ours, _, ours_context = baxter_plant
    theirs, theirs_context = official
    rng = np.random.default_rng(22)
    joints = ["head_pan", *spec.arm_joint_names("right"), *spec.arm_joint_names("left")]
    for _ in range(50):
        for name in joints:
            joint = ours.GetJointByName(name)
            angle = rng.uniform(joint.position_lower_limits()[0], joint.position_upper_limits()[0])
            joint.set_angle(ours_context, angle)
            theirs.GetJointByName(name).set_angle(theirs_context, angle)
        for name in CAMERA_NAMES:
            X_a = ours.GetFrameByName(name).CalcPoseInWorld(ours_context)
            X_b = theirs.GetFrameByName(name).CalcPoseInWorld(theirs_context)
            assert np.abs(X_a.GetAsMatrix4() - X_b.GetAsMatrix4()).max() < 1e-9, name


def _gazebo_R_FC(urdf_text: str, name: str) -> np.ndarray:
    """The optical frame of the description's Gazebo sensor on frame ``name`` (its camera ``<pose>``
    rpy; a Gazebo camera looks along its x with z up: optical x = -y, y = -z, z = x)."""
    block = re.search(rf'<gazebo reference="{name}">.*?</gazebo>', urdf_text, flags=re.S).group(0)
    pose = [float(v) for v in re.search(r"<pose>(.*?)</pose>", block).group(1).split()]
    R_FG = RollPitchYaw(pose[3:]).ToRotationMatrix().matrix()
    return R_FG @ np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


@pytest.mark.parametrize("name", CAMERA_NAMES)
def test_view_axes_are_the_official_gazebo_sensors(name, official_urdf_text):
    """Each camera's optical axes in its frame (X_FC, default tilt) are those of the description's Gazebo
    camera sensor on that frame, to 1e-9 (the view direction and which way is up in the image)."""
    R_FC = X_FC(CameraConfig(name=name)).rotation().matrix()
    assert np.abs(R_FC - _gazebo_R_FC(official_urdf_text, name)).max() < 1e-9


@given(width=st.integers(16, 1920), height=st.integers(16, 1200), fov_x=st.floats(0.05, 2.5))
def test_intrinsics_are_the_pinhole_of_the_horizontal_fov(width, height, fov_x):
    """Square pixels: fx = fy = (width / 2) / tan(fov_x / 2), principal point at the image centre."""
    info = camera_info(CameraConfig(width=width, height=height, fov_x_rad=fov_x))
    f = 0.5 * width / math.tan(0.5 * fov_x)
    assert info.focal_x() == pytest.approx(f, rel=1e-9) and info.focal_y() == pytest.approx(f, rel=1e-9)
    assert (info.center_x(), info.center_y()) == pytest.approx((width / 2 - 0.5, height / 2 - 0.5))


def _box_overlay(X_WC: RigidTransform, p_CBo, half) -> str:
    """An obstacle box with its axes along the camera's, centred at p_CBo (camera frame)."""
    p = X_WC @ np.asarray(p_CBo, dtype=float)
    rpy = RollPitchYaw(X_WC.rotation()).vector()
    return f"obstacles: [{{name: target, p_WBo_W: {p.tolist()}, rpy_WB: {rpy.tolist()}, half_extents: {list(half)}}}]"


@pytest.mark.parametrize("name, width, height", [("head_camera", 320, 200), ("right_hand_camera", 640, 480)])
def test_box_appears_where_the_pinhole_model_says(name, width, height, official):
    """A box facing the camera at a known pose fills the pixel rectangle the pinhole model projects its
    front face to (1.5 px margins; off-centre right and down, so a flipped image fails), its depth there
    reads the face's distance to 1 mm, and its colour is the box's."""
    config = CameraConfig(name=name, width=width, height=height, depth=True)
    x0, y0, d = 0.06, 0.04, 0.45  # front face centre in the camera frame [m]: right of and below the axis
    a, b, c = 0.05, 0.03, 0.02
    X_WC = _official_X_WC(official, config)
    camera = f"cameras: [{{name: {name}, width: {width}, height: {height}, depth: true}}]\n"
    _, station, _, context = _station(camera + _box_overlay(X_WC, (x0, y0, d + c), (a, b, c)))
    depth = _render(station, context, name, "depth")[..., 0]
    color = _render(station, context, name)[..., :3].astype(int)
    f = 0.5 * width / math.tan(0.5 * config.fov_x_rad)
    u, v = np.meshgrid(np.arange(width), np.arange(height))
    X, Y = (u - (width - 1) / 2) / f * d, (v - (height - 1) / 2) / f * d  # the pixel centre's ray at depth d
    margin = 1.5 * d / f
    inside = (np.abs(X - x0) < a - margin) & (np.abs(Y - y0) < b - margin)
    outside = (np.abs(X - x0) > a + margin) | (np.abs(Y - y0) > b + margin)
    assert inside.sum() > 100
    assert np.abs(depth[inside] - d).max() < 1e-3
    assert np.all(np.abs(depth[outside] - d) > 0.01)
    box = color[inside]
    assert np.all((box[:, 0] > box[:, 1]) & (box[:, 1] > box[:, 2]))  # the obstacles' brown: r > g > b


def test_turning_head_pan_turns_the_head_view(official):
    """A box on the head camera's axis with head_pan at 0.6 rad is at the image centre at its distance
    only when the joint is turned there; at 0 it sits left of the centre (the head turns left)."""
    config = CameraConfig(name="head_camera", depth=True)
    pan, d = 0.6, 0.8
    X_WC = _official_X_WC(official, config, head_pan=pan)
    overlay = "cameras: [{name: head_camera, depth: true}]\n" + _box_overlay(
        X_WC, (0.0, 0.0, d + 0.05), (0.06, 0.06, 0.05)
    )
    _, station, plant, context = _station(overlay)
    centre = (config.height // 2, config.width // 2)
    images = {}
    for angle in (0.0, pan):
        _set_head_pan(station, plant, context, angle)
        images[angle] = (
            _render(station, context, "head_camera", "depth")[..., 0],
            _render(station, context, "head_camera", "label")[..., 0],
        )
    depth, label = images[pan]
    assert abs(depth[centre] - d) < 1e-3
    box_columns = np.nonzero(images[0.0][1] == 0)[1]  # the world body's label: the obstacle box
    assert abs(images[0.0][0][centre] - d) > 0.05
    assert box_columns.size > 0 and box_columns.max() < config.width / 2


def test_renders_are_deterministic():
    """The same state renders the same colour and depth images, in the same station and in a second one
    built from the same scenario, and the held frame after the first sample is that render."""
    overlay = "cameras: [{name: right_hand_camera, depth: true}, {name: head_camera}]"
    scenario, station, plant, context = _station(overlay, TASK_SCENARIOS[0])
    _set_head_pan(station, plant, context, -0.3)
    first = [_render(station, context, c.name) for c in scenario.cameras] + [
        _render(station, context, "right_hand_camera", "depth")
    ]
    again = [_render(station, context, c.name) for c in scenario.cameras] + [
        _render(station, context, "right_hand_camera", "depth")
    ]
    _, other, other_plant, other_context = _station(overlay, TASK_SCENARIOS[0])
    _set_head_pan(other, other_plant, other_context, -0.3)
    elsewhere = [_render(other, other_context, c.name) for c in scenario.cameras] + [
        _render(other, other_context, "right_hand_camera", "depth")
    ]
    for a, b, c in zip(first, again, elsewhere):
        assert a.tobytes() == b.tobytes() == c.tobytes()
    # The station's own port holds the frame sampled at t = 0: the render of the state before the step.
    for i in range(station.num_input_ports()):
        port = station.get_input_port(i)
        port.FixValue(context, np.zeros(port.size()))
    simulator = Simulator(station, context)
    before = station.GetOutputPort("camera.head_camera.rgb").Eval(context).data
    assert not np.any(before)  # blank until the first frame
    simulator.AdvanceTo(0.0)
    held = station.GetOutputPort("camera.head_camera.rgb").Eval(context).data
    assert held.tobytes() == first[1].tobytes()


def _bodies_seen(station, plant, context, name: str) -> set[str]:
    """The names of the bodies the camera shows (MultibodyPlant labels each body's geometry by its index)."""
    labels = np.unique(_render(station, context, name, "label"))
    return {plant.get_body(BodyIndex(int(k))).name() for k in labels if int(k) < plant.num_bodies()}


@pytest.mark.parametrize("scenario_file", [None, *TASK_SCENARIOS], ids=["default", *(p.stem for p in TASK_SCENARIOS)])
def test_robot_and_scenes_render(scenario_file):
    """Every camera renders in the default scenario and each task scene (arms at the ready pose): a hand
    camera sees its own gripper's fingers and what is below them (the obstacle box, or the task's scene),
    the head camera both shoulders, the obstacle box or the scene, and a task's models beyond the floor."""
    scenario, station, plant, context = _station(ALL_CAMERAS, scenario_file)
    bodies = [plant.get_body(BodyIndex(i)) for i in range(1, plant.num_bodies())]  # all but the world
    scene_bodies = {
        body.name() for body in bodies if not plant.GetModelInstanceName(body.model_instance()).startswith("baxter_")
    }
    below = scene_bodies or {"world"}  # the default's obstacle box is the world's
    for config in scenario.cameras:
        color = _render(station, context, config.name)
        assert color.shape == (config.height, config.width, 4) and color[..., :3].std() > 10
        seen = _bodies_seen(station, plant, context, config.name)
        if config.name == "head_camera":
            assert {"right_upper_shoulder", "left_upper_shoulder"} <= seen, seen
            assert not scene_bodies or seen & (scene_bodies - {"floor"}), seen
        else:
            s = config.name[0]
            assert {f"{s}_gripper_l_finger", f"{s}_gripper_r_finger"} <= seen, seen
        assert seen & below, (config.name, seen)


def test_no_cameras_no_renderer():
    """A scenario without cameras builds no renderer, no sensor and no camera port."""
    scenario = load_scenario()
    assert scenario.cameras == []
    station, _, _ = make_robot_station(scenario, plan_timing(scenario))
    scene_graph = station.GetSubsystemByName("scene_graph")
    assert scene_graph.RendererCount() == 0 and not scene_graph.HasRenderer(RENDERER_NAME)
    assert not any(
        station.get_output_port(i).get_name().startswith("camera.") for i in range(station.num_output_ports())
    )


def test_camera_ports_are_named():
    """Each camera exports camera.{name}.rgb, and camera.{name}.depth only with depth: true."""
    _, station, _, context = _station(
        "cameras: [{name: left_hand_camera, width: 64, height: 48, depth: true}, {name: head_camera}]"
    )
    names = {station.get_output_port(i).get_name() for i in range(station.num_output_ports())}
    assert {"camera.left_hand_camera.rgb", "camera.left_hand_camera.depth", "camera.head_camera.rgb"} <= names
    assert "camera.head_camera.depth" not in names
    assert station.GetOutputPort("camera.left_hand_camera.depth").Eval(context).data.shape == (48, 64, 1)


@pytest.mark.parametrize(
    "overlay, field",
    [
        ("cameras: [{name: nose_camera}]", "cameras[0].name"),
        ("cameras: [{name: head_camera}, {name: head_camera}]", "cameras:"),
        ("cameras: [{width: 0}]", "cameras[0].width"),
        ("cameras: [{height: 0}]", "cameras[0].height"),
        ("cameras: [{width: 100000}]", "cameras[0].width"),
        ("cameras: [{height: -200}]", "cameras[0].height"),
        ("cameras: [{fov_x_rad: 0}]", "cameras[0].fov_x_rad"),
        ("cameras: [{fov_x_rad: 3.2}]", "cameras[0].fov_x_rad"),
        ("cameras: [{fov_x_rad: .nan}]", "cameras[0].fov_x_rad"),
        ("cameras: [{rate_hz: 0}]", "cameras[0].rate_hz"),
        ("cameras: [{rate_hz: 1000}]", "cameras[0].rate_hz"),
        ("cameras: [{rate_hz: .inf}]", "cameras[0].rate_hz"),
        ("cameras: [{tilt_rad: .nan}]", "cameras[0].tilt_rad"),
        ("cameras: [{tilt_rad: 2.0}]", "cameras[0].tilt_rad"),
        ("cameras: [{near_m: 0}]", "cameras[0].near_m"),
        ("cameras: [{near_m: .nan}]", "cameras[0].near_m"),
        ("cameras: [{far_m: 0.01}]", "cameras[0].far_m"),
        ("cameras: [{far_m: 1e9}]", "cameras[0].far_m"),
        ("cameras: [{name: head_camera, colour: true}]", "cameras[0].colour"),
        ("cameras: {name: head_camera}", "cameras"),
    ],
)
def test_bad_camera_input_is_a_named_error(overlay, field):
    """A bad camera entry is one ConfigurationError naming its field."""
    with pytest.raises(ConfigurationError, match=f"scenario field {field}".replace("[", r"\[").replace("]", r"\]")):
        load_scenario(overlay=overlay)
