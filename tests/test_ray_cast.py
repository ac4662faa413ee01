"""The closed-form ray casts (numerics/ray_cast.py) against hand-derived hits, Drake's signed distance and
invariants."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.geometry import Box, Cylinder, GeometryInstance, ProximityProperties, SceneGraph, Sphere
from pydrake.math import RigidTransform

from drake_baxter.numerics.ray_cast import ray_box, ray_cylinder, ray_hit, ray_sphere

finite = st.floats(-2.0, 2.0, allow_nan=False)
size = st.floats(0.01, 1.0, allow_nan=False)


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v)


def test_box_face_hit_is_the_gap_over_the_cosine():
    """A ray at angle a to a face's normal, from h in front of it, meets it after h / cos(a)."""
    a = math.radians(30.0)
    assert ray_box([0.0, 0.0, 1.0], [math.sin(a), 0.0, -math.cos(a)], [0.5, 0.5, 0.2]) == pytest.approx(
        0.8 / math.cos(a), rel=1e-12
    )


def test_box_missed_pointing_away_or_beside():
    """A ray pointing away from the box, or passing beside it, never hits."""
    assert ray_box([0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [0.1] * 3) == math.inf
    assert ray_box([0.0, 0.3, 1.0], [0.0, 0.0, -1.0], [0.1] * 3) == math.inf


def test_origin_inside_reads_zero():
    """A ray starting inside a solid meets it at once."""
    assert ray_box([0.01, 0.0, 0.0], [1.0, 0.0, 0.0], [0.1] * 3) == 0.0
    assert ray_sphere([0.01, 0.0, 0.0], [1.0, 0.0, 0.0], 0.1) == 0.0
    assert ray_cylinder([0.0, 0.0, 0.05], [1.0, 0.0, 0.0], 0.1, 0.2) == 0.0


def test_sphere_chord_closed_form():
    """A ray offset b from the centre meets a sphere of radius r at d - sqrt(r^2 - b^2)."""
    assert ray_sphere([-2.0, 0.3, 0.0], [1.0, 0.0, 0.0], 0.5) == pytest.approx(2.0 - math.sqrt(0.25 - 0.09), rel=1e-12)
    assert ray_sphere([-2.0, 0.6, 0.0], [1.0, 0.0, 0.0], 0.5) == math.inf


def test_cylinder_side_and_cap():
    """The round side (chord) and the flat cap (axis-parallel ray) of a cylinder along z."""
    assert ray_cylinder([-1.0, 0.06, 0.0], [1.0, 0.0, 0.0], 0.1, 0.4) == pytest.approx(1.0 - math.sqrt(0.01 - 0.0036))
    assert ray_cylinder([0.05, 0.0, 1.0], [0.0, 0.0, -1.0], 0.1, 0.4) == pytest.approx(0.8)
    assert ray_cylinder([0.15, 0.0, 1.0], [0.0, 0.0, -1.0], 0.1, 0.4) == math.inf
    assert ray_cylinder([-1.0, 0.0, 0.3], [1.0, 0.0, 0.0], 0.1, 0.4) == math.inf  # above the top cap


def test_unknown_kind_is_refused():
    """A shape kind without a closed form is a clear error."""
    with pytest.raises(ValueError, match="shape kind must be one of"):
        ray_hit("mesh", (), [0, 0, 0], [1, 0, 0])


def _scene_graph_distance(shape, point):
    """Drake's own signed distance from ``point`` to ``shape`` at the world origin."""
    scene_graph = SceneGraph()
    source = scene_graph.RegisterSource("test")
    geometry = scene_graph.RegisterAnchoredGeometry(source, GeometryInstance(RigidTransform(), shape, "g"))
    scene_graph.AssignRole(source, geometry, ProximityProperties())
    context = scene_graph.CreateDefaultContext()
    query = scene_graph.get_query_output_port().Eval(context)
    return query.ComputeSignedDistanceToPoint(np.asarray(point, dtype=float))[0].distance


@settings(max_examples=40, deadline=None)
@given(
    st.tuples(finite, finite, finite),
    st.tuples(finite, finite, finite),
    st.tuples(size, size, size),
    st.sampled_from(["box", "sphere", "cylinder"]),
)
def test_a_hit_lies_on_the_surface_and_no_nearer_point_is_inside(origin, direction, extents, kind):
    """Where the ray hits, Drake's signed distance is 0; at the origin it is no more than the hit distance."""
    u = np.asarray(direction)
    if np.linalg.norm(u) < 1e-3:
        return
    u = unit(u)
    p = np.asarray(origin)
    shape, parameters = {
        "box": (Box(*(2 * np.asarray(extents))), extents),
        "sphere": (Sphere(extents[0]), extents[:1]),
        "cylinder": (Cylinder(extents[0], extents[1]), extents[:2]),
    }[kind]
    t = ray_hit(kind, parameters, p, u)
    phi_origin = _scene_graph_distance(shape, p)
    if t == math.inf:
        assert phi_origin > 0.0
        return
    assert t >= 0.0
    assert phi_origin <= t + 1e-9  # the nearest surface is no farther than the one along the ray
    if t > 0.0:
        assert abs(_scene_graph_distance(shape, p + t * u)) < 1e-9


@settings(max_examples=60, deadline=None)
@given(st.tuples(finite, finite, finite), st.tuples(size, size, size), st.floats(0.1, 3.0))
def test_a_ray_at_the_centre_from_outside_always_hits(origin, extents, scale):
    """A ray aimed at the centre of a box from outside it hits, no farther than the centre; scaling the scene scales
    t."""
    p = np.asarray(origin)
    if np.all(np.abs(p) <= extents):
        return
    u = unit(-p)
    t = ray_box(p, u, extents)
    assert 0.0 < t <= np.linalg.norm(p) + 1e-12
    assert ray_box(scale * p, u, scale * np.asarray(extents)) == pytest.approx(scale * t, rel=1e-9)


@settings(max_examples=50, deadline=None)
@given(
    st.lists(
        st.tuples(st.tuples(finite, finite, finite), st.tuples(finite, finite, finite), st.tuples(size, size, size)),
        min_size=1,
        max_size=6,
    )
)
def test_the_vectorized_box_cast_equals_the_scalar_one(rays):
    """ray_boxes gives ray_box's distance for each row, axis-parallel directions included."""
    from drake_baxter.numerics.ray_cast import ray_boxes

    p = np.array([r[0] for r in rays])
    u = np.array([r[1] for r in rays])
    u[:, 0] = np.where(np.abs(u[:, 0]) < 0.5, 0.0, u[:, 0])  # some exactly parallel to a slab
    h = np.array([r[2] for r in rays])
    expected = [ray_box(p[i], u[i], h[i]) for i in range(len(rays))]
    np.testing.assert_array_equal(ray_boxes(p, u, h), expected)


def test_a_tiny_direction_component_is_a_slab_never_left_without_a_warning():
    """A direction component so small that its slab bounds overflow (5e-324) casts as the scalar cast
    and the limit say (the slab's bounds at infinity), with no overflow warning."""
    import warnings

    from drake_baxter.numerics.ray_cast import ray_boxes

    p, u, h = np.array([[-2.0, 0.1, 0.0]]), np.array([[1.0, 5e-324, 0.0]]), np.full((1, 3), 0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert ray_boxes(p, u, h)[0] == ray_box(p[0], u[0], h[0]) == 1.5
