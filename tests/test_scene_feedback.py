"""Feedback and collisions on the scene's real geometry: the SceneGraph estimator against the
sphere-box one on boxes and against closed forms and Drake's own sphere distance on a bottle; the
collision-episode rule on constructed contact sequences; the recorder in a run that hits a table."""

import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from pydrake.geometry import ProximityProperties, Sphere
from pydrake.math import RigidTransform
from pydrake.multibody.plant import AddMultibodyPlant, MultibodyPlantConfig
from pydrake.multibody.tree import SpatialInertia
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder

from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.collision import feedback_force
from drake_baxter.numerics.contact_episodes import colliding_pairs, collision_metrics, episode_onsets, episode_summary
from drake_baxter.robot.plant import add_obstacles
from drake_baxter.robot.scene import add_scene, scene_object_bodies
from drake_baxter.scenario import SCENARIO_DIR, load_scenario, oriented_boxes
from drake_baxter.stations.teleop import build_teleop_diagram
from drake_baxter.systems.scene_feedback import SceneGraphFeedbackEstimator

RADIUS = 0.04
FORCES = dict(constant_force_N=0.88, stiffness_N_per_m=100.0, max_force_N=3.3)
# models/scenes/bottle_*.sdf: a cylinder 0.02 m in radius, 0.2 m long, origin at its centre.
BOTTLE_R, BOTTLE_HALF_LENGTH = 0.02, 0.1


def _estimator_diagram(add_geometry, model="spring", ignored=lambda plant: []):
    """A plant with what ``add_geometry(plant)`` adds, its SceneGraph's query feeding an estimator.
    Returns (diagram context, estimator, plant, what add_geometry returned)."""
    builder = DiagramBuilder()
    plant, scene_graph = AddMultibodyPlant(MultibodyPlantConfig(time_step=0.002), builder)
    added = add_geometry(plant)
    plant.Finalize()
    estimator = builder.AddSystem(SceneGraphFeedbackEstimator(ignored(plant), RADIUS, model, **FORCES))
    builder.Connect(scene_graph.get_query_output_port(), estimator.GetInputPort("query_object"))
    diagram = builder.Build()
    return diagram.CreateDefaultContext(), estimator, plant, added


def _feedback(context, estimator, p_WE):
    own = estimator.GetMyMutableContextFromRoot(context)
    estimator.GetInputPort("p_WEo_W").FixValue(own, np.asarray(p_WE, dtype=float))
    force, distance, contact, stacked = (
        estimator.GetOutputPort(name).Eval(own) for name in ("force_W", "distance", "contact", "feedback")
    )
    assert np.array_equal(stacked, np.concatenate([force, distance, contact]))
    return force, distance[0], contact[0]


@pytest.fixture(scope="module")
def box_scene():
    """The default scenario's three obstacle boxes (one turned 0.3 rad), for both force models."""
    boxes = oriented_boxes(load_scenario())
    return boxes, {
        model: _estimator_diagram(lambda plant: add_obstacles(plant, boxes), model) for model in ("spring", "constant")
    }


@settings(max_examples=300)
@given(
    p=st.tuples(st.floats(0.4, 1.2), st.floats(-0.8, 0.8), st.floats(-0.2, 0.15)),
    model=st.sampled_from(["spring", "constant"]),
)
def test_on_boxes_the_scene_graph_estimator_is_the_sphere_box_one(box_scene, p, model):
    """Same distance, contact and force as the thesis's estimator (faces, edges, corners, inside)."""
    boxes, diagrams = box_scene
    context, estimator, _, _ = diagrams[model]
    force, distance, contact = _feedback(context, estimator, p)
    reference = feedback_force(p, RADIUS, boxes, model=model, **FORCES)
    assert distance == pytest.approx(reference.min_signed_distance, abs=1e-9)
    assert contact == float(reference.in_contact)
    assert np.allclose(force, reference.force_W, atol=1e-7)


_POINT = st.tuples(st.floats(-1.0, 2.0), st.floats(-1.5, 1.5), st.floats(-0.2, 3.0))


@settings(max_examples=60)
@given(points=st.lists(_POINT, min_size=2, max_size=12))
def test_the_distance_is_the_nearest_obstacles_whatever_came_before(box_scene, points):
    """The estimator's first, narrower query is sized from the last evaluation (a cost only): along any
    sequence of points, near the boxes and up to 3 m from them, the same distance, contact and force as
    the sphere-box estimator's."""
    boxes, diagrams = box_scene
    context, estimator, _, _ = diagrams["spring"]
    for p in points:
        reference = feedback_force(p, RADIUS, boxes, model="spring", **FORCES)
        force, distance, contact = _feedback(context, estimator, p)
        assert distance == pytest.approx(reference.min_signed_distance, abs=1e-9)
        assert contact == float(reference.in_contact) and np.allclose(force, reference.force_W, atol=1e-7)


def test_on_the_table_box_the_distance_is_the_closed_form(box_scene):
    """Above the table's top (axis-aligned, top at z = -0.05 m): z + 0.05 - r; beyond its front edge
    (x = 0.55 m), the distance to the edge line; the spring pushes up with k x penetration."""
    context, estimator, _, _ = box_scene[1]["spring"]
    assert _feedback(context, estimator, [0.85, 0.2, 0.1])[1] == pytest.approx(0.15 - RADIUS, abs=1e-12)
    assert _feedback(context, estimator, [0.45, 0.2, 0.05])[1] == pytest.approx(
        math.hypot(0.1, 0.1) - RADIUS, abs=1e-12
    )
    force, distance, contact = _feedback(context, estimator, [0.85, 0.2, -0.03])
    assert (distance, contact) == (pytest.approx(0.02 - RADIUS, abs=1e-12), 1.0)
    assert np.allclose(force, [0, 0, 100.0 * 0.02], atol=1e-9)


def _add_bottle(plant):
    """A free bottle from models/scenes at (0.7, -0.3, 0.1), upright, and a free probe body with a
    sphere of RADIUS for Drake's own sphere-cylinder distance."""
    from drake_baxter.scenario import PoseConfig, SceneConfig, SceneObjectConfig

    scene = add_scene(
        plant,
        SceneConfig(
            objects=[SceneObjectConfig(file="bottle_white.sdf", name="bottle", X_WO=PoseConfig(xyz=[0.7, -0.3, 0.1]))]
        ),
    )
    probe = plant.AddRigidBody(
        "probe", plant.AddModelInstance("probe"), SpatialInertia.SolidSphereWithMass(0.1, RADIUS)
    )
    probe_id = plant.RegisterCollisionGeometry(probe, RigidTransform(), Sphere(RADIUS), "probe", ProximityProperties())
    return scene.object_bodies["bottle"], probe, probe_id


@pytest.fixture(scope="module")
def bottle_scene():
    return _estimator_diagram(
        _add_bottle, ignored=lambda plant: plant.GetCollisionGeometriesForBody(plant.GetBodyByName("probe"))
    )


def _cylinder_signed_distance(p_BP):
    """Signed distance of a point to an upright cylinder centred at its origin (closed form)."""
    radial, axial = math.hypot(p_BP[0], p_BP[1]) - BOTTLE_R, abs(p_BP[2]) - BOTTLE_HALF_LENGTH
    if radial <= 0 and axial <= 0:
        return max(radial, axial)
    return math.hypot(max(radial, 0.0), max(axial, 0.0))


@settings(max_examples=150)
@given(rho=st.floats(0.0, 0.12), angle=st.floats(-math.pi, math.pi), z=st.floats(-0.2, 0.2))
@example(rho=0.06, angle=0.0, z=0.0)  # exactly touching
def test_on_a_bottle_the_distance_is_the_cylinders_and_drakes_sphere_distance(bottle_scene, rho, angle, z):
    """Around the bottle (a non-box geometry): distance = the closed-form point-cylinder distance minus
    r, and outside the bottle equal to Drake's own signed distance between a sphere of radius r there
    and the bottle; the force is k x penetration along the cylinder's outward normal."""
    context, estimator, plant, (bottle, probe, probe_id) = bottle_scene
    p_BP = np.array([rho * math.cos(angle), rho * math.sin(angle), z])
    p_WP = np.array([0.7, -0.3, 0.1]) + p_BP
    force, distance, contact = _feedback(context, estimator, p_WP)
    expected = _cylinder_signed_distance(p_BP) - RADIUS
    assert distance == pytest.approx(expected, abs=1e-9)
    if abs(expected) > 1e-12:  # exactly touching, the two roundings may fall either side (hypothesis found rho = 0.06)
        assert contact == float(expected <= 0)
    if expected <= 0:
        assert np.linalg.norm(force) == pytest.approx(min(-100.0 * expected, 3.3), abs=1e-9)
    else:  # (exactly touching, a rounding below zero gives k x 1e-17)
        assert np.all(force == 0) if expected > 1e-12 else np.linalg.norm(force) <= 1e-12
    if _cylinder_signed_distance(p_BP) > 1e-3:  # Drake's sphere-cylinder distance, the probe placed at p
        plant_context = plant.GetMyMutableContextFromRoot(context)
        plant.SetFreeBodyPose(plant_context, probe, RigidTransform(p_WP))
        query = estimator.GetInputPort("query_object").Eval(estimator.GetMyContextFromRoot(context))
        (bottle_id,) = plant.GetCollisionGeometriesForBody(bottle)
        assert distance == pytest.approx(
            query.ComputeSignedDistancePairClosestPoints(probe_id, bottle_id).distance, abs=1e-6
        )


def test_ignored_geometries_and_bad_positions(bottle_scene):
    """The probe's own sphere (ignored) never counts; a NaN or inf position gives the safe outputs."""
    context, estimator, plant, (_, probe, _) = bottle_scene
    plant.SetFreeBodyPose(plant.GetMyMutableContextFromRoot(context), probe, RigidTransform([0.3, 0.3, 0.3]))
    assert _feedback(context, estimator, [0.3, 0.3, 0.3])[1] > 0.3  # not -2 r: the probe is not an obstacle
    for bad in ([math.nan, 0, 0], [0, math.inf, 0]):
        force, distance, contact = _feedback(context, estimator, bad)
        assert np.all(force == 0) and distance == 0.0 and contact == 0.0


@given(p=st.tuples(*[st.floats(-1e6, 1e6)] * 3), on_axis=st.booleans())
def test_outputs_are_finite_and_bounded_anywhere(bottle_scene, p, on_axis):
    """Any finite position, also far away or on the bottle's axis (where the radial direction is
    undefined): finite outputs, |force| <= max_force_N, contact exactly when the distance is <= 0."""
    context, estimator, _, _ = bottle_scene
    p = np.array([0.7, -0.3, np.clip(p[2], 0.0, 0.2)]) if on_axis else np.array(p)
    force, distance, contact = _feedback(context, estimator, p)
    assert np.all(np.isfinite(force)) and math.isfinite(distance)
    assert np.linalg.norm(force) <= FORCES["max_force_N"] + 1e-12
    assert contact == float(distance <= 0.0)


def test_bad_estimator_parameters_are_refused():
    with pytest.raises(ConfigurationError, match="model must be one of"):
        SceneGraphFeedbackEstimator([], RADIUS, "magnetic")
    with pytest.raises(ConfigurationError, match="radius"):
        SceneGraphFeedbackEstimator([], -1.0, "spring")


def test_in_a_task_station_the_robot_and_target_are_no_obstacles():
    """grip-a-bottle with the scene_graph estimator, the white bottle (the target) moved onto the right
    tool point: the distance is still the tool sphere's to the table top's nearest edge (closed form),
    not the negative one to the bottle or to the gripper's own geometry around the tool point."""
    scenario = load_scenario(SCENARIO_DIR / "task_grip_bottle.yaml")
    handles = build_teleop_diagram(scenario, log=False)
    context = handles.diagram.CreateDefaultContext()
    handles.set_initial_state(context)
    robot = handles.stations["robot"]
    p = robot.GetOutputPort("right.X_WTool").Eval(robot.GetMyContextFromRoot(context))[:3]
    bottle = scene_object_bodies(handles.plant, scenario.scene)["white_bottle"]
    handles.plant.SetFreeBodyPose(handles.plant.GetMyMutableContextFromRoot(context), bottle, RigidTransform(p))
    low, high = np.array([0.5, -0.8, -0.14]), np.array([1.1, 0.8, -0.10])  # table.sdf's top at X_WM
    expected = np.linalg.norm(p - np.clip(p, low, high)) - scenario.collision.radius_m
    assert robot.GetOutputPort("right.distance").Eval(robot.GetMyContextFromRoot(context))[0] == pytest.approx(
        expected, abs=1e-9
    )


# -- collision episodes ---------------------------------------------------------------------------

R, S, O, T = (("robot", "baxter_right_gripper"), ("static", "table::table"), ("object", "red"), ("target", "white"))


@pytest.mark.parametrize(
    "pairs, expected",
    [
        ([(R, S)], [("baxter_right_gripper", "table::table")]),  # the gripper hits the table
        ([(S, R)], [("baxter_right_gripper", "table::table")]),  # either order
        ([(R, O)], [("baxter_right_gripper", "red")]),  # ... or knocks a red bottle
        ([(R, T)], []),  # the grasp
        ([(T, S)], []),  # the target resting on the table
        ([(T, O)], []),  # a red bottle leaning on the unheld target
        ([(R, T), (T, O)], [("white", "red")]),  # the held target knocks a red bottle
        ([(R, T), (T, S)], []),  # ... set down on the table
        ([(O, S), (O, O)], []),  # the scene touching itself
        ([(R, T), (T, ("target", "basket"))], []),  # the held bottle into the basket
    ],
)
def test_which_contacts_are_collisions(pairs, expected):
    assert colliding_pairs(pairs) == expected


_PARTIES = st.tuples(st.sampled_from(["robot", "static", "object", "target"]), st.sampled_from(["a", "b", "c"]))


@given(pairs=st.lists(st.tuples(_PARTIES, _PARTIES), max_size=8), flip=st.lists(st.booleans(), min_size=8, max_size=8))
def test_collisions_do_not_depend_on_pair_order_and_never_include_the_grasp(pairs, flip):
    """The same contacts listed in any order and either way round give the same collisions; without
    the robot in contact nothing is a collision (no target is held); each collision is a listed pair."""
    swapped = [(b, a) if flip[i] else (a, b) for i, (a, b) in enumerate(pairs)][::-1]
    found = colliding_pairs(pairs)
    assert found == colliding_pairs(swapped)
    if not any("robot" in (a[0], b[0]) for a, b in pairs):
        assert found == []
    for first, second in found:
        assert (first, second) in {(a[1], b[1]) for a, b in pairs} | {(b[1], a[1]) for a, b in pairs}


def test_unknown_roles_are_refused():
    with pytest.raises(ConfigurationError, match="role must be one of"):
        colliding_pairs([(("robot", "a"), ("floor", "b"))])


def test_episodes_on_constructed_sequences():
    """At 100 Hz: a flicker within 0.3 s is one episode; a gap of 0.3 s or more starts a new one."""
    t = np.arange(0, 3.0, 0.01)
    colliding = np.zeros(t.size, dtype=bool)
    colliding[10:20] = True  # 0.10 .. 0.19 s
    colliding[25:27] = True  # 0.25 s: 0.06 s after, the same episode
    colliding[56:60] = True  # 0.56 s: 0.30 s after the last colliding sample at 0.26 s: a new one
    colliding[85] = True  # 0.85 s: 0.26 s after 0.59 s: the same
    colliding[200:] = True  # 2.00 s until the end: a third
    assert np.allclose(episode_onsets(t, colliding), [0.10, 0.56, 2.00])
    summary = episode_summary(t, colliding)
    assert summary["collision_episodes"] == 3
    assert summary["collision_time_s"] == pytest.approx((10 + 2 + 4 + 1 + 100) * 0.01)
    assert episode_onsets(t, np.zeros(t.size, dtype=bool)).size == 0
    assert episode_onsets(t, colliding, min_gap_s=0.05).size == 5


@given(flags=st.lists(st.booleans(), min_size=1, max_size=300), gap=st.floats(0.001, 1.0))
def test_episodes_are_at_most_the_rising_edges_and_at_least_one(flags, gap):
    """Every onset is a rising edge (or the first sample); with any collision there is at least one;
    a longer gap never counts more; with a gap below the sample step every rising edge counts."""
    t = np.arange(len(flags)) * 0.01
    colliding = np.array(flags)
    onsets = episode_onsets(t, colliding, gap)
    rising = np.flatnonzero(colliding & ~np.concatenate([[False], colliding[:-1]]))
    assert set(np.round(onsets / 0.01).astype(int)) <= set(rising)
    assert (onsets.size >= 1) == bool(colliding.any())
    assert episode_onsets(t, colliding, gap * 2).size <= onsets.size
    assert episode_onsets(t, colliding, 0.005).size == rising.size


@pytest.mark.parametrize(
    "t, colliding, match",
    [
        ([0.0, 0.0], [True, False], "strictly increasing"),
        ([0.0, math.nan], [True, True], "finite"),
        ([0.0, 1.0], [True], "one length"),
    ],
)
def test_bad_episode_input_is_refused(t, colliding, match):
    with pytest.raises(ConfigurationError, match=match):
        episode_onsets(t, colliding)


_HIT_THE_TABLE = """
name: hit_the_table
duration_s: 4.0
plant: {contact_model: hydroelastic_with_fallback}
collision: {estimator: scene_graph}
arms:
  - side: right
    stylus:
      keyframes:   # down at 0.075 m/s from 0.3 s, stop at 2.9 s, up from 3.2 s
        - {t: 0.0, p_DS_D: [0.0, 0.0, 0.0]}
        - {t: 0.2, p_DS_D: [0.0, 0.0, 0.0]}
        - {t: 0.3, p_DS_D: [0.0, -0.015, 0.0]}
        - {t: 2.8, p_DS_D: [0.0, -0.015, 0.0]}
        - {t: 2.9, p_DS_D: [0.0, 0.0, 0.0]}
        - {t: 3.1, p_DS_D: [0.0, 0.0, 0.0]}
        - {t: 3.2, p_DS_D: [0.0, 0.03, 0.0]}
      buttons: [{t: 0.1, button: 1, pressed: true}]
scene:   # the table under the right gripper (y from -1.3 to 0.3 m), top at z = -0.10 m
  models: [{file: table.sdf, name: table, X_WM: {xyz: [0.8, -0.5, -0.93]}}]
"""


@pytest.mark.parametrize("contact_model", ["hydroelastic_with_fallback", "point"])
def test_the_recorder_counts_one_collision_when_the_gripper_hits_the_table(contact_model):
    """The right gripper's fingertips (0.16 m above the table top) come down onto it at about 2.4 s,
    press, and lift off after 3.2 s: one episode, from the plant's own contact results (hydroelastic
    contact surfaces, compliant fingertips on the compliant table, or point pairs)."""
    scenario = load_scenario(data=_HIT_THE_TABLE, overlay=f"plant: {{contact_model: {contact_model}}}")
    handles = build_teleop_diagram(scenario, log=False)
    simulator = Simulator(handles.diagram)
    handles.set_initial_state(simulator.get_mutable_context())
    simulator.AdvanceTo(scenario.duration_s)
    t, pairs = handles.stations["robot"].GetSubsystemByName("contact_recorder").samples()
    summary = collision_metrics(t, pairs)
    assert summary["collision_episodes"] == 1, summary
    assert 2.0 < summary["collision_onsets_s"][0] < 2.9
    assert summary["colliding_pairs"] == ["baxter_right_gripper / table::table"]
    assert not pairs[-1]  # lifted off
