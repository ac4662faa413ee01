"""Baxter's self-collision avoidance: fitted capsules, the step limit, and the robot station's behaviour."""

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drake_baxter.devices.arm_modes import mirrored_joint_angles
from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.capsule_pairs import capsule_pair_distances
from drake_baxter.numerics.self_collision_step import (
    distance_constraint_bounds,
    limit_step,
)
from drake_baxter.robot import baxter_spec as spec
from drake_baxter.robot.capsule_fit import (
    fit_capsule,
    segment_distances,
    segment_pair_distances,
)
from drake_baxter.robot.collision_geometry import check_body_names, self_collision_pairs
from drake_baxter.robot.model import READY_POSE
from drake_baxter.scenario import SafetyConfig, Scenario, validate, with_overrides
from drake_baxter.systems.self_collision_avoidance import SelfCollisionAvoidance

sys.path.insert(0, str(Path(__file__).resolve().parent))
from safety_harness import DistanceMeter, run_station, station_scenario

ROOT = Path(__file__).resolve().parents[1]
MARGIN = 0.02
#: How far below the margin the measured distance may dip (the servo lagging the held command) [m].
TOLERANCE = 0.002


def _tool():
    module_spec = importlib.util.spec_from_file_location(
        "fit_capsules", ROOT / "tools" / "fit_self_collision_capsules.py"
    )
    module = importlib.util.module_from_spec(module_spec)
    module_spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def fitted_parts():
    """The tool's parts (its capsule fits: about a minute), for the capsule and hull tests."""
    return _tool()._parts()


def test_fitted_capsules_are_what_the_tool_writes_and_enclose_every_vertex(fitted_parts):
    """drake_baxter/robot/fitted_capsules.py is the tool's output, and each capsule contains its mesh's vertices."""
    tool = _tool()
    rows = [row[:6] for row in fitted_parts]
    assert tool.module_text(rows) == (ROOT / "drake_baxter" / "robot" / "fitted_capsules.py").read_text()
    for body, mesh, band, capsule, vertices, _ in rows:
        outside = segment_distances(vertices, np.asarray(capsule.p_start), np.asarray(capsule.p_end)) - capsule.radius
        assert outside.max() <= 1e-9, (body, mesh, band)


def _inside(hull, points, tolerance):
    """Whether each of ``points`` lies inside SciPy's ConvexHull ``hull`` (within ``tolerance`` [m])."""
    return np.all(points @ hull.equations[:, :3].T + hull.equations[:, 3] <= tolerance, axis=1)


def test_fitted_hulls_are_what_the_tool_writes_and_contain_the_whole_body_mesh(fitted_parts):
    """drake_baxter/robot/fitted_hulls.py is the tool's output; each hull (SciPy's ConvexHull of its stored
    vertices) contains its part's vertices, every triangle of the torso, pedestal, head and screen meshes lies
    inside one hull (so the hulls contain the whole surface), and each hull's broad-phase capsule contains it."""
    from scipy.spatial import ConvexHull

    from drake_baxter.robot.collision_geometry import HULL_BODIES, broad_phase_capsule
    from drake_baxter.robot.fitted_hulls import FITTED_HULLS

    tool = _tool()
    hulls = tool.fitted_hulls(fitted_parts)
    assert tool.hulls_module_text(hulls) == (ROOT / "drake_baxter" / "robot" / "fitted_hulls.py").read_text()
    assert set(HULL_BODIES) == {"base", "head"}
    tolerance = 2e-6  # the table's vertices are rounded to 1e-6 m
    count, meshes = {}, {}
    for row in fitted_parts:
        body, mesh, _, _, part_vertices, _, vertices, triangles, _ = row
        if body not in HULL_BODIES:
            continue
        index = count[body] = count.get(body, -1) + 1
        hull = ConvexHull(np.asarray(FITTED_HULLS[body][index]))
        assert np.all(_inside(hull, part_vertices, tolerance)), (body, mesh, index)
        meshes.setdefault((body, mesh), (vertices, triangles, []))[2].append(hull)
    assert count == {body: len(FITTED_HULLS[body]) - 1 for body in HULL_BODIES}
    for (body, mesh), (vertices, triangles, mesh_hulls) in meshes.items():
        within = np.array([_inside(hull, vertices, tolerance) for hull in mesh_hulls])  # (hulls, vertices)
        assert np.all(np.any(np.all(within[:, triangles], axis=2), axis=0)), (body, mesh)
    meter = DistanceMeter()
    inspector = meter.scene_graph.model_inspector()
    checked = 0
    for geometry_id in inspector.GetAllGeometryIds():
        name = inspector.GetName(geometry_id).split("self_collision::")[-1].split("::")
        if len(name) != 2 or name[0] not in HULL_BODIES:
            continue
        X_GC, half, radius = broad_phase_capsule(inspector, geometry_id)
        p_BV = np.asarray(FITTED_HULLS[name[0]][int(name[1])])
        p_CV = X_GC.inverse().multiply(inspector.GetPoseInFrame(geometry_id).inverse().multiply(p_BV.T)).T
        axis_points = np.column_stack([np.zeros((len(p_CV), 2)), np.clip(p_CV[:, 2], -half, half)])
        assert np.linalg.norm(p_CV - axis_points, axis=1).max() <= radius + 1e-9, name
        checked += 1
    assert checked == sum(len(h) for h in FITTED_HULLS.values())


def test_fit_capsule_of_a_sampled_capsule_is_that_capsule():
    """Points on a known capsule's surface fit back to it (radius and length within 2 mm)."""
    rng = np.random.default_rng(1)
    axis = np.array([0.3, -0.2, 0.9]) / np.linalg.norm([0.3, -0.2, 0.9])
    a, b, r = np.array([0.1, 0.2, 0.0]), np.array([0.1, 0.2, 0.0]) + 0.3 * axis, 0.05
    t = rng.uniform(0, 1, 4000)
    direction = rng.normal(size=(4000, 3))
    direction -= np.outer(direction @ axis, axis)
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    sphere = rng.normal(size=(2000, 3))
    sphere /= np.linalg.norm(sphere, axis=1, keepdims=True)
    caps = np.where((sphere @ axis >= 0)[:, None], b, a) + r * sphere
    points = np.vstack([a + np.outer(t, b - a) + r * direction, caps])
    capsule = fit_capsule(points)
    assert capsule.radius == pytest.approx(r, abs=2e-3)
    assert capsule.length == pytest.approx(0.3, abs=4e-3)


def _numpy_sums_as_the_kernel() -> bool:
    """Whether this numpy sums 3-vectors as capsule_pair_distances does (its module docstring)."""
    x, y = np.random.default_rng(0).normal(size=(2, 1000, 3))
    dots = np.einsum("ij,ij->i", x, y) == (x[:, 0] * y[:, 0] + x[:, 2] * y[:, 2]) + x[:, 1] * y[:, 1]
    norms = np.linalg.norm(x, axis=1) == np.sqrt((x[:, 0] * x[:, 0] + x[:, 1] * x[:, 1]) + x[:, 2] * x[:, 2])
    return bool(dots.all() and norms.all())


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_compiled_capsule_pair_distances_are_numpys_bit_for_bit(seed):
    """The compiled broad phase is segment_pair_distances minus the radii: bit for bit where numpy sums
    in the kernel's order (checked on this numpy; within 1e-12 m anywhere), on random segments with
    points, near-points, shared end points and parallel pairs among them."""
    rng = np.random.default_rng(seed)
    m, n = 40, 500
    start = rng.normal(size=(m, 3))
    end = start + rng.normal(size=(m, 3)) * rng.choice([0.0, 1e-10, 1.0], size=(m, 1))
    end[1], start[3], end[3] = start[1] + 3.0 * (end[2] - start[2]), start[2], 2.0 * end[2] - start[2]  # parallel
    rows_a, rows_b = rng.integers(0, m, n), rng.integers(0, m, n)
    radius_a, radius_b = rng.uniform(0.0, 0.1, n), rng.uniform(0.0, 0.1, n)
    reference = segment_pair_distances(start[rows_a], end[rows_a], start[rows_b], end[rows_b]) - radius_a - radius_b
    compiled = capsule_pair_distances(start, end, rows_a, rows_b, radius_a, radius_b)
    np.testing.assert_allclose(compiled, reference, rtol=0.0, atol=1e-12)
    if _numpy_sums_as_the_kernel():
        assert compiled.tobytes() == reference.tobytes()


def test_segment_pair_distances_match_a_bounded_least_squares():
    """The vectorized segment-segment distance equals SciPy's bounded least squares over both parameters
    (a convex problem: min |p1 + s d1 - p2 - t d2| with s, t in [0, 1]), degenerate segments too."""
    from scipy.optimize import lsq_linear

    rng = np.random.default_rng(2)
    P = rng.normal(size=(4, 200, 3))
    P[3, :10] = P[2, :10]
    P[1, 10:20] = P[0, 10:20]
    P[3, 20:30] = P[2, 20:30] + 0.5 * (P[1, 20:30] - P[0, 20:30])  # parallel segments
    d = segment_pair_distances(*P)
    for i in range(200):
        A = np.column_stack([P[1, i] - P[0, i], -(P[3, i] - P[2, i])])
        fit = lsq_linear(A, P[2, i] - P[0, i], bounds=(0.0, 1.0), tol=1e-14)
        assert d[i] == pytest.approx(np.linalg.norm(A @ fit.x - (P[2, i] - P[0, i])), abs=1e-9)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_limit_step_is_feasible_and_keeps_a_feasible_request(seed):
    """limit_step's result meets every distance constraint and the box; a feasible request comes back unchanged."""
    rng = np.random.default_rng(seed)
    n, m = 14, rng.integers(0, 8)
    G = rng.normal(size=(m, n))
    bounds = distance_constraint_bounds(rng.uniform(-0.01, 0.1, m), 0.02, rng.uniform(0.05, 1.0))
    lower, upper = -rng.uniform(0, 0.05, n), rng.uniform(0, 0.05, n)
    request = rng.normal(scale=0.05, size=n)
    step, binding = limit_step(request, G, bounds, lower, upper)
    assert np.all(G @ step >= bounds - 1e-12)
    assert np.all((step >= lower) & (step <= upper))
    clipped = np.clip(request, lower, upper)
    if np.all(G @ clipped >= bounds):
        assert np.array_equal(step, clipped)
    assert np.array_equal(binding, G @ request < bounds)


def test_limit_step_projects_onto_a_single_constraint():
    """One half-space and a loose box: the step is the Euclidean projection of the request onto the half-space."""
    g, request = np.array([1.0, 0.0]), np.array([-0.3, 0.2])
    step, binding = limit_step(request, g[None, :], np.array([-0.1]), -np.ones(2), np.ones(2), iterations=200)
    np.testing.assert_allclose(step, [-0.1, 0.2], atol=1e-12)
    assert binding.tolist() == [True]


def test_capsules_add_no_contact():
    """Every fitted capsule is collision-filtered against every geometry: it cannot change the physics."""
    from drake_baxter.robot.collision_geometry import self_collision_geometries
    from drake_baxter.stations.robot import make_robot_station
    from drake_baxter.stations.timing import plan_timing

    scenario = station_scenario(1.0)
    station, plant, _ = make_robot_station(scenario, plan_timing(scenario))
    scene_graph = station.GetSubsystemByName("scene_graph")
    inspector = scene_graph.model_inspector()
    capsules = [g for ids in self_collision_geometries(plant, inspector).values() for g in ids]
    assert len(capsules) == 48
    others = inspector.GetAllGeometryIds()
    for capsule in capsules:
        for other in others:
            if other != capsule and inspector.GetProximityProperties(other) is not None:
                assert inspector.CollisionFiltered(capsule, other)


def test_without_check_body_only_the_two_arms_are_paired():
    """check_body false (the default): every checked pair joins a body of one arm with one of the other."""

    def side(body):
        return (
            "right"
            if body.startswith(("right_", "r_gripper"))
            else "left"
            if body.startswith(("left_", "l_gripper"))
            else None
        )

    meter = DistanceMeter()
    pairs = self_collision_pairs(meter.plant, meter.scene_graph.model_inspector(), body=False)
    assert pairs and all({side(p.body_a), side(p.body_b)} == {"right", "left"} for p in pairs)
    assert len(pairs) < len(meter.pairs)


def test_adjacent_links_are_not_paired():
    """No pair joins links one to three joints apart on one arm, or a finger with its own gripper."""
    meter = DistanceMeter()
    names = {(p.body_a, p.body_b) for p, _, _ in meter.pairs}
    for a, b in (
        ("right_upper_elbow", "right_lower_elbow"),
        ("right_upper_forearm", "right_wrist"),
        ("right_gripper_base", "r_gripper_l_finger"),
        ("base", "right_upper_shoulder"),
    ):
        assert (a, b) not in names and (b, a) not in names
    assert ("left_wrist", "right_wrist") in names
    assert ("right_lower_forearm", "right_upper_shoulder") in names or ("right_lower_forearm", "right_upper_shoulder")[
        ::-1
    ] in names


def _sweep(T, side_targets: dict):
    """Ramps from the ready pose to each side's target over T - 0.2 s."""
    commands = {}
    for side, target in side_targets.items():
        q0 = READY_POSE[side]
        commands[side] = (np.array([0.0, 0.2, T]), np.stack([q0, q0, target], axis=1))
    return commands


def _min_measured(logs, meter, every=5):
    times, x_right = logs["right.state"]
    _, x_left = logs["left.state"]
    return min(
        meter.min_distance({"right": x_right[:7, k], "left": x_left[:7, k]})[0] for k in range(0, len(times), every)
    )


def _mirror_targets():
    right = READY_POSE["right"].copy()
    right[0] = 1.5  # s0 swings the right arm across the front, towards the midline
    return {"right": right, "left": mirrored_joint_angles(right)}


def _switch_targets():
    right = READY_POSE["right"].copy()
    right[0] = 1.7  # the driven arm sweeps over to the held one
    left = READY_POSE["left"].copy()
    left[0] = -0.6  # the idle arm holds, turned in
    return {"right": right, "left": left}


def _coupled_targets():
    # One rigid-body motion of both grippers towards the torso: the elbows fold, the shoulders lift.
    right, left = READY_POSE["right"].copy(), READY_POSE["left"].copy()
    for q in (right, left):
        q[1], q[3], q[5] = -1.2, 2.6, 2.0
    right[0], left[0] = 0.9, -0.9
    return {"right": right, "left": left}


@pytest.mark.parametrize(
    "mode, targets", [("mirror", _mirror_targets), ("switch", _switch_targets), ("coupled", _coupled_targets)]
)
def test_modes_stop_at_the_margin(mode, targets):  # with the body checked too (check_body)
    """Driving the grippers into each other or the body (mirror, switch, coupled) never brings a checked
    pair below margin - TOLERANCE, and without the avoidance the same commands do."""
    T = 4.0
    meter = DistanceMeter()
    commands = _sweep(T, targets())
    _, _, logs = run_station(station_scenario(T, margin_m=MARGIN, check_body=True), commands)
    assert _min_measured(logs, meter) >= MARGIN - TOLERANCE
    assert logs["right.avoidance_state"][1][3, -1] > 0  # it held
    _, _, free = run_station(station_scenario(T, collision_avoidance=False), commands)
    assert _min_measured(free, meter) < MARGIN - TOLERANCE


def test_an_arm_swept_into_the_torso_stops_at_the_margin_of_the_body_hulls():
    """check_body: the right arm swung in towards the torso (s0 0.8, e1 2.5 rad from the ready pose, 4 s),
    which without the avoidance drives its lower forearm 0.1 m into the torso's hulls, stops with no checked
    pair below margin - TOLERANCE, held; its capsules then stand at least the margin off the torso mesh's own
    vertices (the official mesh, not our hulls)."""
    from drake_baxter.robot.collision_geometry import capsule_pose
    from drake_baxter.robot.fitted_capsules import FITTED_CAPSULES

    T = 4.0
    meter = DistanceMeter()
    target = np.array([0.8, 0.0, 0.0, 2.5, 0.0, 0.0, 0.0])
    commands = _sweep(T, {"right": target, "left": READY_POSE["left"]})
    _, _, free = run_station(station_scenario(T, collision_avoidance=False), commands)
    d, pair = meter.min_distance({"right": free["right.state"][1][:7, -1], "left": free["left.state"][1][:7, -1]})
    assert d < -0.05 and "base" in pair, (d, pair)
    _, _, logs = run_station(station_scenario(T, margin_m=MARGIN, check_body=True), commands)
    assert _min_measured(logs, meter) >= MARGIN - TOLERANCE
    assert logs["right.avoidance_state"][1][3, -1] > 0  # it held
    q = meter.plant.GetPositions(meter.plant_context)
    q[meter.index["right"]] = logs["right.state"][1][:7, -1]
    meter.plant.SetPositions(meter.plant_context, q)
    torso = [(body, v) for body, mesh, v, _ in _tool().body_meshes() if mesh == "base_link.obj"]
    X_WT = meter.plant.GetBodyByName(torso[0][0]).EvalPoseInWorld(meter.plant_context)
    p_WV = X_WT.multiply(torso[0][1].T).T
    gaps = []
    for link in ("right_upper_elbow", "right_lower_elbow", "right_upper_forearm", "right_lower_forearm", "right_wrist"):
        X_WB = meter.plant.GetBodyByName(link).EvalPoseInWorld(meter.plant_context)
        for capsule in FITTED_CAPSULES[link]:
            X_BG, radius, length = capsule_pose(capsule)
            X_WG = X_WB.multiply(X_BG)
            axis = X_WG.rotation().col(2) * 0.5 * length
            ends = X_WG.translation() - axis, X_WG.translation() + axis
            gaps.append(segment_distances(p_WV, *ends).min() - radius)
    assert min(gaps) >= MARGIN - TOLERANCE, min(gaps)
    print(f"closest arm capsule to the torso mesh's vertices at the stop: {1e3 * min(gaps):.1f} mm")


def test_live_teleop_checks_the_arms_against_the_body():
    """A live teleop scenario (a person at the keys) checks each arm against the torso, pedestal and head
    too; the default scenario does not."""
    from drake_baxter.jobs.teleop import live_scenario

    scenario = validate(Scenario())
    assert not scenario.safety.check_body
    live = live_scenario(scenario, ["right", "left"], "mirror", 1.0).safety
    assert live.collision_avoidance and live.check_body
    meter = DistanceMeter()
    pairs = self_collision_pairs(meter.plant, meter.scene_graph.model_inspector(), body=live.check_body)
    assert {"base", "head"} <= {body for pair in pairs for body in (pair.body_a, pair.body_b)}


def test_suppression_lets_the_arms_pass_and_counts_the_contact():
    """Both arms suppressed (input port): the mirror sweep drives them into each other, the contact is counted."""
    T = 4.0
    _, _, logs = run_station(station_scenario(T), _sweep(T, _mirror_targets()), suppress={"right": 1.0, "left": 1.0})
    report = logs["right.avoidance_state"][1]
    assert report[2].min() < 0.0
    assert report[4, -1] >= 1
    assert report[3, -1] == 0


def test_suppression_by_scenario_setting():
    """suppress_right in the scenario: the right arm is never held, the left one is."""
    T = 4.0
    _, _, logs = run_station(station_scenario(T, suppress_right=True), _sweep(T, _mirror_targets()))
    assert logs["right.avoidance_state"][1][3, -1] == 0
    assert logs["left.avoidance_state"][1][3, -1] > 0


def test_random_dual_arm_commands_never_penetrate_nor_pass_a_limit():
    """10^4 ticks of random dual-arm requests through the avoidance's step, with Drake's signed distances at
    the commanded angles (a perfect servo): no checked pair below 0, no command past a limit or speed."""
    meter = DistanceMeter()
    limits = spec.arm_limits()
    q0 = {side: READY_POSE[side].copy() for side in spec.SIDES}
    avoidance = SelfCollisionAvoidance(
        meter.plant,
        meter.scene_graph.model_inspector(),
        self_collision_pairs(meter.plant, meter.scene_graph.model_inspector()),
        q0,
        limits,
        rate_hz=100.0,
        offset_s=0.0,
        time_step=0.002,
        margin_m=MARGIN,
        influence_m=0.1,
        approach_time_s=0.16,
    )
    rng = np.random.default_rng(0)
    current = {side: q.copy() for side, q in q0.items()}
    goal = {side: q.copy() for side, q in q0.items()}
    index = {side: meter.index[side] for side in spec.SIDES}
    worst, max_step = np.inf, limits.velocity * 0.01
    for tick in range(10_000):
        if tick % 50 == 0:  # a new random goal every half second, anywhere in the joint range
            for side in spec.SIDES:
                goal[side] = rng.uniform(limits.lower, limits.upper)
        q = meter.plant.GetPositions(meter.plant_context)
        for side in spec.SIDES:
            q[index[side]] = current[side]
        meter.plant.SetPositions(meter.plant_context, q)
        query = meter.scene_graph.get_query_output_port().Eval(meter.sg_context)
        state = meter.plant.GetPositionsAndVelocities(meter.plant_context)
        requests = {
            side: current[side] + np.clip(goal[side] - current[side], -max_step, max_step) for side in spec.SIDES
        }
        ticks = avoidance.step(query, state, requests, current, list(spec.SIDES))
        for side, outcome in ticks.items():
            worst = min(worst, outcome.min_distance)
            assert np.all(np.abs(outcome.q_next - current[side]) <= max_step + 1e-12)
            assert np.all((outcome.q_next >= limits.lower) & (outcome.q_next <= limits.upper))
            current[side] = outcome.q_next
    assert worst >= 0.0, worst


def test_bad_safety_settings_are_refused_by_name():
    """A negative margin, an unknown link to exclude or a non-boolean flag is a named scenario error."""
    for safety, field in (
        (SafetyConfig(margin_m=-0.01), "safety.margin_m"),
        (SafetyConfig(margin_m=float("nan")), "safety.margin_m"),
        (SafetyConfig(influence_m=0.0), "safety.influence_m"),
        (SafetyConfig(exclude_links=["left_elbow"]), "safety.exclude_links"),
        (SafetyConfig(suppress_left="yes"), "safety.suppress_left"),
    ):
        with pytest.raises(ConfigurationError, match=field.replace(".", r"\.")):
            validate(with_overrides(Scenario(), safety=safety))
    with pytest.raises(ConfigurationError, match="unknown robot link 'right_elbow'"):
        check_body_names(["right_elbow"])
