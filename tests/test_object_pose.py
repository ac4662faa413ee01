"""Object pose estimation (perception/object_pose.py, systems/object_pose_estimator.py) and collision
feedback from the estimated boxes (the CollisionFeedbackEstimator's boxes port, collision.obstacles_from)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import settings as hsettings
from hypothesis import strategies as st
from pydrake.common.value import AbstractValue
from pydrake.geometry import Meshcat
from pydrake.math import RigidTransform, RollPitchYaw
from pydrake.perception import PointCloud

from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.collision import OrientedBox, feedback_force
from drake_baxter.perception.object_pose import (
    MAX_KEPT,
    MAX_POINTS,
    MIN_SEEN_TO_KEEP,
    EstimatedBox,
    EstimatorSettings,
    Primitive,
    TrackerState,
    check_points,
    downsample,
    estimate_boxes,
    estimate_frame,
    fit_planes,
    initial_state,
    plane_box,
    signed_distance,
    update_tracks,
)
from drake_baxter.robot.model import READY_POSE
from drake_baxter.ros.kinect import KinectTopicEstimator
from drake_baxter.stations.visualization import KinectBoxesOverlay
from drake_baxter.systems.collision_feedback import CollisionFeedbackEstimator
from drake_baxter.systems.object_pose_estimator import (
    ObjectPoseEstimator,
    RobotShapes,
    tracked_boxes,
)

SETTINGS = EstimatorSettings()


class _NoRospy:
    """Enough of rospy for KinectTopicEstimator to be built without a master (its subscriptions unused)."""

    class Subscriber:
        def __init__(self, *args, **kwargs):
            pass

        def unregister(self):
            pass


TABLE_Z = -0.10
#: The stated errors of a box seen from above and one side with 3 mm noise (ours): centre and extents
#: 1.5 cm, height 1 cm, yaw 3.5 degrees (over 400 random poses of the test below the yaw error was 0.6
#: degrees median, 2.3 at the 99th percentile, 2.55 at worst; hypothesis found 3.02 at yaw -0.0625 rad,
#: x 0.78125 m, seed 247, with the estimator before and after issue 23's speed-up alike).
CENTRE_M, EXTENT_M, HEIGHT_M, YAW_RAD = 0.015, 0.015, 0.01, math.radians(3.5)


def _surface_samples(rng, half, X: RigidTransform, spacing=0.006, faces=("+z", "+x", "-x", "+y", "-y")):
    """Points on the named faces of a box (half extents ``half``) posed at X, one per ``spacing``^2."""
    points = []
    for face in faces:
        axis, sign = "xyz".index(face[1]), 1.0 if face[0] == "+" else -1.0
        others = [i for i in range(3) if i != axis]
        n = max(2, int(4 * half[others[0]] * half[others[1]] / spacing**2))
        p = np.zeros((n, 3))
        p[:, axis] = sign * half[axis]
        for i in others:
            p[:, i] = rng.uniform(-half[i], half[i], n)
        points.append(p)
    p = np.vstack(points)
    return p @ X.rotation().matrix().T + X.translation()


def _table(rng, noise=0.003):
    top = _surface_samples(rng, [0.3, 0.8, 0.02], RigidTransform([0.85, 0.0, TABLE_Z - 0.02]), 0.012, ("+z",))
    return top + rng.normal(0, noise, top.shape)


def _box_points(rng, centre_xy, yaw, size, noise=0.003):
    half = np.asarray(size) / 2.0
    X = RigidTransform(RollPitchYaw(0, 0, yaw), [centre_xy[0], centre_xy[1], TABLE_Z + half[2]])
    points = _surface_samples(rng, half, X, faces=("+z", "+x", "+y", "-y"))  # the far side unseen
    return points + rng.normal(0, noise, points.shape)


def _wrap_half_pi(angle):
    return (angle + math.pi / 2) % math.pi - math.pi / 2


@hsettings(max_examples=10, deadline=None)
@given(yaw=st.floats(-1.5, 1.5), x=st.floats(0.7, 1.0), y=st.floats(-0.5, 0.5), seed=st.integers(0, 1000))
def test_plane_and_boxes_at_known_poses_are_found(yaw, x, y, seed):
    """A table top and a 0.16 x 0.08 x 0.12 m box on it: the plane within 5 mm and 1 degree, the box's centre
    and extents within 1.5 cm, its height within 1 cm, its yaw (of the longer side, modulo pi) within 3.5 degrees."""
    rng = np.random.default_rng(seed)
    size = (0.16, 0.08, 0.12)
    cloud = np.vstack([_table(rng), _box_points(rng, (x, y), yaw, size)])
    plane, boxes = estimate_boxes(cloud, SETTINGS, np.random.default_rng(seed))
    assert plane.normal[2] > math.cos(math.radians(1.0))
    assert abs(plane.offset - TABLE_Z) < 0.005
    assert len(boxes) == 1
    box = boxes[0]
    assert np.linalg.norm(box.p_WBo_W[:2] - [x, y]) < CENTRE_M
    assert abs(box.p_WBo_W[2] - (TABLE_Z + size[2] / 2)) < HEIGHT_M
    assert np.all(np.abs(2 * box.half_extents[:2] - size[:2]) < EXTENT_M)
    assert abs(box.height - size[2]) < HEIGHT_M
    assert abs(_wrap_half_pi(box.yaw - yaw)) < YAW_RAD


def test_the_plane_as_a_box():
    """The table top becomes a box whose top is the plane (within 5 mm), as large as the top (within 3 cm)
    and turned with it (modulo pi/2)."""
    rng = np.random.default_rng(8)
    plane, _ = estimate_boxes(_table(rng), SETTINGS, rng)
    box = plane_box(plane, 0.1)
    assert abs(box.p_WBo_W[2] + box.half_extents[2] - TABLE_Z) < 0.005
    assert box.p_WBo_W[:2] == pytest.approx([0.85, 0.0], abs=0.03)
    assert sorted(2 * box.half_extents[:2]) == pytest.approx([0.6, 1.6], abs=0.03)
    assert abs((box.yaw + math.pi / 4) % (math.pi / 2) - math.pi / 4) < YAW_RAD


def test_several_boxes_largest_first():
    """Three separated boxes give three boxes, largest cluster first, each near its own."""
    rng = np.random.default_rng(3)
    truth = [
        ((0.8, -0.4), 0.0, (0.2, 0.12, 0.1)),
        ((0.9, 0.0), 0.5, (0.1, 0.06, 0.2)),
        ((0.75, 0.4), -0.3, (0.06, 0.05, 0.08)),
    ]
    cloud = np.vstack([_table(rng)] + [_box_points(rng, c, yaw, s) for c, yaw, s in truth])
    _, boxes = estimate_boxes(cloud, SETTINGS, rng)
    assert len(boxes) == 3
    assert [b.points for b in boxes] == sorted([b.points for b in boxes], reverse=True)
    for centre, _, size in truth:
        nearest = min(boxes, key=lambda b: np.linalg.norm(b.p_WBo_W[:2] - centre))
        assert np.linalg.norm(nearest.p_WBo_W[:2] - centre) < CENTRE_M
        assert abs(nearest.height - size[2]) < HEIGHT_M


def _robot_points(rng, shapes: RobotShapes, spacing=0.01):
    """Points on the surfaces of the robot's collision shapes (what a depth camera would see, and more)."""
    points = []
    for primitive in shapes.primitives():
        X = RigidTransform(primitive.X_WG)
        if primitive.kind == "box":
            points.append(_surface_samples(rng, primitive.size, X, spacing, ("+x", "-x", "+y", "-y", "+z", "-z")))
        elif primitive.kind == "cylinder":
            radius, half_length = primitive.size
            n = max(4, int(2 * math.pi * radius * 2 * half_length / spacing**2))
            angle, z = rng.uniform(0, 2 * math.pi, n), rng.uniform(-half_length, half_length, n)
            local = np.column_stack([radius * np.cos(angle), radius * np.sin(angle), z])
            points.append(local @ X.rotation().matrix().T + X.translation())
    return np.vstack(points)


def test_the_robots_own_arm_in_view_yields_no_box():
    """The robot's geometry at its measured angles (a right arm reaching down over the table, its hand 6 cm
    above the top) among the cloud gives no box when removed, and boxes when it is not."""
    shapes = RobotShapes()
    q = {"right": np.array([0.3, 0.2, 0.0, 0.9, 0.0, 0.5, 0.0]), "left": READY_POSE["left"]}
    shapes.set_arms(q)
    rng = np.random.default_rng(4)
    robot = _robot_points(rng, shapes)
    robot += rng.normal(0, 0.003, robot.shape)
    cloud = np.vstack([_table(rng), robot])
    over_table = robot[(robot[:, 0] > 0.6) & (robot[:, 2] > TABLE_Z + 0.02) & (robot[:, 2] < TABLE_Z + 0.6)]
    assert len(over_table) > 200  # the arm is really over the table, in the estimator's height band
    _, kept = estimate_boxes(cloud, SETTINGS, np.random.default_rng(0))
    assert len(kept) >= 1
    _, boxes = estimate_boxes(cloud, SETTINGS, np.random.default_rng(0), shapes.primitives())
    assert boxes == []


def test_signed_distance_against_closed_forms():
    """Box, cylinder and sphere distances at points with known answers (outside, on an edge's diagonal, inside)."""
    X = RigidTransform(RollPitchYaw(0, 0, math.pi / 2), [1.0, 0.0, 0.0]).GetAsMatrix4()
    box = Primitive("box", X, (0.1, 0.2, 0.3))  # in W the x half extent is 0.2 (turned 90 degrees)
    points = np.array([[1.5, 0.0, 0.0], [1.3, 0.2, 0.0], [1.0, 0.0, 0.0]])
    assert signed_distance(points, box) == pytest.approx([0.3, math.hypot(0.1, 0.1), -0.1])
    cylinder = Primitive("cylinder", np.eye(4), (0.1, 0.5))
    assert signed_distance(np.array([[0.3, 0, 0], [0.0, 0, 0.7], [0.05, 0, 0]]), cylinder) == pytest.approx(
        [0.2, 0.2, -0.05]
    )
    assert signed_distance(np.array([[0.0, 0.3, 0.4]]), Primitive("sphere", np.eye(4), (0.1,))) == pytest.approx([0.4])


def _box_at(x, y):
    return EstimatedBox(
        p_WBo_W=np.array([x, y, 0.0]), yaw=0.0, half_extents=np.array([0.03, 0.03, 0.1]), height=0.2, R_WB=np.eye(3)
    )


def test_identities_stay_while_an_object_is_carried():
    """An object carried 2 cm per frame past a still one keeps its identity, the still one too; a track unseen
    for more than track_max_missed frames ends and a new object gets a new identity."""
    state, identities = TrackerState(), set()
    for k in range(30):  # the detections come in either order
        state = update_tracks(
            state, [_box_at(0.8, -0.3 + 0.02 * k), _box_at(0.9, 0.3)][:: 1 if k % 2 else -1], SETTINGS
        )
        assert [t.identity for t in state.tracks] == [0, 1]
        (moving,) = [t.identity for t in state.tracks if abs(t.box.p_WBo_W[0] - 0.8) < 1e-9]
        identities.add(moving)
    assert identities == {1}  # the first frame listed the still one first
    for _ in range(SETTINGS.track_max_missed):
        state = update_tracks(state, [_box_at(0.9, 0.3)], SETTINGS)
    assert [t.identity for t in state.tracks] == [0, 1]  # held while missed
    state = update_tracks(state, [_box_at(0.9, 0.3), _box_at(0.6, 0.0)], SETTINGS)
    assert [t.identity for t in state.tracks] == [0, 2]


def _hand_at(x, y, z, half=(0.035, 0.035, 0.08)):
    X_WG = np.eye(4)
    X_WG[:3, 3] = [x, y, z]
    return Primitive("box", X_WG, half)


def test_a_track_lost_behind_the_robot_is_found_again_where_the_hand_took_it_or_where_it_stood():
    """A box lost near a robot shape (within robot_margin_m plus cluster_radius_m of it) is kept past
    track_max_missed, hidden (no collision box), and a detection where that shape took it (carried) or
    where it stood (only hidden by an arm) gets its identity back; one lost in the open still ends after
    track_max_missed frames, and a kept one after track_max_behind."""
    far = _box_at(0.9, 0.5)
    for carried in (True, False):
        hand = _hand_at(0.8, 0.0, 0.15)  # 0.15 - 0.08 above the box's centre: within 0.06 + 0.1
        state = TrackerState()
        for _ in range(MIN_SEEN_TO_KEEP):  # an object the tracker has seen, not a flicker
            state = update_tracks(state, [_box_at(0.8, 0.0), far], SETTINGS, [hand])
        for k in range(1, 21):  # the hand moves 2 cm a frame along y; neither box is seen
            hand = _hand_at(0.8, 0.02 * k, 0.15)
            state = update_tracks(state, [], SETTINGS, [hand])
            names = [box.name for box in tracked_boxes(state)]
            assert names == (["kinect_0", "kinect_1"] if k <= SETTINGS.track_max_missed else [])
        assert [(t.identity, t.hidden) for t in state.tracks] == [(0, True)]  # the far one ended
        found = _box_at(0.8, 0.4 + 0.03) if carried else _box_at(0.8, 0.0 + 0.03)
        state = update_tracks(state, [found], SETTINGS, [_hand_at(0.8, 0.4, 0.6)])
        assert [(t.identity, t.hidden, t.missed) for t in state.tracks] == [(0, False, 0)]
    settings, hand = EstimatorSettings(track_max_behind=8), [_hand_at(0.8, 0.0, 0.15)]
    state = TrackerState()
    for _ in range(MIN_SEEN_TO_KEEP):
        state = update_tracks(state, [_box_at(0.8, 0.0)], settings, hand)
    for _ in range(8):
        state = update_tracks(state, [], settings, hand)
    assert [t.identity for t in state.tracks] == [0]
    state = update_tracks(state, [], settings, hand)
    assert state.tracks == ()


def test_only_a_track_seen_in_a_few_frames_is_kept_and_only_the_most_recently_lost_few():
    """A box found in fewer than MIN_SEEN_TO_KEEP frames and lost at the hand ends after track_max_missed
    as in the open (a flicker is no object); of more than MAX_KEPT lost at once behind the robot the
    MAX_KEPT most recently lost are kept hidden."""
    hand = [_hand_at(0.8, 0.0, 0.15)]
    state = update_tracks(TrackerState(), [_box_at(0.8, 0.0)], SETTINGS, hand)
    for _ in range(SETTINGS.track_max_missed + 1):
        state = update_tracks(state, [], SETTINGS, hand)
    assert state.tracks == ()
    row = [_hand_at(0.5 + 0.2 * k, 0.0, 0.15) for k in range(MAX_KEPT + 2)]  # a hand over each box
    boxes = [_box_at(0.5 + 0.2 * k, 0.0) for k in range(MAX_KEPT + 2)]
    state = TrackerState()
    for _ in range(MIN_SEEN_TO_KEEP):
        state = update_tracks(state, boxes, SETTINGS, row)
    for k in range(MAX_KEPT + 2):  # lost one after the other, the first first
        state = update_tracks(state, boxes[k + 1 :], SETTINGS, row)
    for _ in range(SETTINGS.track_max_missed + 1):
        state = update_tracks(state, [], SETTINGS, row)
    assert [t.identity for t in state.tracks] == list(range(2, MAX_KEPT + 2))
    assert all(t.hidden for t in state.tracks)


def test_a_track_handed_over_to_the_other_hand_is_found_where_that_hand_took_it():
    """A box lost behind hand A, carried 20 cm, then met by hand B, which leaves with it while A goes the other
    way: found 2 cm from where B took it, it gets its identity back (B was anchored to the carried box while
    it came nearer and kept that anchor from where the hands parted); with B's shape out of the list (no
    hand-over seen) the same detection is another object."""

    def run(with_b: bool):
        a, b = [0.0], [0.6]

        def shapes():
            return [_hand_at(0.8, a[0], 0.15)] + ([_hand_at(0.8, b[0], 0.15)] if with_b else [])

        state = TrackerState()
        for _ in range(MIN_SEEN_TO_KEEP):
            state = update_tracks(state, [_box_at(0.8, 0.0)], SETTINGS, shapes())
        for _ in range(10):  # A carries it 20 cm
            a[0] += 0.02
            state = update_tracks(state, [], SETTINGS, shapes())
        for _ in range(9):  # B comes to it: 0.6 -> 0.24
            b[0] -= 0.04
            state = update_tracks(state, [], SETTINGS, shapes())
        for _ in range(15):  # they part: A to -0.3, B to 0.54 with the object
            a[0], b[0] = a[0] - 0.5 / 15, b[0] + 0.02
            state = update_tracks(state, [], SETTINGS, shapes())
        assert [(t.identity, t.hidden) for t in state.tracks] == [(0, True)]
        return update_tracks(state, [_box_at(0.8, b[0] - 0.04 + 0.02)], SETTINGS, shapes())

    assert [(t.identity, t.hidden) for t in run(True).tracks] == [(0, False)]
    assert [(t.identity, t.hidden) for t in run(False).tracks] == [(0, True), (1, False)]


def test_an_object_the_hand_grasps_carries_and_puts_down_keeps_its_identity():
    """Through the whole estimator (estimate_frame, the robot's points removed): a 6 x 6 x 20 cm bottle the
    hand closes on, lifts 15 cm, carries 35 cm and puts down is seen again as the same track, its points
    taken with the hand's while carried (no box then), and the bottle beside it keeps its own; with no
    track kept behind the robot (track_max_behind 0) the bottle comes back as a new identity."""

    def run(settings):
        rng = np.random.default_rng(3)
        start, end, lift = np.array([0.8, -0.2]), np.array([0.8, 0.15]), 0.15
        centre_z = TABLE_Z + 0.1
        path = [(start, 0.0, 0.5)] * 4  # (bottle xy, bottle lift, the hand above the bottle's centre)
        path += [(start, 0.0, 0.5 - 0.1 * k) for k in range(1, 6)]  # the hand comes down over it
        path += [(start, lift * k / 5, 0.0) for k in range(1, 6)]
        path += [(start + (end - start) * k / 10, lift, 0.0) for k in range(1, 11)]
        path += [(end, lift * (1 - k / 5), 0.0) for k in range(1, 6)]
        path += [(end, 0.0, 0.5)] * 4  # let go: the hand rises
        state, seen = initial_state(), []
        for frame, (xy, up, hand_z) in enumerate(path):
            bottle = _box_points(rng, xy, 0.0, (0.06, 0.06, 0.2)) + [0.0, 0.0, up]
            other = _box_points(rng, (0.95, 0.35), 0.3, (0.08, 0.08, 0.15))
            hand = _hand_at(xy[0], xy[1], centre_z + up + max(hand_z, 0.0))
            state, _, _ = estimate_frame(state, np.vstack([_table(rng), bottle, other]), settings, 11, [hand])
            tracker = state[0]
            boxes = {box.name: box for box in tracked_boxes(tracker)}
            near = {
                name: np.linalg.norm(box.X_WB.translation()[:2] - xy)
                for name, box in boxes.items()
                if np.linalg.norm(box.X_WB.translation()[:2] - xy) < 0.06
            }
            seen.append((frame, sorted(near), sorted(boxes)))
        return seen

    seen = run(SETTINGS)
    first, last = seen[0], seen[-1]
    assert len(first[1]) == 1 and first[1] == last[1], seen  # the bottle's identity at the start and the end
    bottle = first[1][0]
    other = [name for name in first[2] if name != bottle]
    assert all(other == [name for name in names if name != bottle] for _, _, names in seen), seen
    carried = [names for frame, _, names in seen if 14 <= frame <= 24]  # lifted and carried: no bottle box
    assert carried and all(bottle not in names for names in carried), seen
    again = run(EstimatorSettings(track_max_behind=0))
    assert again[-1][1] and again[-1][1] != again[0][1], again


def test_a_jump_beyond_the_gate_is_another_object():
    """A detection farther than track_gate_m from every track starts a new identity."""
    state = update_tracks(TrackerState(), [_box_at(0.8, 0.0)], SETTINGS)
    state = update_tracks(state, [_box_at(0.8, SETTINGS.track_gate_m * 1.5)], SETTINGS)
    assert [t.identity for t in state.tracks] == [0, 1] and state.tracks[0].missed == 1


def _recorded_cloud(tmp_path):
    rng = np.random.default_rng(5)
    cloud = np.vstack([_table(rng), _box_points(rng, (0.8, 0.1), 0.4, (0.1, 0.1, 0.1))])
    cloud = np.vstack([cloud, np.full((50, 3), np.nan)])  # no-return pixels, as DepthImageToPointCloud gives
    path = tmp_path / "cloud.npy"
    np.save(path, cloud.T.astype(np.float32))  # Drake's 3 x N float32 layout
    return np.load(path)


def test_the_system_on_a_recorded_cloud_equals_itself(tmp_path):
    """The ObjectPoseEstimator run twice on one recorded cloud (fresh contexts) gives the same boxes, to the bit."""
    xyz = _recorded_cloud(tmp_path)
    cloud = PointCloud(xyz.shape[1])
    cloud.mutable_xyzs()[:] = xyz

    def run():
        estimator = ObjectPoseEstimator(rate_hz=10.0, seed=7)
        context = estimator.CreateDefaultContext()
        estimator.GetInputPort("point_cloud").FixValue(context, AbstractValue.Make(cloud))
        for side in ("right", "left"):
            estimator.GetInputPort(f"{side}.q").FixValue(context, READY_POSE[side])
        from pydrake.systems.analysis import Simulator

        Simulator(estimator, context).AdvanceTo(0.35)  # four frames
        return estimator.GetOutputPort("boxes").Eval(context)

    first, second = run(), run()
    assert [box.name for box in first] == ["kinect_plane", "kinect_0"]
    assert [b.name for b in first] == [b.name for b in second]
    for a, b in zip(first, second):
        assert np.array_equal(a.X_WB.GetAsMatrix4(), b.X_WB.GetAsMatrix4())
        assert np.array_equal(a.half_extents, b.half_extents)


def test_bad_input_is_refused_by_name():
    """A cloud of the wrong shape or too large, bad settings, an unknown primitive, a bad rate: one error each."""
    with pytest.raises(ConfigurationError, match="points must be an N x 3"):
        check_points(np.zeros((5, 4)))
    with pytest.raises(ConfigurationError, match="points must be an N x 3"):
        check_points(np.array([["a", "b", "c"]]))
    with pytest.raises(ConfigurationError, match=f"more than {MAX_POINTS}"):
        check_points(np.zeros((MAX_POINTS + 1, 3), dtype=np.float32))
    with pytest.raises(ConfigurationError, match="voxel_m"):
        EstimatorSettings(voxel_m=0.0)
    with pytest.raises(ConfigurationError, match="roi_max_W"):
        EstimatorSettings(roi_max_W=(-1.0, 0.0, 0.0))
    for bad in (
        {"max_planes": 0},
        {"max_planes": 2.5},
        {"min_plane_area_m2": -1.0},
        {"min_plane_fill": 1.5},
        {"track_max_behind": -1},
        {"track_max_behind": 10**6},
    ):
        with pytest.raises(ConfigurationError, match=next(iter(bad))):
            EstimatorSettings(**bad)
    with pytest.raises(ConfigurationError, match="Primitive.kind"):
        signed_distance(np.zeros((1, 3)), Primitive("cone", np.eye(4), (1.0,)))
    with pytest.raises(ConfigurationError, match="rate_hz"):
        ObjectPoseEstimator(rate_hz=0.0, robot=None)
    with pytest.raises(ConfigurationError, match="joint angles"):
        RobotShapes().set_arms({"right": [np.nan] * 7})


def test_an_empty_or_planeless_cloud_gives_no_box():
    """No points, only NaN, or only a wall: no plane, no box (not an error)."""
    rng = np.random.default_rng(0)
    wall = np.column_stack([np.full(500, 1.0), rng.uniform(-0.5, 0.5, 500), rng.uniform(-0.5, 0.5, 500)])
    for cloud in (np.zeros((0, 3)), np.full((10, 3), np.nan), wall):
        assert estimate_boxes(cloud, SETTINGS, rng) == (None, [])


def test_feedback_from_the_boxes_port_equals_the_fixed_list():
    """With its boxes port unconnected the estimator uses its fixed list; fed the same boxes on the port it gives
    the same outputs, and other boxes on the port give their force (feedback_force's)."""
    fixed = [OrientedBox.from_xyz_rpy("table", [0.8, 0.0, -0.3], [0, 0, 0], [0.3, 0.8, 0.2])]
    other = (OrientedBox.from_xyz_rpy("kinect_0", [0.8, 0.0, 0.1], [0, 0, 0.3], [0.05, 0.05, 0.1]),)
    system = CollisionFeedbackEstimator(fixed, 0.04, "spring", stiffness_N_per_m=100.0)
    p = np.array([0.8, 0.02, 0.225])
    context = system.CreateDefaultContext()
    system.get_position_input_port().FixValue(context, p)
    alone = system.GetOutputPort("feedback").Eval(context).copy()
    system.get_boxes_input_port().FixValue(context, AbstractValue.Make(tuple(fixed)))
    assert np.array_equal(system.GetOutputPort("feedback").Eval(context), alone)
    system.get_boxes_input_port().FixValue(context, AbstractValue.Make(other))
    expected = feedback_force(p, 0.04, other, model="spring", stiffness_N_per_m=100.0)
    assert system.get_force_output_port().Eval(context) == pytest.approx(expected.force_W)
    assert system.get_distance_output_port().Eval(context)[0] == pytest.approx(expected.min_signed_distance)
    assert np.linalg.norm(expected.force_W) > 0  # the sphere does touch the estimated box


def test_tracked_boxes_are_oriented_boxes():
    """The tracks become OrientedBoxes named kinect_<identity> at the tracked centre, yaw and extents."""
    box = EstimatedBox(
        p_WBo_W=np.array([0.8, 0.1, -0.05]),
        yaw=0.4,
        half_extents=np.array([0.05, 0.03, 0.05]),
        height=0.1,
        R_WB=RollPitchYaw(0, 0, 0.4).ToRotationMatrix().matrix(),
    )
    state = update_tracks(TrackerState(), [box], SETTINGS)
    (oriented,) = tracked_boxes(state)
    assert oriented.name == "kinect_0"
    assert oriented.X_WB.translation() == pytest.approx(box.p_WBo_W)
    assert RollPitchYaw(oriented.X_WB.rotation()).yaw_angle() == pytest.approx(0.4)


def _station_boxes(scenario, frames: int = 3):
    """The robot station's Kinect boxes after ``frames`` estimator frames with the arms held at their q0."""
    from pydrake.systems.analysis import Simulator

    from drake_baxter.stations.robot import held_robot_station

    diagram, station, context = held_robot_station(scenario)
    simulator = Simulator(diagram, context)
    simulator.AdvanceTo((frames - 0.5) / scenario.kinect.estimator_rate_hz)
    station_context = station.GetMyContextFromRoot(context)
    return station, station_context, station.GetOutputPort("kinect.boxes").Eval(station_context)


@pytest.mark.slow
def test_rendered_default_scene_gives_its_two_boxes_and_no_robot():
    """The default scene through the rendered Kinect (the robot, both hands and the torso in view): the two
    obstacle boxes on the table, each within 1.5 cm and 3 degrees, and no box for the robot or the table;
    with obstacles_from: kinect they are what each arm's collision feedback checks against."""
    from drake_baxter.scenario import load_scenario, oriented_boxes

    scenario = load_scenario(overlay="{kinect: {enabled: true}, collision: {obstacles_from: kinect}}")
    station, context, boxes = _station_boxes(scenario)
    for arm in scenario.arms:
        collision = station.GetSubsystemByName(f"{arm.side}.collision")
        fed = collision.get_boxes_input_port().Eval(station.GetSubsystemContext(collision, context))
        assert [box.name for box in fed] == [box.name for box in boxes]
    truth = [box for box in oriented_boxes(scenario) if box.name != "table"]
    (table,) = [box for box in oriented_boxes(scenario) if box.name == "table"]
    assert boxes[0].name == "kinect_plane"
    top = boxes[0].X_WB.translation()[2] + boxes[0].half_extents[2]
    assert abs(top - (table.X_WB.translation()[2] + table.half_extents[2])) < HEIGHT_M
    boxes = boxes[1:]
    assert len(boxes) == len(truth) == 2
    for true in truth:
        (estimate,) = [
            b for b in boxes if np.linalg.norm(b.X_WB.translation()[:2] - true.X_WB.translation()[:2]) < 0.05
        ]
        assert np.linalg.norm(estimate.X_WB.translation() - true.X_WB.translation()) < CENTRE_M
        turn = RollPitchYaw(estimate.X_WB.rotation().inverse() @ true.X_WB.rotation()).yaw_angle()
        assert abs((turn + math.pi / 4) % (math.pi / 2) - math.pi / 4) < YAW_RAD  # a square's sides are alike
        extents = sorted(2 * np.asarray(estimate.half_extents[:2]))
        assert np.all(np.abs(np.array(extents) - sorted(2 * np.asarray(true.half_extents[:2]))) < EXTENT_M)


def test_an_open_containers_walls_make_one_box_and_nearby_bottles_stay_apart():
    """Three walls of a 0.25 x 0.35 basket whose corners are not seen (5 cm gaps) give one box spanning
    them; two 4 cm bottles 8 cm apart (grip-a-bottle-obstacles' spacing) stay two boxes."""
    rng = np.random.default_rng(3)
    walls = [
        _box_points(rng, (0.70, 0.0), 0.0, (0.005, 0.25, 0.145)),  # front, corners cut 5 cm
        _box_points(rng, (0.80, -0.1725), 0.0, (0.14, 0.005, 0.145)),  # sides, starting 5 cm behind it
        _box_points(rng, (0.80, 0.1725), 0.0, (0.14, 0.005, 0.145)),
    ]
    plane, boxes = estimate_boxes(np.vstack([_table(rng), *walls]), SETTINGS, np.random.default_rng(0))
    assert len(boxes) == 1
    low = boxes[0].p_WBo_W[:2] - np.abs(boxes[0].R_WB[:2, :2]) @ boxes[0].half_extents[:2]
    assert np.allclose(low, [0.70, -0.175], atol=0.015)
    unmerged = EstimatorSettings(merge_gap_m=0.0)
    assert len(estimate_boxes(np.vstack([_table(rng), *walls]), unmerged, np.random.default_rng(0))[1]) == 3
    bottles = [_box_points(rng, (0.8, y), 0.0, (0.04, 0.04, 0.2)) for y in (-0.06, 0.06)]
    assert len(estimate_boxes(np.vstack([_table(rng), *bottles]), SETTINGS, np.random.default_rng(0))[1]) == 2


def test_a_box_on_a_shelf_stands_on_its_own_plane():
    """A 0.3 x 0.6 x 0.25 m shelf on the table, a box on the table and a box on the shelf's top: two planes
    (the table and the shelf's top, each within 5 mm), and three boxes within the stated errors of the known
    ones, each standing on its own plane (the shelf as tall as it is, not with the box on it). With one plane
    (the thesis's estimator) the box on the shelf is no box of its own."""
    rng = np.random.default_rng(5)
    shelf = ((0.95, 0.35), 0.0, (0.3, 0.6, 0.25))
    on_table = ((0.75, -0.45), 0.4, (0.16, 0.08, 0.12))
    on_shelf = ((0.95, 0.45), -0.2, (0.08, 0.06, 0.12))
    lifted = _box_points(rng, *on_shelf) + [0.0, 0.0, shelf[2][2]]
    cloud = np.vstack([_table(rng), _box_points(rng, *shelf), _box_points(rng, *on_table), lifted])
    planes = fit_planes(
        downsample(cloud, SETTINGS.voxel_m), SETTINGS, np.random.default_rng(0)
    )  # what estimate_boxes finds
    assert sorted(plane.offset / plane.normal[2] for plane in planes) == pytest.approx(
        [TABLE_Z, TABLE_Z + shelf[2][2]], abs=0.005
    )
    _, boxes = estimate_boxes(cloud, SETTINGS, np.random.default_rng(0))
    assert len(boxes) == 3
    for (centre, yaw, size), base in ((shelf, TABLE_Z), (on_table, TABLE_Z), (on_shelf, TABLE_Z + shelf[2][2])):
        (box,) = [b for b in boxes if np.linalg.norm(b.p_WBo_W[:2] - centre) < 0.05]
        assert np.linalg.norm(box.p_WBo_W[:2] - centre) < CENTRE_M
        assert abs(box.p_WBo_W[2] - box.height / 2 - base) < HEIGHT_M  # on its plane
        assert abs(box.height - size[2]) < HEIGHT_M
        assert np.all(np.abs(2 * box.half_extents[:2] - sorted(size[:2], reverse=True)) < EXTENT_M)
        longer_side = yaw + (math.pi / 2 if size[1] > size[0] else 0.0)
        assert abs(_wrap_half_pi(box.yaw - longer_side)) < YAW_RAD
    _, one_plane = estimate_boxes(cloud, EstimatorSettings(max_planes=1), np.random.default_rng(0))
    assert not [b for b in one_plane if np.linalg.norm(b.p_WBo_W[:2] - on_shelf[0]) < CENTRE_M]


def test_a_high_shelf_reaches_the_feedback_as_a_box_of_its_own():
    """A 0.3 x 0.6 m board 0.7 m above the table (above max_height_m: no object of the table's) with a box on
    it: the estimator's boxes port (and the ROS topic's estimator, and the Meshcat drawing) offers the
    board's plane as ``kinect_plane_0`` in every frame (its top
    within 5 mm of the board's, further_plane_box_depth_m thick, its footprint within 3 cm), and a
    sphere 3 cm above the board's middle gets its distance from that box (the true board's distance within
    5 mm); with one plane (the thesis's estimator) the feedback does not see the board."""
    from pydrake.systems.analysis import Simulator
    from pydrake.systems.framework import DiagramBuilder

    rng = np.random.default_rng(3)
    board_z = TABLE_Z + 0.7
    board = _surface_samples(rng, [0.15, 0.3, 0.01], RigidTransform([0.95, 0.3, board_z - 0.01]), 0.008)
    on_board = _box_points(rng, (0.95, 0.4), 0.3, (0.08, 0.06, 0.12)) + [0.0, 0.0, 0.7]
    cloud = np.vstack([_table(rng), board + rng.normal(0, 0.003, board.shape), on_board])
    point_cloud = PointCloud(len(cloud))
    point_cloud.mutable_xyzs()[:] = cloud.T
    p = np.array([0.95, 0.2, board_z + 0.03])
    radius = 0.01

    def run(settings):
        builder = DiagramBuilder()
        estimator = builder.AddSystem(ObjectPoseEstimator(settings, robot=None))
        feedback = builder.AddSystem(CollisionFeedbackEstimator([], radius, "spring", stiffness_N_per_m=100.0))
        builder.Connect(estimator.GetOutputPort("boxes"), feedback.get_boxes_input_port())
        diagram = builder.Build()
        context = diagram.CreateDefaultContext()
        estimator.GetInputPort("point_cloud").FixValue(estimator.GetMyContextFromRoot(context), point_cloud)
        feedback.get_position_input_port().FixValue(feedback.GetMyContextFromRoot(context), p)
        simulator, names = Simulator(diagram, context), []
        for frame in range(3):
            simulator.AdvanceTo(0.1 * frame + 0.05)
            names.append(
                sorted(b.name for b in estimator.GetOutputPort("boxes").Eval(estimator.GetMyContextFromRoot(context)))
            )
        boxes = estimator.GetOutputPort("boxes").Eval(estimator.GetMyContextFromRoot(context))
        distance = feedback.get_distance_output_port().Eval(feedback.GetMyContextFromRoot(context))[0]
        return names, {b.name: b for b in boxes}, distance

    names, boxes, distance = run(SETTINGS)
    assert all(frame == ["kinect_0", "kinect_plane", "kinect_plane_0"] for frame in names)
    shelf = boxes["kinect_plane_0"]
    top = shelf.X_WB.translation()[2] + shelf.half_extents[2]
    assert abs(top - board_z) < 0.005
    assert 2 * shelf.half_extents[2] == pytest.approx(SETTINGS.further_plane_box_depth_m)
    # The patch's rectangle holds the inliers' noise tails (3 sigma, 9 mm, either side): 3 cm.
    assert np.all(np.abs(np.sort(2 * shelf.half_extents[:2]) - [0.3, 0.6]) < 0.03)
    assert abs(distance - (p[2] - board_z - radius)) < 0.005  # the board's box is the nearest
    # The ROS topic's estimator (its step on a checked cloud; rospy stubbed: no subscription) offers the same
    # boxes, and the Meshcat overlay draws the board's.
    topic = KinectTopicEstimator(_NoRospy(), np.eye(4), {}, robot=False)
    for frame in range(3):
        topic.estimate(cloud.astype(np.float32), 0.1 * frame)  # the PointCloud's precision
    assert {b.name: (b.X_WB.GetAsMatrix4().tolist(), b.half_extents.tolist()) for b in topic.boxes()} == {
        name: (b.X_WB.GetAsMatrix4().tolist(), b.half_extents.tolist()) for name, b in boxes.items()
    }
    meshcat = Meshcat()
    overlay = KinectBoxesOverlay(meshcat)
    overlay_context = overlay.CreateDefaultContext()
    overlay.GetInputPort("boxes").FixValue(overlay_context, AbstractValue.Make(tuple(boxes.values())))
    overlay.ForcedPublish(overlay_context)
    assert meshcat.HasPath("/kinect/boxes/kinect_plane_0")
    _, one_plane, far = run(EstimatorSettings(max_planes=1))
    assert "kinect_plane_0" not in one_plane and far > 0.3


def test_an_object_inside_a_u_of_walls_is_its_own_box():
    """Three 1 cm walls standing as a U (a compartment's sides and back, joined at its corners) and a bottle
    inside it, 10 cm and more from every wall: two boxes, the bottle's within the stated errors of the known
    one. The U's convex hull holds the bottle, so merging by the footprints' hulls (before) made them one
    box; their points are farther apart than merge_gap_m."""
    rng = np.random.default_rng(2)
    walls = [((1.05, 0.0), 0.0, (0.01, 0.31, 0.25)), ((0.925, 0.15), 0.0, (0.26, 0.01, 0.25))]
    walls.append(((0.925, -0.15), 0.0, (0.26, 0.01, 0.25)))
    bottle = ((0.92, 0.0), 0.0, (0.04, 0.04, 0.2))
    cloud = np.vstack([_table(rng), *[_box_points(rng, *wall) for wall in walls], _box_points(rng, *bottle)])
    _, boxes = estimate_boxes(cloud, SETTINGS, np.random.default_rng(0))
    assert len(boxes) == 2
    found, u = sorted(boxes, key=lambda b: np.prod(b.half_extents))  # the U's box has the same centre
    assert np.all(np.abs(2 * u.half_extents[:2] - [0.31, 0.26]) < EXTENT_M)
    assert np.linalg.norm(found.p_WBo_W[:2] - bottle[0]) < CENTRE_M
    assert abs(found.height - bottle[2][2]) < HEIGHT_M
    assert np.all(np.abs(2 * found.half_extents[:2] - 0.04) < EXTENT_M)
