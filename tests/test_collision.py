"""Tests of the sphere-against-box collision numerics (thesis 5.2.4)."""

import itertools

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from pydrake.math import RigidTransform, RotationMatrix

from drake_baxter.errors import CommandError, ConfigurationError
from drake_baxter.numerics.collision import (
    FORCE_MODELS,
    REGIONS,
    CompiledFeedback,
    OrientedBox,
    feedback_force,
    sphere_box_contact,
)


def rodrigues(axis, angle):
    """Rotation matrix about a unit axis (written here, independent of Drake's RollPitchYaw)."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


R_WB = rodrigues([0.3, -0.5, 0.8], 0.9)
P_WBO_W = np.array([0.6, -0.25, 0.12])
HALF = np.array([0.12, 0.05, 0.08])
BOX = OrientedBox("tilted", RigidTransform(RotationMatrix(R_WB), P_WBO_W), HALF)


def reference_closest_in_box_frame(p_B, half):
    """Closest surface point and unsigned distance by projecting onto each of the 6 face rectangles."""
    best = None
    for axis, sign in itertools.product(range(3), (-1.0, 1.0)):
        q = np.clip(p_B, -half, half)
        q[axis] = sign * half[axis]
        d = np.linalg.norm(p_B - q)
        if best is None or d < best[1]:
            best = (q, d)
    return best


def reference(p_W, radius, R, p_WB, half):
    """Brute-force signed distance and closest point in W."""
    p_B = R.T @ (p_W - p_WB)
    q_B, d = reference_closest_in_box_frame(p_B, half)
    inside = np.all(np.abs(p_B) <= half)
    signed = (-d if inside else d) - radius
    return signed, R @ q_B + p_WB


def region_cases():
    """Every sign pattern s in {-1, 0, 1}^3 with the region name it must produce."""
    for s in itertools.product((-1, 0, 1), repeat=3):
        n = sum(1 for v in s if v != 0)
        if n == 0:
            yield s, "inside"
            continue
        kind = {1: "face", 2: "edge", 3: "corner"}[n]
        yield s, kind + "".join(("+" if v > 0 else "-") + "xyz"[i] for i, v in enumerate(s) if v != 0)


REGION_CASES = list(region_cases())


def test_region_names_cover_all_27():
    """REGIONS lists inside plus 6 faces, 12 edges and 8 corners, matching the test's own naming."""
    assert sorted(REGIONS) == sorted(name for _, name in REGION_CASES)
    assert sum(r.startswith("face") for r in REGIONS) == 6
    assert sum(r.startswith("edge") for r in REGIONS) == 12
    assert sum(r.startswith("corner") for r in REGIONS) == 8


@pytest.mark.parametrize("signs,expected_region", REGION_CASES, ids=[name for _, name in REGION_CASES])
def test_every_region_against_brute_force(signs, expected_region):
    """In each region of an oriented box, region, closest point, distance and normal match brute force."""
    rng = np.random.default_rng(abs(hash(expected_region)) % 2**32)
    radius = 0.03
    for _ in range(20):
        p_B = np.empty(3)
        for i, s in enumerate(signs):
            if s == 0:
                p_B[i] = rng.uniform(-0.9, 0.9) * HALF[i]
            else:
                p_B[i] = s * (HALF[i] + rng.uniform(0.005, 0.2))
        if expected_region == "inside":
            # Keep the nearest face unique so the reference closest point is unambiguous.
            depths = HALF - np.abs(p_B)
            if np.sort(depths)[1] - np.min(depths) < 1e-3:
                continue
        p_W = R_WB @ p_B + P_WBO_W
        result = sphere_box_contact(p_W, radius, BOX)
        ref_signed, ref_closest = reference(p_W, radius, R_WB, P_WBO_W, HALF)
        assert result.region == expected_region
        assert result.box_name == "tilted"
        assert result.signed_distance == pytest.approx(ref_signed, abs=1e-12)
        np.testing.assert_allclose(result.closest_point_W, ref_closest, atol=1e-12)
        assert np.linalg.norm(result.normal_W) == pytest.approx(1.0)
        offset = p_W - ref_closest
        if expected_region == "inside":
            # The offset from the face to an inside centre points inwards; the normal points out.
            np.testing.assert_allclose(result.normal_W, -offset / np.linalg.norm(offset), atol=1e-9)
        else:
            np.testing.assert_allclose(result.normal_W, offset / np.linalg.norm(offset), atol=1e-9)


def test_face_normal_is_box_axis():
    """Over face +y the normal is the box's +y axis in W, whatever the in-plane offset."""
    p_W = R_WB @ np.array([0.1, 0.2, -0.07]) + P_WBO_W
    result = sphere_box_contact(p_W, 0.01, BOX)
    assert result.region == "face+y"
    np.testing.assert_allclose(result.normal_W, R_WB[:, 1], atol=1e-12)


def test_point_on_surface_has_zero_depth():
    """A centre exactly on a face is within bounds (eq. 5.4's <=): "inside", depth 0, that face's normal."""
    box = OrientedBox.from_xyz_rpy("b", [0, 0, 0], [0, 0, 0], [1.0, 1.0, 1.0])
    result = sphere_box_contact([0.25, -0.5, 1.0], 0.1, box)
    assert result.region == "inside"
    assert result.signed_distance == pytest.approx(-0.1)
    np.testing.assert_allclose(result.normal_W, [0, 0, 1])
    np.testing.assert_allclose(result.closest_point_W, [0.25, -0.5, 1.0])


# Thesis's axis-aligned box: centre (P_x, P_y, P_z), half sizes (P_x,size, P_y,size, P_z,size).
P = np.array([0.5, -0.2, 0.1])
SIZE = np.array([0.1, 0.15, 0.05])
AXIS_BOX = OrientedBox.from_xyz_rpy("table_object", P, [0, 0, 0], SIZE)


def test_thesis_eq_5_4_over_the_top():
    """Eq. 5.4: over the xy-plane, D = P_arm,z - P_z,surface and the force is along +z."""
    p_arm = np.array([0.55, -0.1, 0.19])
    assert P[0] - SIZE[0] <= p_arm[0] <= P[0] + SIZE[0]
    assert P[1] - SIZE[1] <= p_arm[1] <= P[1] + SIZE[1]
    D = p_arm[2] - (P[2] + SIZE[2])
    r = 0.05
    result = sphere_box_contact(p_arm, r, AXIS_BOX)
    assert result.region == "face+z"
    assert result.signed_distance + r == pytest.approx(D)
    F = 0.88
    force, distance, contact, name = feedback_force(p_arm, r, [AXIS_BOX], model="constant", constant_force_N=F)
    assert contact and name == "table_object"
    assert distance == pytest.approx(D - r)
    np.testing.assert_allclose(force, [0.0, 0.0, F], atol=1e-15)


def test_thesis_eq_5_6_5_7_y_edge_force_ratios():
    """Eqs. 5.6/5.7: beside the y-edge, D = sqrt(dx^2 + dz^2), F_x/F = |dx|/D, F_z/F = |dz|/D, F_y = 0."""
    p_arm = np.array([0.63, -0.25, 0.17])
    x_corner, z_corner = P[0] + SIZE[0], P[2] + SIZE[2]
    assert x_corner <= p_arm[0] and z_corner <= p_arm[2]
    dx, dz = p_arm[0] - x_corner, p_arm[2] - z_corner
    D = np.hypot(dx, dz)
    r = 0.05
    assert D <= r
    result = sphere_box_contact(p_arm, r, AXIS_BOX)
    assert result.region == "edge+x+z"
    assert result.signed_distance + r == pytest.approx(D)
    F = 0.88
    force, _, contact, _ = feedback_force(p_arm, r, [AXIS_BOX], model="constant", constant_force_N=F)
    assert contact
    assert force[0] / F == pytest.approx(abs(dx) / D)
    assert force[2] / F == pytest.approx(abs(dz) / D)
    assert force[1] == pytest.approx(0.0, abs=1e-15)


def test_spring_model_magnitude():
    """The spring model's force is k * penetration along the normal."""
    p_arm = np.array([0.55, -0.1, 0.17])
    r, k = 0.05, 200.0
    penetration = r - (p_arm[2] - (P[2] + SIZE[2]))
    force, distance, contact, _ = feedback_force(
        p_arm, r, [AXIS_BOX], model="spring", stiffness_N_per_m=k, max_force_N=100.0
    )
    assert contact and distance == pytest.approx(-penetration)
    np.testing.assert_allclose(force, [0, 0, k * penetration])


def test_spring_force_saturates():
    """A deep spring penetration gives a force of norm exactly max_force_N along the normal."""
    force, *_ = feedback_force(
        [0.5, -0.2, 0.16], 0.05, [AXIS_BOX], model="spring", stiffness_N_per_m=1e4, max_force_N=3.3
    )
    np.testing.assert_allclose(force, [0, 0, 3.3])


def test_two_boxes_in_contact_sum():
    """Touching a floor and a wall at once sums both constant forces (sqrt(2) F, under the saturation)."""
    floor = OrientedBox.from_xyz_rpy("floor", [0, 0, -0.5], [0, 0, 0], [1, 1, 0.5])
    wall = OrientedBox.from_xyz_rpy("wall", [-0.5, 0, 0.5], [0, 0, 0], [0.5, 1, 0.5])
    p = [0.02, 0.0, 0.03]
    force, distance, contact, name = feedback_force(p, 0.05, [floor, wall], model="constant", constant_force_N=0.88)
    assert contact and name == "wall"
    assert distance == pytest.approx(-0.03)
    np.testing.assert_allclose(force, [0.88, 0.0, 0.88])


def test_far_box_gives_no_force():
    """Out of contact there is no force, and the distance is the positive clearance."""
    force, distance, contact, name = feedback_force([0.5, -0.2, 0.5], 0.05, [AXIS_BOX], model="spring")
    assert not contact and name == "table_object"
    assert distance == pytest.approx(0.5 - 0.15 - 0.05)
    np.testing.assert_array_equal(force, np.zeros(3))


def test_no_boxes_reports_finite_no_obstacle_distance():
    """Without boxes the distance is the finite no_obstacle_distance, no contact, no name, zero force."""
    force, distance, contact, name = feedback_force([0, 0, 0], 0.05, [], model="constant")
    assert distance == 10.0 and not contact and name is None
    np.testing.assert_array_equal(force, np.zeros(3))
    assert feedback_force([0, 0, 0], 0.05, (), model="constant", no_obstacle_distance=2.5).min_signed_distance == 2.5


def test_from_xyz_rpy_matches_rigid_transform():
    """from_xyz_rpy builds the same box as an explicit RigidTransform."""
    from pydrake.math import RollPitchYaw

    rpy = [0.1, -0.4, 1.2]
    a = OrientedBox.from_xyz_rpy("a", [1, 2, 3], rpy, [0.1, 0.2, 0.3])
    b = OrientedBox("b", RigidTransform(RollPitchYaw(rpy), [1, 2, 3]), [0.1, 0.2, 0.3])
    np.testing.assert_allclose(a.X_WB.GetAsMatrix4(), b.X_WB.GetAsMatrix4())
    p = [1.2, 2.1, 3.5]
    assert sphere_box_contact(p, 0.1, a).signed_distance == sphere_box_contact(p, 0.1, b).signed_distance


def test_box_copies_its_inputs():
    """Changing the caller's array or transform after construction does not change the box."""
    half = np.array([0.1, 0.2, 0.3])
    X = RigidTransform([1.0, 0.0, 0.0])
    box = OrientedBox("c", X, half)
    half[0] = 5.0
    X.set_translation([9.0, 9.0, 9.0])
    np.testing.assert_array_equal(box.half_extents, [0.1, 0.2, 0.3])
    np.testing.assert_array_equal(box.X_WB.translation(), [1.0, 0.0, 0.0])


@pytest.mark.parametrize(
    "half", [[0.1, 0.0, 0.1], [0.1, -0.2, 0.1], [0.1, np.nan, 0.1], [0.1, np.inf, 0.1], [0.1, 0.1]]
)
def test_bad_half_extents_raise(half):
    """Half extents that are not three finite positive numbers raise ConfigurationError naming the field."""
    with pytest.raises(ConfigurationError, match="half_extents"):
        OrientedBox.from_xyz_rpy("bad", [0, 0, 0], [0, 0, 0], half)


def test_bad_pose_raises():
    """A pose that is not a RigidTransform, or a non-finite position or rpy, raises ConfigurationError."""
    with pytest.raises(ConfigurationError, match="X_WB"):
        OrientedBox("bad", np.eye(4), [0.1, 0.1, 0.1])
    with pytest.raises(ConfigurationError, match="p_WBo_W"):
        OrientedBox.from_xyz_rpy("bad", [0, np.nan, 0], [0, 0, 0], [0.1, 0.1, 0.1])
    with pytest.raises(ConfigurationError, match="rpy_WB"):
        OrientedBox.from_xyz_rpy("bad", [0, 0, 0], [0, np.inf, 0], [0.1, 0.1, 0.1])
    with pytest.raises(ConfigurationError, match="name"):
        OrientedBox.from_xyz_rpy("", [0, 0, 0], [0, 0, 0], [0.1, 0.1, 0.1])


@pytest.mark.parametrize("radius", [0.0, -0.1, np.nan, np.inf, "a"])
def test_bad_radius_raises(radius):
    """A radius that is not finite and > 0 raises ConfigurationError naming radius."""
    with pytest.raises(ConfigurationError, match="radius"):
        sphere_box_contact([0, 0, 0], radius, AXIS_BOX)
    with pytest.raises(ConfigurationError, match="radius"):
        feedback_force([0, 0, 0], radius, [AXIS_BOX], model="constant")


@pytest.mark.parametrize("p", [[np.nan, 0, 0], [0, np.inf, 0], [0, 0], "abc"])
def test_bad_position_raises_command_error(p):
    """A non-finite or misshapen sphere centre raises CommandError naming p_WEo_W."""
    with pytest.raises(CommandError, match="p_WEo_W"):
        sphere_box_contact(p, 0.05, AXIS_BOX)
    with pytest.raises(CommandError, match="p_WEo_W"):
        feedback_force(p, 0.05, [AXIS_BOX], model="constant")


def test_overflowing_position_raises_command_error():
    """A finite centre so large that the distance overflows raises CommandError, never returns NaN."""
    with pytest.raises(CommandError, match="overflow"):
        sphere_box_contact([1.7e308, -1.7e308, 1.7e308], 0.05, BOX)


def test_bad_model_lists_choices():
    """An unknown force model raises ConfigurationError whose message lists the allowed models."""
    with pytest.raises(ConfigurationError, match="constant.*spring"):
        feedback_force([0, 0, 0], 0.05, [AXIS_BOX], model="magnetic")


@pytest.mark.parametrize("field", ["constant_force_N", "stiffness_N_per_m", "max_force_N", "no_obstacle_distance"])
@pytest.mark.parametrize("value", [0.0, -1.0, np.nan, np.inf])
def test_bad_force_parameters_raise(field, value):
    """Force parameters that are not finite and > 0 raise ConfigurationError naming the field."""
    with pytest.raises(ConfigurationError, match=field):
        feedback_force([0, 0, 0], 0.05, [AXIS_BOX], model="constant", **{field: value})


def test_bad_boxes_raise():
    """Non-box entries and repeated box names raise ConfigurationError."""
    with pytest.raises(ConfigurationError, match="OrientedBox"):
        feedback_force([0, 0, 0], 0.05, [AXIS_BOX, "box"], model="constant")
    with pytest.raises(ConfigurationError, match="distinct names"):
        feedback_force([0, 0, 0], 0.05, [AXIS_BOX, AXIS_BOX], model="constant")
    with pytest.raises(ConfigurationError, match="iterable"):
        feedback_force([0, 0, 0], 0.05, 3, model="constant")


# ----------------------------------------------------------------------------- property tests

finite = st.floats(-1.0, 1.0, allow_nan=False)
boxes = st.builds(
    lambda name, p, rpy, half: OrientedBox.from_xyz_rpy(name, p, rpy, half),
    st.just("box"),
    st.tuples(finite, finite, finite),
    st.tuples(*[st.floats(-np.pi, np.pi)] * 3),
    st.tuples(*[st.floats(0.01, 0.5)] * 3),
)
points = st.tuples(*[st.floats(-1.5, 1.5, allow_nan=False)] * 3).map(np.array)
radii = st.floats(0.005, 0.2)
models = st.sampled_from(FORCE_MODELS)


@st.composite
def box_and_nearby_point(draw):
    """A random box and a point within about 0.3 m of it, so contact and clearance both occur often."""
    box = draw(boxes)
    u = np.array(draw(st.tuples(*[st.floats(-1.0, 1.0)] * 3)))
    return box, box.X_WB.multiply(u * (box.half_extents + 0.3))


def box_many(draw_boxes):
    """The drawn boxes under distinct names (feedback_force requires them)."""
    return [OrientedBox(f"b{i}", b.X_WB, b.half_extents) for i, b in enumerate(draw_boxes)]


@settings(max_examples=150, deadline=None)
@given(
    st.lists(boxes, max_size=4).map(box_many),
    points,
    radii,
    models,
    st.floats(0.1, 5.0),
    st.floats(10.0, 5000.0),
    st.floats(0.1, 5.0),
)
def test_force_norm_never_exceeds_max(many, p, radius, model, f_const, k, f_max):
    """For any boxes and model the force norm is at most max_force_N and everything is finite."""
    force, distance, _, _ = feedback_force(
        p, radius, many, model=model, constant_force_N=f_const, stiffness_N_per_m=k, max_force_N=f_max
    )
    assert np.all(np.isfinite(force)) and np.isfinite(distance)
    assert np.linalg.norm(force) <= f_max * (1 + 1e-12)


@settings(max_examples=150, deadline=None)
@given(box_and_nearby_point(), radii)
def test_constant_force_nonzero_iff_contact(box_point, radius):
    """One box, constant model: the force is nonzero exactly when signed distance <= 0."""
    box, p = box_point
    force, distance, contact, _ = feedback_force(p, radius, [box], model="constant")
    assert contact == (distance <= 0.0)
    assert (np.linalg.norm(force) > 0.0) == contact


@settings(max_examples=150, deadline=None)
@given(box_and_nearby_point(), radii)
def test_spring_force_nonzero_iff_penetrating(box_point, radius):
    """One box, spring model: the force is nonzero exactly when penetration > 0 (zero at first touch)."""
    box, p = box_point
    force, distance, contact, _ = feedback_force(p, radius, [box], model="spring")
    assert contact == (distance <= 0.0)
    assert (np.linalg.norm(force) > 0.0) == (distance < 0.0)


@settings(max_examples=200, deadline=None)
@given(box_and_nearby_point(), radii, models)
def test_force_points_away_from_box(box_point, radius, model):
    """Outside, dot(force, p - closest) >= 0; inside, the force is along the nearest face's outward normal."""
    box, p = box_point
    result = sphere_box_contact(p, radius, box)
    force, *_ = feedback_force(p, radius, [box], model=model)
    if result.region == "inside":
        R = box.X_WB.rotation().matrix()
        n_B = R.T @ result.normal_W
        # The normal is a box axis, and the closest point lies on that face.
        assert np.count_nonzero(np.abs(n_B) > 0.5) == 1
        c_B = R.T @ (result.closest_point_W - box.X_WB.translation())
        axis = int(np.argmax(np.abs(n_B)))
        assert c_B[axis] * n_B[axis] == pytest.approx(box.half_extents[axis])
        assert force @ result.normal_W >= 0.0
    else:
        assert force @ (p - result.closest_point_W) >= -1e-15


def snapped_points(box_draw, fractions, snaps, signs):
    """Box-frame point with some coordinates on the region boundaries |p_i| = h_i, mapped to W."""
    half = box_draw.half_extents
    p_B = np.array(fractions) * 1.5 * half
    for i in range(3):
        if snaps[i]:
            p_B[i] = signs[i] * half[i]
    return box_draw.X_WB.multiply(p_B)


@settings(max_examples=200, deadline=None)
@given(
    boxes,
    st.tuples(*[st.floats(-1.0, 1.0)] * 3),
    st.tuples(*[st.booleans()] * 3),
    st.tuples(*[st.sampled_from([-1.0, 1.0])] * 3),
    st.tuples(*[st.floats(-1e-4, 1e-4)] * 3),
)
def test_signed_distance_continuous_across_region_boundaries(box, fractions, snaps, signs, delta):
    """Near region boundaries the signed distance is 1-Lipschitz: |sd(p) - sd(q)| <= |p - q|."""
    p = snapped_points(box, fractions, snaps, signs)
    q = p + np.array(delta)
    sd_p = sphere_box_contact(p, 0.05, box).signed_distance
    sd_q = sphere_box_contact(q, 0.05, box).signed_distance
    assert abs(sd_p - sd_q) <= np.linalg.norm(q - p) + 1e-12


@settings(max_examples=150, deadline=None)
@given(box_and_nearby_point(), radii)
def test_signed_distance_matches_brute_force(box_point, radius):
    """For random boxes and points, signed distance and closest point match the face-projection reference."""
    box, p = box_point
    R = box.X_WB.rotation().matrix()
    ref_signed, ref_closest = reference(p, radius, R, box.X_WB.translation(), box.half_extents)
    result = sphere_box_contact(p, radius, box)
    assert result.signed_distance == pytest.approx(ref_signed, abs=1e-12)
    if result.region != "inside":
        np.testing.assert_allclose(result.closest_point_W, ref_closest, atol=1e-12)


@settings(max_examples=300, deadline=None)
@given(
    st.lists(boxes, max_size=4).map(box_many),
    st.data(),
    radii,
    models,
    st.floats(0.1, 5.0),
    st.floats(10.0, 5000.0),
    st.floats(0.1, 5.0),
)
def test_compiled_feedback_equals_feedback_force(many, data, radius, model, f_const, k, f_max):
    """CompiledFeedback (what the estimator system runs) agrees with feedback_force: force and distance to
    1e-12, the same contact flag and nearest box, near and inside the boxes as well as far away."""
    if many and data.draw(st.booleans()):
        box = many[data.draw(st.integers(0, len(many) - 1))]
        u = np.array(data.draw(st.tuples(*[st.floats(-1.3, 1.3)] * 3)))
        p = box.X_WB.multiply(u * box.half_extents)
    else:
        p = data.draw(points)
    # Away from where the region or normal is decided by rounding (a symmetry plane, a face's
    # plane, equal depths): there either implementation's answer is as right as the other's.
    for box in many:
        p_B = np.abs(box.X_WB.inverse().multiply(p))
        depth = np.sort(box.half_extents - p_B)
        assume(np.all(p_B > 1e-9) and np.all(np.abs(p_B - box.half_extents) > 1e-9) and depth[1] - depth[0] > 1e-9)
    parameters = dict(model=model, constant_force_N=f_const, stiffness_N_per_m=k, max_force_N=f_max)
    ours = CompiledFeedback(radius, many, **parameters)(p)
    reference = feedback_force(p, radius, many, **parameters)
    np.testing.assert_allclose(ours.force_W, reference.force_W, atol=1e-12, rtol=0)
    assert ours.min_signed_distance == pytest.approx(reference.min_signed_distance, abs=1e-12)
    assert (ours.in_contact, ours.nearest_box_name) == (reference.in_contact, reference.nearest_box_name)


def test_compiled_feedback_rejects_what_feedback_force_rejects():
    """Bad parameters fail at construction; a NaN or overflowing position raises CommandError."""
    with pytest.raises(ConfigurationError, match="model"):
        CompiledFeedback(0.05, [AXIS_BOX], model="magnet")
    compiled = CompiledFeedback(0.05, [AXIS_BOX], model="constant")
    with pytest.raises(CommandError):
        compiled([np.nan, 0.0, 0.0])
    with pytest.raises(CommandError, match="overflow"):
        compiled([1e308, -1e308, 1e308])
    assert CompiledFeedback(0.05, [], model="spring")([0.0, 0.0, 0.0]).min_signed_distance == 10.0
