"""The chapter 6 task scenes: each loads and rests still, the cabinet door is a damped hinge, a
scene's bad input is a clear error, and no scene leaves the default robot station as it was."""

import math

import numpy as np
import pytest
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlant
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import ConstantVectorSource

from drake_baxter.errors import ConfigurationError
from drake_baxter.robot.scene import scene_dir, scene_object_bodies
from drake_baxter.scenario import SCENARIO_DIR, load_scenario
from drake_baxter.stations.robot import add_robot_plant
from drake_baxter.stations.teleop import build_teleop_diagram

TASKS = sorted(SCENARIO_DIR.glob("task_*.yaml"))

# The door of models/scenes/cabinet.sdf: 1.0 kg, 0.34 m wide, 0.02 m thick, hinge on its outer
# edge, damping 0.5 N m s / rad (the handle's mass is counted in the door's).
DOOR_MASS, DOOR_WIDTH, DOOR_THICKNESS, DOOR_DAMPING = 1.0, 0.34, 0.02, 0.5
# About the hinge axis: the panel's own (m (w^2 + t^2) / 12) plus m |centre - axis|^2 (parallel axes).
DOOR_INERTIA = DOOR_MASS * (DOOR_WIDTH**2 + DOOR_THICKNESS**2) / 12 + DOOR_MASS * (
    (DOOR_WIDTH / 2) ** 2 + (DOOR_THICKNESS / 2) ** 2
)


def test_the_four_tasks_of_chapter_6_are_shipped():
    assert [path.stem for path in TASKS] == [
        "task_basket_bookshelf",
        "task_grip_bottle",
        "task_grip_bottle_obstacles",
        "task_open_cabinet",
    ]


@pytest.mark.parametrize("path", TASKS, ids=lambda path: path.stem)
def test_each_scene_loads_and_its_objects_rest_still_for_a_second(path):
    """In the full teleoperation diagram (both arms holding still), every free object moves less
    than 0.1 mm and ends slower than 1 mm/s over 1 s: no explosion, nothing sliding off."""
    scenario = load_scenario(path)
    handles = build_teleop_diagram(scenario, log=False)
    simulator = Simulator(handles.diagram)
    handles.set_initial_state(simulator.get_mutable_context())
    plant = handles.plant
    bodies = scene_object_bodies(plant, scenario.scene)
    assert sorted(bodies) == sorted(entry.name for entry in scenario.scene.objects)
    context = plant.GetMyContextFromRoot(simulator.get_context())
    for entry in scenario.scene.objects:
        assert np.allclose(plant.EvalBodyPoseInWorld(context, bodies[entry.name]).translation(), entry.X_WO.xyz)
    simulator.AdvanceTo(1.0)
    context = plant.GetMyContextFromRoot(simulator.get_context())
    for entry in scenario.scene.objects:
        body = bodies[entry.name]
        moved = np.linalg.norm(plant.EvalBodyPoseInWorld(context, body).translation() - entry.X_WO.xyz)
        speed = np.linalg.norm(plant.EvalBodySpatialVelocityInWorld(context, body).translational())
        assert moved < 1e-4 and speed < 1e-3, (entry.name, moved, speed)
    t, pairs = handles.stations["robot"].GetSubsystemByName("contact_recorder").samples()
    assert len(t) == int(round(1.0 * scenario.log_rate_hz)) + 1 and not any(pairs)  # nothing collides at rest


FLOOR_Z = -0.93  # every task scenario welds floor.sdf here, under its furniture


@pytest.mark.parametrize("path", TASKS, ids=lambda path: path.stem)
def test_what_falls_off_the_furniture_lands_on_the_floor(path):
    """The first object, let go upright 0.4 m above the floor beside the furniture (a bottle knocked off
    grip-a-bottle-obstacles' table once fell for 13 s, 830 m, until its spin overflowed to NaN): 2 s later
    it stands on the floor, its bottom within 3 mm of the surface (a bottle still rocks on its base then,
    by a few degrees at up to 10 cm/s, and is still after about 4 s)."""
    from pydrake.math import RigidTransform

    from drake_baxter.tasks.catalog import scene_facts

    scenario = load_scenario(path)
    handles = build_teleop_diagram(scenario, log=False)
    simulator = Simulator(handles.diagram)
    handles.set_initial_state(simulator.get_mutable_context())
    plant = handles.plant
    entry = scenario.scene.objects[0]
    body = scene_object_bodies(plant, scenario.scene)[entry.name]
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    # A bottle's origin is its centre (half its length up), the basket's its bottom (no cylinder: 0).
    bottom = scene_facts(
        plant, handles.stations["robot"].GetSubsystemByName("scene_graph"), plant.CreateDefaultContext(), scenario
    ).half_lengths[entry.name]
    plant.SetFreeBodyPose(context, body, RigidTransform([1.6, 0.0, FLOOR_Z + 0.4 + bottom]))
    simulator.AdvanceTo(2.0)
    context = plant.GetMyContextFromRoot(simulator.get_context())
    z = plant.EvalBodyPoseInWorld(context, body).translation()[2] - bottom
    speed = np.linalg.norm(plant.EvalBodySpatialVelocityInWorld(context, body).translational())
    assert abs(z - FLOOR_Z) < 0.003 and speed < 0.15, (entry.name, z, speed)


def _cabinet_alone(torque: float):
    """The cabinet welded at the origin in a 0.5 ms plant, a constant torque on the door's hinge."""
    builder = DiagramBuilder()
    plant = builder.AddSystem(MultibodyPlant(0.0005))
    (cabinet,) = Parser(plant).AddModels(str(scene_dir() / "cabinet.sdf"))
    plant.WeldFrames(plant.world_frame(), plant.GetFrameByName("__model__", cabinet))
    plant.Finalize()
    push = builder.AddSystem(ConstantVectorSource([torque]))
    builder.Connect(push.get_output_port(), plant.get_applied_generalized_force_input_port())
    simulator = Simulator(builder.Build())
    return simulator, plant, plant.GetJointByName("door_hinge")


def test_the_door_is_the_damped_hinge_its_file_describes():
    hinge = _cabinet_alone(0.0)[2]
    assert hinge.default_damping() == DOOR_DAMPING
    assert (hinge.position_lower_limits()[0], hinge.position_upper_limits()[0]) == (0.0, 1.75)


def test_the_door_turns_under_a_push_as_a_damped_hinge():
    """A constant 0.5 N m on the hinge (I theta'' = tau - b theta', from rest):
    theta'(t) = tau / b (1 - exp(-t / T)), theta(t) = tau / b (t - T (1 - exp(-t / T))), T = I / b;
    within 1 % over 0.6 s (the discrete step's error is about dt / (2 T) = 0.3 % at 0.5 ms)."""
    torque = 0.5
    simulator, plant, hinge = _cabinet_alone(torque)
    tau_s = DOOR_INERTIA / DOOR_DAMPING
    for t in (0.1, 0.3, 0.6):
        simulator.AdvanceTo(t)
        context = plant.GetMyContextFromRoot(simulator.get_context())
        speed = torque / DOOR_DAMPING * (1 - math.exp(-t / tau_s))
        angle = torque / DOOR_DAMPING * (t - tau_s * (1 - math.exp(-t / tau_s)))
        assert hinge.get_angular_rate(context) == pytest.approx(speed, rel=0.01)
        assert hinge.get_angle(context) == pytest.approx(angle, rel=0.01)


def test_the_doors_damping_slows_it_exponentially():
    """Swung open at 1 rad/s and let go: theta'(t) = exp(-t / T), and it stops after turning T rad
    (checked at t = T, where the discrete step's error is about t dt / (2 T^2) = 0.3 %)."""
    simulator, plant, hinge = _cabinet_alone(0.0)
    context = plant.GetMyMutableContextFromRoot(simulator.get_mutable_context())
    hinge.set_angular_rate(context, 1.0)
    tau_s = DOOR_INERTIA / DOOR_DAMPING
    simulator.AdvanceTo(tau_s)
    context = plant.GetMyContextFromRoot(simulator.get_context())
    assert hinge.get_angular_rate(context) == pytest.approx(math.exp(-1.0), rel=0.01)
    simulator.AdvanceTo(3.0)
    context = plant.GetMyContextFromRoot(simulator.get_context())
    assert hinge.get_angle(context) == pytest.approx(tau_s * (1 - math.exp(-3.0 / tau_s)), rel=0.01)


_SCENE = """
plant: {contact_model: hydroelastic_with_fallback}
arms: [{side: right}]
scene:
  models: [{file: table.sdf, name: table, X_WM: {xyz: [0.8, 0.0, -0.93]}}]
  objects: [%s]
"""


def _station_of(text: str):
    """The robot station of scenario ``text``: validate() checks the fields, the station's plant the start."""
    from drake_baxter.stations.robot import make_robot_station
    from drake_baxter.stations.timing import plan_timing

    scenario = load_scenario(data=text)
    return make_robot_station(scenario, plan_timing(scenario))


@pytest.mark.parametrize(
    "objects, match",
    [
        (
            "{file: bottle_white.sdf, name: b, X_WO: {xyz: [0.65, -0.35, -0.05]}}",
            r"scene: 'b' overlaps table::table by 50\.0 mm at the start",
        ),
        (
            "{file: bottle_white.sdf, name: b, X_WO: {xyz: [0.65, -0.35, 0.0]}}, "
            "{file: bottle_red.sdf, name: c, X_WO: {xyz: [0.65, -0.33, 0.0]}}",
            r"scene: '[bc]' overlaps [bc]::bottle_",
        ),
        ("{file: bottle_white.sdf, name: b, X_WO: {xyz: [0.636, -0.831, 0.06]}}", r"'b' overlaps baxter_right_"),
        (
            "{file: bottle_white.sdf, name: b, X_WO: {xyz: [2.0, 0.0, 0.0]}}",
            r"scene\.objects\[0\]: 'b' at \[2\.0, 0\.0, 0\.0\] is out of both arms' reach",
        ),
        (
            "{file: bottle.sdf, name: b}",
            r"scene\.objects\[0\]\.file: unknown scene model file 'bottle\.sdf'; "
            r"models/scenes/ has \['basket\.sdf'",
        ),
        ("{file: ../baxter_torso.urdf, name: b}", r"unknown scene model file '\.\./baxter_torso\.urdf'"),
        ("{file: cabinet.sdf, name: b}", r"scene\.objects\[0\]\.file: cabinet\.sdf has 2 bodies; a free object is one"),
        ("{file: bottle_white.sdf, name: table}", r"scene: model and object names must be distinct"),
        ("{file: bottle_white.sdf, name: 'a b'}", r"scene\.objects\[0\]\.name: must be 1 to 128"),
        ("{file: bottle_white.sdf, name: b, X_WO: {xyz: [.nan, 0, 0]}}", r"scene\.objects\[0\]\.X_WO\.xyz"),
        ("{file: bottle_white.sdf, name: b, X_WO: {rpy: [0, 0]}}", r"scene\.objects\[0\]\.X_WO\.rpy"),
        ("{file: bottle_white.sdf, name: b, target: maybe}", r"scene\.objects\[0\]\.target: must be of type bool"),
    ],
)
def test_bad_scenes_are_clear_one_line_errors(objects, match):
    """Each bad scene is one line naming its field, from validate() or from the station's plant."""
    with pytest.raises(ConfigurationError, match=match) as error:
        _station_of(_SCENE % objects)
    assert "scenario field scene" in str(error.value)
    assert "\n" not in str(error.value)


def test_an_unknown_estimator_is_refused():
    with pytest.raises(ConfigurationError, match=r"collision\.estimator.*sphere_box"):
        load_scenario(overlay="collision: {estimator: kinect}")


def test_no_scene_adds_nothing_to_the_plant_or_the_station():
    """The default scenario's plant has exactly Baxter's and the obstacles' bodies and geometries, as
    before scenes existed, and its station no contact recorder."""
    from drake_baxter.robot.model import add_baxter
    from drake_baxter.robot.plant import add_obstacles
    from drake_baxter.scenario import oriented_boxes
    from drake_baxter.stations.robot import make_robot_station
    from drake_baxter.stations.timing import plan_timing

    scenario = load_scenario()
    plant = add_robot_plant(DiagramBuilder(), scenario)[0]
    bare = AddMultibodyPlant(scenario.plant, DiagramBuilder())[0]
    add_baxter(bare, grippers=True)
    add_obstacles(bare, oriented_boxes(scenario))
    bare.Finalize()
    assert (plant.num_bodies(), plant.num_positions(), plant.num_model_instances()) == (
        bare.num_bodies(),
        bare.num_positions(),
        bare.num_model_instances(),
    )
    assert len(plant.GetCollisionGeometriesForBody(plant.world_body())) == len(scenario.obstacles)
    station = make_robot_station(scenario, plan_timing(scenario))[0]
    assert not station.HasSubsystemNamed("contact_recorder")
    assert type(station.GetSubsystemByName("right.collision")).__name__ == "CollisionFeedbackEstimator"


def test_a_scene_file_that_does_not_parse_is_a_clear_error(tmp_path, monkeypatch):
    """A malformed SDFormat file in the models folder ($DRAKE_BAXTER_MODELS) is named with Drake's reason."""
    from drake_baxter.robot.model import models_dir

    for path in models_dir().iterdir():
        if path.name != "scenes":
            (tmp_path / path.name).symlink_to(path)
    (tmp_path / "scenes").mkdir()
    (tmp_path / "scenes" / "table.sdf").symlink_to(scene_dir() / "table.sdf")
    (tmp_path / "scenes" / "broken.sdf").write_text("<sdf version='1.9'><model name='m'><link name='a'>")
    monkeypatch.setenv("DRAKE_BAXTER_MODELS", str(tmp_path))
    with pytest.raises(
        ConfigurationError, match=r"scenario field scene\.objects\[0\]\.file: broken\.sdf does not load: "
    ) as error:
        _station_of(_SCENE % "{file: broken.sdf, name: b}")
    assert "\n" not in str(error.value)


def test_the_door_opens_towards_the_robot_and_its_angle_is_read_back_from_its_pose():
    """The hinge's angle against door_angle() of the door's pose (the plan's reading); opening swings the
    handle towards the robot (-x) round the hinge at the handle's own radius; the plan reads the handle
    bar's centre from the scene."""
    from drake_baxter.tasks.catalog import scene_facts
    from drake_baxter.tasks.plans import door_angle

    scenario = load_scenario(SCENARIO_DIR / "task_open_cabinet.yaml")
    builder = DiagramBuilder()
    plant, scene_graph = add_robot_plant(builder, scenario)[:2]
    diagram = builder.Build()
    context = plant.GetMyMutableContextFromRoot(diagram.CreateDefaultContext())
    facts = scene_facts(plant, scene_graph, context, scenario)
    door, closed = plant.GetBodyByName("door"), facts.frames["door_closed"]
    assert np.allclose(facts.handles["door"], [-0.0475, -0.30, 0.15])
    p_hinge = closed[:3, 3]
    handles = []
    for angle in (0.0, 0.4, 1.0, 1.4):
        plant.GetJointByName("door_hinge").set_angle(context, angle)
        X_WDoor = plant.EvalBodyPoseInWorld(context, door).GetAsMatrix4()
        assert door_angle(closed, X_WDoor) == pytest.approx(angle, abs=1e-12)
        handles.append((X_WDoor @ np.append(facts.handles["door"], 1.0))[:3])
    radius = np.hypot(0.0475, 0.30)
    assert all(np.hypot(*(p - p_hinge)[:2]) == pytest.approx(radius) for p in handles)
    assert np.all(np.diff([p[0] for p in handles]) < 0)  # towards the robot


def test_a_models_target_body_is_no_collision_and_gives_no_force(tmp_path):
    """The cabinet's door as the task's target (targets: [door]): its contacts with the robot are no
    collision and the scene_graph estimator ignores its geometries; the cabinet's body stays an obstacle."""
    from drake_baxter.robot.scene import add_scene
    from drake_baxter.stations.robot import _ignored_by_scene_feedback
    from drake_baxter.systems.scene_feedback import body_roles

    scenario = load_scenario(SCENARIO_DIR / "task_open_cabinet.yaml")
    plant, scene_graph = AddMultibodyPlant(scenario.plant, DiagramBuilder())
    from drake_baxter.robot.model import add_baxter

    robot = add_baxter(plant, grippers=True)
    scene = add_scene(plant, scenario.scene)
    plant.Finalize()
    roles = body_roles(plant, robot.all(), scene.objects, scene.targets, scene.target_parts)
    door, body = plant.GetBodyByName("door"), plant.GetBodyByName("body", scene.models["cabinet"])
    assert roles[door.index()] == ("target", "door") and roles[body.index()] == ("static", "cabinet::cabinet")
    ignored = set(_ignored_by_scene_feedback(plant, robot, scene))
    assert set(plant.GetCollisionGeometriesForBody(door)) <= ignored
    assert not set(plant.GetCollisionGeometriesForBody(body)) & ignored


@pytest.mark.parametrize(
    "targets, match",
    [
        ("[hinge]", r"scene\.models\[0\]\.targets: cabinet\.sdf has no body 'hinge'; its bodies are body, door"),
        ("[door, door]", r"target bodies must be distinct"),
        ("['']", r"scene\.models\[0\]\.targets: must be body names"),
    ],
)
def test_a_bad_model_target_is_a_clear_error(targets, match):
    """A target body the model lacks, twice named or empty is named as its field."""
    text = (
        "{scene: {models: [{file: cabinet.sdf, name: cabinet, X_WM: {xyz: [0.62, -0.35, -0.93]}, targets: "
        + targets
        + "}]}}"
    )
    with pytest.raises(ConfigurationError, match=match):
        _station_of(text)


def test_an_obstacle_box_around_an_arm_at_the_start_is_refused_by_name():
    """A box enclosing the right elbow at q0 (not the end effector) is refused, naming the box and the arm (issue
    25)."""
    import dataclasses

    from drake_baxter.scenario import BoxConfig, load_scenario, validate
    from drake_baxter.stations.robot import make_robot_station
    from drake_baxter.stations.timing import plan_timing

    base = load_scenario(None)
    cage = BoxConfig(name="cage", p_WBo_W=[0.358, -0.553, 0.532], rpy_WB=[0.0, 0.0, 0.0], half_extents=[0.1, 0.1, 0.1])
    with pytest.raises(
        ConfigurationError, match=r"scenario field obstacles\[0\]: box 'cage' overlaps baxter_right_arm"
    ):
        caged = validate(dataclasses.replace(base, obstacles=[cage]))  # the fields are fine: the plant refuses
        make_robot_station(caged, plan_timing(caged))
    far = dataclasses.replace(cage, p_WBo_W=[0.358, -0.553, -0.6])  # the same box well below the arm
    below = validate(dataclasses.replace(base, obstacles=[far]))
    make_robot_station(below, plan_timing(below))
