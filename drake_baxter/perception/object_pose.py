"""Object pose estimation from a point cloud, as the thesis's system did it (5.2.4, its [31]): objects on a
plane, each taken as an upright box.

The steps, each a plain function of arrays (world frame W, metres):

1. :func:`crop` keeps the finite points inside the workspace box, and :func:`downsample` averages them
   per voxel (as Drake's ``PointCloud.VoxelizedDownSample``, faster).
2. :func:`remove_robot` drops the points within a margin of the robot's own collision geometry at its
   measured joint angles (as Rakprayoon et al. 2011, the thesis's [12]: an arm in view is no obstacle);
   the geometry is a list of :class:`Primitive` (boxes, cylinders, spheres) posed in W.
3. :func:`fit_plane` finds the supporting plane by RANSAC (the normal within a tilt of W's +z), refined
   by least squares over its inliers; :func:`fit_planes` finds further ones (a shelf, a cabinet's floor)
   on the points off the planes found.
4. :func:`objects_on_planes` gives each plane the points above it and over it (inside the convex hull of
   the largest connected patch of its inliers) up to the next plane, :func:`cluster` groups them by Euclidean distance
   (connected components of a SciPy cKDTree radius graph), and :func:`merge_clusters` joins the clusters
   whose footprints' points nearly touch (one open container's walls).
5. :func:`box_on_plane` fits each cluster's box: the minimum-area rectangle of its projection onto the
   plane (rotating calipers over the SciPy ConvexHull), from the plane to its top: centre, yaw,
   extents, height.
6. :func:`update_tracks` keeps identities across frames: detections are matched to the tracks by the
   Hungarian assignment (``scipy.optimize.linear_sum_assignment``) on centre distance within a gate;
   an unmatched detection starts a new identity, a track unseen for ``track_max_missed`` frames ends.
   A track lost behind the robot (its box at the robot's removal zone: a hand closing on it, carrying
   it, an arm in front of it) is kept unseen for up to ``track_max_behind`` frames, with the paths its
   box would take with each robot shape near it (and with a hand that comes to take it from there), so
   that the object found again where it stood or anywhere along those paths (put down, handed over, let
   go) gets its identity back (ours: [12] and [31]
   keep none).

:func:`estimate_boxes` runs steps 1 to 5 on one frame; :func:`estimate_frame` adds the planes' boxes and step 6
(for the objects and for the further planes).
"""

from __future__ import annotations

import contextlib
import functools
import math
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.ndimage import label
from scipy.optimize import linear_sum_assignment
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import ConvexHull, QhullError, cKDTree
from threadpoolctl import ThreadpoolController

from drake_baxter.errors import ConfigurationError
from drake_baxter.validation import finite_vector, positive_finite, whole_number

__all__ = [
    "MAX_CARRIERS",
    "MAX_KEPT",
    "MAX_POINTS",
    "MIN_SEEN_TO_KEEP",
    "PRIMITIVE_KINDS",
    "EstimatedBox",
    "EstimatorSettings",
    "Plane",
    "Primitive",
    "Track",
    "TrackerState",
    "box_on_plane",
    "check_points",
    "cluster",
    "crop",
    "downsample",
    "estimate_boxes",
    "estimate_frame",
    "estimate_planes_boxes",
    "fit_plane",
    "fit_planes",
    "initial_state",
    "merge_clusters",
    "objects_on_planes",
    "one_blas_thread",
    "plane_box",
    "remove_robot",
    "signed_distance",
    "update_tracks",
]

#: A cloud larger than this is refused (a 640 x 480 frame is 307 200 points).
MAX_POINTS = 2_000_000
#: The robot geometry's shapes.
PRIMITIVE_KINDS = ("box", "cylinder", "sphere")


@dataclass(frozen=True)
class EstimatorSettings:
    """The estimator's parameters (ours; validated on construction).

    Attributes:
        roi_min_W, roi_max_W: the workspace box [m] (corners in W); points outside are ignored. The
            default is what lies in front of the robot, from 0.5 m below its base (under the tables of
            the task scenes, above their floor) to 1.2 m above it.
        voxel_m: voxel size of the downsampling [m], in (0, 0.1].
        robot_margin_m: points nearer than this to the robot's geometry are the robot's [m], in [0, 0.2]: 6 cm,
            as the visual meshes reach past the collision shapes (4 cm left a forearm sliver in view).
        plane_iterations: RANSAC hypotheses, in [1, 10000].
        plane_tolerance_m: inlier distance to the plane [m], in (0, 0.1].
        plane_max_tilt_rad: the plane's normal is within this of W's +z [rad], in (0, pi/2].
        plane_support_ratio: among the hypotheses with at least this share of the best one's inliers, the
            lowest is the supporting plane, in (0, 1] (1: the best). 0.7 (ours): the bookshelf's top shows
            about as many points as the table around it, from our mount.
        max_planes: supporting planes at most, in [1, 10] (1: the dominant plane only, the thesis's one
            plane). After the dominant one, RANSAC runs again (``max_planes`` - 1 more times) on the points
            off every plane found, with the same tilt and support ratio rules.
        min_plane_area_m2: a further plane counts when the minimum-area rectangle of its patch covers at
            least this [m^2], in (0, 10]. 0.04 (ours): the default scene's boxes' tops are 0.014 and 0.016
            m^2 (kept as objects), the bookshelf's top 0.27 and the cabinet's compartment floor 0.14.
        min_plane_fill: and when its patch's inliers cover at least this share of that rectangle (occupied
            voxel_m cells), in (0, 1]: 0.25 (ours). A tilted plane cutting a box's vertical faces along lines
            has a ring of inliers around it: 0.10 in the synthetic shelf of tests/test_object_pose.py. Seen
            through the Kinect (seeds 0 and 1 of two scenes): the bookshelf's top 0.96, the cabinet's
            compartment floor 0.90, the table around the bookshelf and the basket 0.32.
        plane_min_gap_m: a further plane is at least this [m] above or below every plane found, in (0, 1]:
            5 cm (ours), beyond the noise left about a plane outside its tolerance.
        min_height_m: object points are higher than this above the plane [m] (above its noise), in (0, 0.2].
        max_height_m: and no higher than this [m], in (min_height_m, 3].
        cluster_radius_m: points nearer than this are one object [m], in (0, 0.2].
        min_cluster_points: smaller clusters are noise, in [1, 100000].
        merge_gap_m: clusters whose footprints (their points projected onto the plane) come nearer than this
            are one object [m], in [0, 0.5] (0: no merging): an open container's walls, whose corners and
            floor the view misses. 6 cm (ours): the nearest points of the visible walls of the basket of
            place-a-basket-on-bookshelf are 5.2 to 5.8 cm apart at its hidden corners, those of the bottles of
            grip-a-bottle-obstacles 6.2 cm and more (the saved frames of tools/kinect_frames.py).
        min_half_extent_m: a box is at least this thick [m], in (0, 0.1].
        track_gate_m: a detection farther than this from a track is another object [m], in (0, 1].
        track_max_missed: a track unseen for more frames ends, in [0, 1000].
        track_max_behind: a track lost behind the robot (its box, over its centre, face centres and corners,
            within ``robot_margin_m`` plus ``cluster_radius_m`` of a robot shape: the removal may have taken
            its points) is kept, unseen and not
            offered once past ``track_max_missed``, for this many frames at most, in [0, 100000] (at least
            ``track_max_missed`` count). 600 (ours): 60 s at the estimator's default 10 Hz; the simulated
            operator carries the bottle of grip-a-bottle-obstacles for about 30 s.
        plane_box_depth_m: the supporting plane's box is this thick [m], in (0, 1].
        further_plane_box_depth_m: a further plane's box (a shelf's top, a compartment's floor) is this thick
            [m], in (0, plane_min_gap_m]: 2 cm (ours), a board's thickness (the cabinet's are 2 cm). The
            Kinect sees only a board's top; a thicker box would fill what lies unseen under it (a
            compartment, what stands on the plane below), and no thicker than the gap between planes, so it
            never reaches the plane below.
    """

    roi_min_W: tuple = (0.2, -1.2, -0.5)
    roi_max_W: tuple = (2.0, 1.2, 1.2)
    voxel_m: float = 0.01
    robot_margin_m: float = 0.06
    plane_iterations: int = 200
    plane_tolerance_m: float = 0.012
    plane_max_tilt_rad: float = 0.35
    plane_support_ratio: float = 0.7
    max_planes: int = 3
    min_plane_area_m2: float = 0.04
    min_plane_fill: float = 0.25
    plane_min_gap_m: float = 0.05
    min_height_m: float = 0.02
    max_height_m: float = 0.6
    cluster_radius_m: float = 0.025
    min_cluster_points: int = 15
    merge_gap_m: float = 0.06
    min_half_extent_m: float = 0.005
    track_gate_m: float = 0.1
    track_max_missed: int = 5
    track_max_behind: int = 600
    plane_box_depth_m: float = 0.1
    further_plane_box_depth_m: float = 0.02

    def __post_init__(self):
        low = finite_vector(self.roi_min_W, "EstimatorSettings.roi_min_W")
        high = finite_vector(self.roi_max_W, "EstimatorSettings.roi_max_W")
        if np.any(high <= low):
            raise ConfigurationError(
                f"EstimatorSettings.roi_max_W {high.tolist()} must exceed roi_min_W {low.tolist()} on every axis"
            )
        for name, maximum in (
            ("voxel_m", 0.1),
            ("plane_tolerance_m", 0.1),
            ("plane_max_tilt_rad", math.pi / 2),
            ("plane_support_ratio", 1.0),
            ("min_plane_area_m2", 10.0),
            ("min_plane_fill", 1.0),
            ("plane_min_gap_m", 1.0),
            ("min_height_m", 0.2),
            ("max_height_m", 3.0),
            ("cluster_radius_m", 0.2),
            ("min_half_extent_m", 0.1),
            ("track_gate_m", 1.0),
            ("plane_box_depth_m", 1.0),
        ):
            positive_finite(getattr(self, name), f"EstimatorSettings.{name}", maximum=maximum)
        positive_finite(
            self.further_plane_box_depth_m, "EstimatorSettings.further_plane_box_depth_m", maximum=self.plane_min_gap_m
        )
        if self.max_height_m <= self.min_height_m:
            raise ConfigurationError("EstimatorSettings.max_height_m must exceed min_height_m")
        if not (isinstance(self.merge_gap_m, (int, float)) and 0.0 <= self.merge_gap_m <= 0.5):
            raise ConfigurationError(f"EstimatorSettings.merge_gap_m must be in [0, 0.5], got {self.merge_gap_m!r}")
        if not 0.0 <= self.robot_margin_m <= 0.2:
            raise ConfigurationError(
                f"EstimatorSettings.robot_margin_m must be in [0, 0.2], got {self.robot_margin_m!r}"
            )
        whole_number(self.max_planes, "EstimatorSettings.max_planes", minimum=1, maximum=10)
        whole_number(self.plane_iterations, "EstimatorSettings.plane_iterations", minimum=1, maximum=10_000)
        whole_number(self.min_cluster_points, "EstimatorSettings.min_cluster_points", minimum=1, maximum=100_000)
        whole_number(self.track_max_missed, "EstimatorSettings.track_max_missed", minimum=0, maximum=1000)
        whole_number(self.track_max_behind, "EstimatorSettings.track_max_behind", minimum=0, maximum=100_000)


@dataclass(frozen=True)
class Primitive:
    """One collision shape of the robot posed in W: ``kind`` one of PRIMITIVE_KINDS, ``X_WG`` (4 x 4),
    ``size``: a box's half extents (3), a cylinder's (radius, half length along G's z), a sphere's (radius,)."""

    kind: str
    X_WG: np.ndarray
    size: tuple


@dataclass(frozen=True)
class Plane:
    """A plane ``normal . p = offset`` in W (``normal`` unit, upwards), with its inliers' 2-D hull."""

    normal: np.ndarray
    offset: float
    inliers: int
    #: The inliers' convex hull in the plane's frame as half-planes ``A x + b <= 0`` (k x 3: A | b) [m].
    hull_P: np.ndarray = field(repr=False)
    #: The patch's minimum-area rectangle in the plane's frame: centre (2) [m], angle of its x side [rad],
    #: half sizes (2) [m].
    footprint: tuple = field(default=(np.zeros(2), 0.0, np.zeros(2)), repr=False)
    #: The patch's area [m^2]: its occupied voxel_m x voxel_m cells in the plane's frame.
    covered_m2: float = 0.0

    def heights(self, points: np.ndarray) -> np.ndarray:
        """Signed height of each point (N x 3) above the plane [m]."""
        return points @ self.normal - self.offset

    def R_WP(self) -> np.ndarray:
        """A frame P of the plane: z along the normal, x along W's x projected onto the plane."""
        z = self.normal
        x = np.array([1.0, 0.0, 0.0]) - z[0] * z
        if np.linalg.norm(x) < 1e-6:
            x = np.array([0.0, 1.0, 0.0]) - z[1] * z
        x /= np.linalg.norm(x)
        return np.column_stack([x, np.cross(z, x), z])


@dataclass(frozen=True)
class EstimatedBox:
    """An object's upright box on the plane: centre in W [m], yaw about the plane normal [rad] in
    (-pi/2, pi/2] (of its x axis, the longer side), half extents along its x, y and z [m], its height
    above the plane [m] (= 2 half_extents[2]) and the points it came from."""

    p_WBo_W: np.ndarray
    yaw: float
    half_extents: np.ndarray
    height: float
    R_WB: np.ndarray = field(repr=False)
    points: int = 0


@dataclass(frozen=True)
class Track:
    """A tracked object: its identity, its last box, the frames since it was last seen; lost behind the
    robot, ``behind`` = (its carriers: (a robot shape's index, its box in that shape's frame G: X_GB, 4 x 4)
    for each shape it was within reach of, or that came within reach of where a carrier took it; the path
    of its centre had they carried it: k x 3 [m], from its last box's centre, a point each 1 cm), and
    ``hidden`` once it is kept past ``track_max_missed`` (not offered); ``seen``: the frames it was found in."""

    identity: int
    box: EstimatedBox
    missed: int = 0
    behind: tuple | None = field(default=None, repr=False)
    hidden: bool = False
    seen: int = 1


@dataclass(frozen=True)
class TrackerState:
    """The tracks and the next identity to give."""

    tracks: tuple = ()
    next_identity: int = 0


def check_points(points, what: str = "points") -> np.ndarray:
    """``points`` as an N x 3 float array (a 3 x N array, Drake's layout, is transposed); NaN and inf rows
    are allowed (no return) and dropped later. ConfigurationError naming ``what`` for another shape or
    more than MAX_POINTS points."""
    array = np.asarray(points)
    if array.dtype.kind not in "fiu" or array.ndim != 2 or 3 not in array.shape:
        raise ConfigurationError(
            f"{what} must be an N x 3 (or 3 x N) array of numbers, got shape "
            f"{getattr(array, 'shape', None)} of {array.dtype}"
        )
    if array.shape[1] != 3:
        array = array.T
    if array.shape[0] > MAX_POINTS:
        raise ConfigurationError(f"{what}: {array.shape[0]} points is more than {MAX_POINTS}")
    return array


def crop(points: np.ndarray, settings: EstimatorSettings) -> np.ndarray:
    """The finite points inside the workspace box (a NaN coordinate compares false: dropped), as float64.

    Compared in the given layout and precision (a 3 x N float32 cloud, Drake's, is read column by column
    without a copy; float32 against float64 bounds compares exactly as the float64 value would), and only
    the kept points converted: a third of the time of converting the frame first."""
    keep = None
    with np.errstate(invalid="ignore"):
        for axis in range(3):
            column = points[:, axis]
            inside = (column >= np.float64(settings.roi_min_W[axis])) & (column <= np.float64(settings.roi_max_W[axis]))
            keep = inside if keep is None else keep & inside
    return np.asarray(points[keep], dtype=float)


def downsample(points: np.ndarray, voxel_m: float) -> np.ndarray:
    """One point per occupied voxel of side ``voxel_m`` (their mean), voxels in ascending key order.

    What Drake's ``PointCloud.VoxelizedDownSample`` does, with one sort of 64-bit voxel keys: 4 to 5
    times faster here on a Kinect frame (measured: 105 ms for Drake's on 200 000 points)."""
    if len(points) == 0:
        return points
    cells = np.floor((points - points.min(axis=0)) / voxel_m).astype(np.int64)
    span = cells.max(axis=0) + 1
    keys = (cells[:, 0] * span[1] + cells[:, 1]) * span[2] + cells[:, 2]
    _, inverse, counts = np.unique(keys, return_inverse=True, return_counts=True)
    return np.column_stack([np.bincount(inverse, weights=points[:, axis]) / counts for axis in range(3)])


def signed_distance(points: np.ndarray, primitive: Primitive) -> np.ndarray:
    """Signed distance [m] from each point (N x 3, W) to ``primitive``'s surface (negative inside)."""
    X = np.asarray(primitive.X_WG, dtype=float)
    p = (points - X[:3, 3]) @ X[:3, :3]  # in G
    if primitive.kind == "box":
        q = np.abs(p) - np.asarray(primitive.size)
    elif primitive.kind == "cylinder":
        radius, half_length = primitive.size
        q = np.column_stack([np.hypot(p[:, 0], p[:, 1]) - radius, np.abs(p[:, 2]) - half_length])
    elif primitive.kind == "sphere":
        return np.linalg.norm(p, axis=1) - primitive.size[0]
    else:
        raise ConfigurationError(f"Primitive.kind must be one of {list(PRIMITIVE_KINDS)}, got {primitive.kind!r}")
    return np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0)


def _half_span_W(primitive: Primitive) -> np.ndarray:
    """Half the sides of the primitive's axis-aligned bounding box in W [m] (3)."""
    R = np.abs(np.asarray(primitive.X_WG, dtype=float)[:3, :3])
    size = np.asarray(primitive.size, dtype=float)
    if primitive.kind == "box":
        return R @ size
    if primitive.kind == "cylinder":  # the disc's extent across the axis, plus the axis's half length
        radius, half_length = size
        return radius * np.sqrt(np.maximum(1.0 - R[:, 2] ** 2, 0.0)) + half_length * R[:, 2]
    return np.full(3, size[0])


def remove_robot(points: np.ndarray, robot: list[Primitive], margin_m: float) -> np.ndarray:
    """The points farther than ``margin_m`` from every robot primitive.

    Each primitive's signed distance is computed only for the points inside its bounding box in W grown by
    the margin (which holds every point nearer than the margin: the result is that of checking all): the
    points sorted once along x, each box's x slab found by binary search, then y and z tested there."""
    if len(points) == 0 or not robot:
        return points
    order = np.argsort(points[:, 0], kind="stable")
    x_sorted = points[order, 0]
    keep = np.ones(len(points), dtype=bool)
    for primitive in robot:
        centre = np.asarray(primitive.X_WG, dtype=float)[:3, 3]
        half = _half_span_W(primitive) + margin_m
        first = np.searchsorted(x_sorted, centre[0] - half[0], side="left")
        last = np.searchsorted(x_sorted, centre[0] + half[0], side="right")
        slab = order[first:last]
        near = slab[(np.abs(points[slab, 1] - centre[1]) <= half[1]) & (np.abs(points[slab, 2] - centre[2]) <= half[2])]
        near = near[keep[near]]
        if len(near):
            keep[near[signed_distance(points[near], primitive) < margin_m]] = False
    return points[keep]


def fit_plane(points: np.ndarray, settings: EstimatorSettings, rng: np.random.Generator) -> Plane | None:
    """The plane with most inliers among ``plane_iterations`` random local three-point hypotheses whose normal is
    within ``plane_max_tilt_rad`` of +z, refined by a least-squares fit (SVD) of its inliers; its hull is
    that of the largest connected patch of inliers. None when no hypothesis qualifies or fewer than 3
    points are given."""
    n = len(points)
    if n < 3:
        return None
    # Each hypothesis: a random point and two random ones among its nearest 30 (local triples lie on one
    # surface far more often than three drawn from the whole cloud, where a table may be a fifth of it).
    # Hypotheses and their scores from one subsample of at most 4000 points.
    scored = points if n <= 4000 else points[rng.choice(n, 4000, replace=False)]
    seeds = rng.integers(0, len(scored), size=settings.plane_iterations)
    k = min(30, len(scored))
    _, neighbours = cKDTree(scored).query(scored[seeds], k=k)
    neighbours = neighbours.reshape(len(seeds), k)
    picks = (
        neighbours[np.arange(len(seeds))[:, None], rng.integers(1, k, size=(len(seeds), 2))]
        if k > 1
        else np.zeros((len(seeds), 2), dtype=int)
    )
    samples = scored[np.column_stack([seeds, picks])]
    normals = np.cross(samples[:, 1] - samples[:, 0], samples[:, 2] - samples[:, 0])
    norms = np.linalg.norm(normals, axis=1)
    ok = norms > 1e-9
    normals[ok] /= norms[ok, None]
    normals *= np.where(normals[:, 2:3] < 0, -1.0, 1.0)
    ok &= normals[:, 2] >= math.cos(settings.plane_max_tilt_rad)
    if not np.any(ok):
        return None
    normals, anchors = normals[ok], samples[ok, 0]
    offsets = np.einsum("ij,ij->i", normals, anchors)
    distances = scored @ normals.T  # in place from here: the 4000 x 200 temporaries cost as much as the product
    distances -= offsets
    np.abs(distances, out=distances)
    counts = np.count_nonzero(distances < settings.plane_tolerance_m, axis=0)
    # The supporting plane is the lowest of the nearly best supported ones: a table holds a shelf whose top
    # may show as many points (place-a-basket-on-bookshelf), and the objects stand on the table.
    near_best = np.flatnonzero(counts >= settings.plane_support_ratio * counts.max())
    best = int(near_best[np.argmin(offsets[near_best] / normals[near_best, 2])])
    normal, offset = normals[best], offsets[best]
    for _ in range(3):  # least squares over the inliers, and again over the new inliers
        inliers = points[np.abs(points @ normal - offset) < settings.plane_tolerance_m]
        centroid = inliers.mean(axis=0)
        centred = inliers - centroid
        # The scatter matrix's eigenvector of the smallest eigenvalue: the SVD's last right singular
        # vector, without the SVD's N x 3 left factor (to 1e-12 of it; a fifth of the time).
        normal = np.linalg.eigh(centred.T @ centred)[1][:, 0]
        normal = normal if normal[2] >= 0 else -normal
        offset = float(normal @ centroid)
    inliers = points[np.abs(points @ normal - offset) < settings.plane_tolerance_m]
    plane = Plane(normal=normal, offset=offset, inliers=len(inliers), hull_P=np.zeros((0, 3)))
    in_plane = inliers @ plane.R_WP()[:, :2]
    in_plane = in_plane[_largest_patch(in_plane, 2.0 * settings.voxel_m)]
    if len(in_plane):  # the occupied cells counted by one 64-bit key each (np.unique by rows is 50 times slower)
        cells = np.floor(in_plane / settings.voxel_m).astype(np.int64)
        cells -= cells.min(axis=0)
        keys = cells[:, 0] * (cells[:, 1].max() + 1) + cells[:, 1]
        plane = replace(plane, covered_m2=len(np.unique(keys)) * settings.voxel_m**2)
    try:
        hull = ConvexHull(in_plane)
    except (QhullError, ValueError):  # collinear or too few inliers: no area to stand on
        return plane
    return replace(plane, hull_P=hull.equations, footprint=_min_area_rectangle(in_plane, hull.vertices))


def _largest_patch(xy: np.ndarray, cell_m: float) -> np.ndarray:
    """Indices of the points (k x 2) in the largest 8-connected patch of occupied ``cell_m`` grid cells: the
    supporting surface, not a shelf or the floor beside it that happens to lie in the same plane."""
    if len(xy) == 0:
        return np.arange(0)
    cells = np.floor((xy - xy.min(axis=0)) / cell_m).astype(np.intp)
    grid = np.zeros(cells.max(axis=0) + 1, dtype=bool)
    grid[cells[:, 0], cells[:, 1]] = True
    labels, count = label(grid, structure=np.ones((3, 3), dtype=bool))
    if count <= 1:
        return np.arange(len(xy))
    of_point = labels[cells[:, 0], cells[:, 1]]
    return np.flatnonzero(of_point == np.argmax(np.bincount(of_point)[1:]) + 1)


def _area_m2(plane: Plane) -> float:
    """The area of the plane patch's minimum-area rectangle [m^2] (0 for a patch without a hull)."""
    return 0.0 if len(plane.hull_P) < 3 else 4.0 * float(np.prod(plane.footprint[2]))


def _patch_centre_W(plane: Plane) -> np.ndarray:
    """The centre of the plane patch's rectangle, on the plane, in W [m]."""
    centre = plane.footprint[0]
    return plane.R_WP() @ np.array([centre[0], centre[1], 0.0]) + plane.normal * plane.offset


def fit_planes(points: np.ndarray, settings: EstimatorSettings, rng: np.random.Generator) -> list[Plane]:
    """The supporting planes, the dominant one first: :func:`fit_plane` on all the points, then up to
    ``max_planes`` - 1 more, each :func:`fit_plane` on the points off every plane tried so far (farther than
    ``plane_tolerance_m``), kept when its refined normal is still within ``plane_max_tilt_rad`` of +z, its
    patch's rectangle covers ``min_plane_area_m2``, its inliers fill ``min_plane_fill`` of that rectangle,
    and it lies at least ``plane_min_gap_m`` from every kept plane at its patch's centre. Of these, the
    lowest with at least ``plane_support_ratio`` of the most inliers is the dominant one. Empty when the
    first :func:`fit_plane` finds none."""
    plane = fit_plane(points, settings, rng)
    if plane is None:
        return []
    planes = [plane]
    rest = points[np.abs(plane.heights(points)) >= settings.plane_tolerance_m]
    for _ in range(settings.max_planes - 1):
        candidate = fit_plane(rest, settings, rng)
        if candidate is None:
            break
        rest = rest[np.abs(candidate.heights(rest)) >= settings.plane_tolerance_m]
        centre = _patch_centre_W(candidate)
        area = _area_m2(candidate)
        if (
            candidate.normal[2] >= math.cos(settings.plane_max_tilt_rad)  # the refined normal too
            and area >= settings.min_plane_area_m2
            and candidate.covered_m2 >= settings.min_plane_fill * area
            and all(abs(float(other.heights(centre[None])[0])) >= settings.plane_min_gap_m for other in planes)
        ):
            planes.append(candidate)
    # The dominant plane is the lowest of those with nearly the most inliers after the refinement (the
    # rule of fit_plane's hypotheses, which are scored on a subsample before it).
    support = np.array([p.inliers for p in planes])
    near_best = np.flatnonzero(support >= settings.plane_support_ratio * support.max())
    dominant = int(near_best[np.argmin([planes[i].offset / planes[i].normal[2] for i in near_best])])
    return [planes[dominant]] + planes[:dominant] + planes[dominant + 1 :]


def objects_on_planes(points: np.ndarray, planes: list[Plane], settings: EstimatorSettings) -> list[np.ndarray]:
    """Per plane, the points standing on it: each point goes to the nearest plane beneath it over whose
    inliers' hull it lies, and stands on it when its height above it is between min_height_m and
    max_height_m. Beneath: for the dominant plane (``planes[0]``), a height above it of more than
    -``plane_tolerance_m`` (its surface is no object, as in the one-plane estimator); for a further plane,
    more than min_height_m, so that its surface is the top of what stands below it (a shelf's top is the
    shelf's) and what stands on it is its own."""
    if not planes:
        return []
    # Only a point some plane has it in (min_height_m, max_height_m) above can stand on its nearest one: the
    # rest (most of them: the planes' own surfaces) are dropped before the hull tests.
    heights = np.column_stack([plane.heights(points) for plane in planes])
    candidates = np.flatnonzero(np.any((heights > settings.min_height_m) & (heights < settings.max_height_m), axis=1))
    points, heights = points[candidates], heights[candidates]
    floors = np.full(len(planes), settings.min_height_m)
    floors[0] = -settings.plane_tolerance_m
    eligible = heights > floors
    for j, plane in enumerate(planes):
        if len(plane.hull_P) < 3:
            eligible[:, j] = False
            continue
        xy = points @ plane.R_WP()[:, :2]
        eligible[:, j] &= np.all(xy @ plane.hull_P[:, :2].T + plane.hull_P[:, 2] <= 1e-9, axis=1)
    nearest = np.argmin(np.where(eligible, heights, np.inf), axis=1)
    height = heights[np.arange(len(points)), nearest]
    stands = eligible.any(axis=1) & (height > settings.min_height_m) & (height < settings.max_height_m)
    return [points[stands & (nearest == j)] for j in range(len(planes))]


def cluster(points: np.ndarray, radius_m: float, min_points: int) -> list[np.ndarray]:
    """Index arrays of the connected components of the graph joining points nearer than ``radius_m``,
    those of at least ``min_points``, largest first (ties by lowest index: deterministic)."""
    n = len(points)
    if n == 0:
        return []
    pairs = cKDTree(points).query_pairs(radius_m, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, labels = connected_components(graph, directed=False)
    groups = [np.flatnonzero(labels == label) for label in np.unique(labels)]
    groups = [group for group in groups if len(group) >= min_points]
    return sorted(groups, key=lambda group: (-len(group), group[0]))


def merge_clusters(points: np.ndarray, groups: list[np.ndarray], plane: Plane, gap_m: float) -> list[np.ndarray]:
    """The clusters ``groups`` (index arrays into ``points``) with those whose footprints (their points
    projected onto the plane) come nearer than ``gap_m`` joined (transitively), largest first (ties by
    lowest index). The footprints' points, not their convex hulls: the hull of a concave cluster spans
    empty space (the compartment's walls around the cabinet's bottle: their hull 2 mm from the bottle's,
    their points 9.6 cm from its points)."""
    if gap_m <= 0 or len(groups) < 2:
        return groups
    R_WP = plane.R_WP()
    footprints = [points[group] @ R_WP[:, :2] for group in groups]
    low = [xy.min(axis=0) for xy in footprints]
    high = [xy.max(axis=0) for xy in footprints]
    trees = [cKDTree(xy) for xy in footprints]
    parent = list(range(len(groups)))

    def root(i):
        while parent[i] != i:
            i = parent[i]
        return i

    for i in range(len(groups)):
        for j in range(i + 1, len(groups)):
            if np.any(low[i] - high[j] >= gap_m) or np.any(low[j] - high[i] >= gap_m):
                continue  # their bounding rectangles are too far apart: skip the exact test
            nearest, _ = trees[j].query(footprints[i], distance_upper_bound=gap_m)
            if nearest.min() < gap_m:
                parent[root(j)] = root(i)
    merged: dict[int, list[np.ndarray]] = {}
    for i, group in enumerate(groups):
        merged.setdefault(root(i), []).append(group)
    joined = [np.sort(np.concatenate(parts)) for parts in merged.values()]
    return sorted(joined, key=lambda group: (-len(group), group[0]))


def _min_area_rectangle(xy: np.ndarray, vertices: np.ndarray | None = None) -> tuple[np.ndarray, float, np.ndarray]:
    """(centre (2), angle of its x side [rad], half sizes (2)) of the smallest rectangle around ``xy``
    (k x 2): one of its sides lies on an edge of the convex hull (Freeman and Shapira 1975), whose
    ``vertices`` (indices into xy) may be given. All the edges' rectangles at once; the first in
    ascending angle that no later one beats by 1e-12 m^2."""
    try:
        hull = xy[ConvexHull(xy).vertices if vertices is None else vertices]
    except (QhullError, ValueError):  # collinear points: any hull edge is the line itself
        hull = xy
    edges = np.roll(hull, -1, axis=0) - hull
    angles = np.unique(np.mod(np.arctan2(edges[:, 1], edges[:, 0]), math.pi / 2)) if len(hull) > 1 else np.zeros(1)
    c, s = np.cos(angles), np.sin(angles)
    along = hull[:, :1] * c + hull[:, 1:] * s  # coordinates along (c, s) and (-s, c): hull points x angles
    across = hull[:, 1:] * c - hull[:, :1] * s
    low = np.stack([along.min(axis=0), across.min(axis=0)], axis=1)
    high = np.stack([along.max(axis=0), across.max(axis=0)], axis=1)
    areas = np.prod(high - low, axis=1)
    best = 0
    for index in range(1, len(angles)):
        if areas[index] < areas[best] - 1e-12:
            best = index
    angle, low, high = float(angles[best]), low[best], high[best]
    c, s = math.cos(angle), math.sin(angle)
    centre_local = (low + high) / 2.0
    centre = np.array([c * centre_local[0] - s * centre_local[1], s * centre_local[0] + c * centre_local[1]])
    return centre, angle, (high - low) / 2.0


def box_on_plane(points: np.ndarray, plane: Plane, settings: EstimatorSettings) -> EstimatedBox:
    """The upright box of one cluster (N x 3): its footprint turned as the minimum-area rectangle of the
    points projected onto the plane and as wide as their 1st to 99th percentiles along its sides, from the
    plane up to the 98th percentile of their heights (a robust top)."""
    R_WP = plane.R_WP()
    xy = points @ R_WP[:, :2]
    _, angle, _ = _min_area_rectangle(xy)
    # The hull sets the orientation; the extents are the 1st to 99th percentiles along its sides, so that
    # the noise's tails (3 sigma either side) do not widen the box.
    c, s = math.cos(angle), math.sin(angle)
    local = xy @ np.array([[c, -s], [s, c]])
    low, high = np.percentile(local, 1, axis=0), np.percentile(local, 99, axis=0)
    centre_local, half = (low + high) / 2.0, (high - low) / 2.0
    centre = np.array([c * centre_local[0] - s * centre_local[1], s * centre_local[0] + c * centre_local[1]])
    if half[1] > half[0]:  # x along the longer side
        angle, half = angle + math.pi / 2, half[::-1]
    yaw = math.atan2(math.sin(angle), math.cos(angle))
    if yaw <= -math.pi / 2:
        yaw += math.pi
    elif yaw > math.pi / 2:
        yaw -= math.pi
    height = max(float(np.percentile(plane.heights(points), 98)), 2 * settings.min_half_extent_m)
    half_extents = np.array(
        [max(half[0], settings.min_half_extent_m), max(half[1], settings.min_half_extent_m), height / 2.0]
    )
    c, s = math.cos(yaw), math.sin(yaw)
    R_PB = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    p_W = R_WP @ np.array([centre[0], centre[1], 0.0]) + plane.normal * (plane.offset + height / 2.0)
    return EstimatedBox(
        p_WBo_W=p_W, yaw=yaw, half_extents=half_extents, height=height, R_WB=R_WP @ R_PB, points=len(points)
    )


def plane_box(plane: Plane, depth_m: float) -> EstimatedBox:
    """The supporting surface as a box (the thesis's force feedback is against "the plane, or obstacles on
    the plane"): its footprint the plane patch's rectangle, its top on the plane, ``depth_m`` [m] thick."""
    centre, angle, half = plane.footprint
    half = np.maximum(half, 1e-3)  # a patch without area (no hull) is still a valid, if tiny, box
    R_WP = plane.R_WP()
    c, s = math.cos(angle), math.sin(angle)
    R_PB = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    p_W = R_WP @ np.array([centre[0], centre[1], 0.0]) + plane.normal * (plane.offset - depth_m / 2.0)
    return EstimatedBox(
        p_WBo_W=p_W,
        yaw=angle,
        half_extents=np.array([half[0], half[1], depth_m / 2.0]),
        height=depth_m,
        R_WB=R_WP @ R_PB,
        points=plane.inliers,
    )


def estimate_boxes(
    points, settings: EstimatorSettings, rng: np.random.Generator, robot: list[Primitive] = ()
) -> tuple[Plane | None, list[EstimatedBox]]:
    """One frame: (the dominant supporting plane or None, the boxes on every plane found) as
    :func:`estimate_planes_boxes` gives them."""
    planes, boxes = estimate_planes_boxes(points, settings, rng, robot)
    return (planes[0] if planes else None), boxes


def estimate_planes_boxes(
    points, settings: EstimatorSettings, rng: np.random.Generator, robot: list[Primitive] = ()
) -> tuple[list[Plane], list[EstimatedBox]]:
    """One frame: (the supporting planes, the dominant one first (:func:`fit_planes`; empty when none), the
    boxes on every plane found, each standing on its own; the dominant plane's first, then the further
    planes' in the order found, each plane's largest cluster first) of ``points`` (N x 3 or 3 x N in W [m];
    NaN rows are no return), the robot's ``robot`` primitives removed."""
    cloud = crop(check_points(points), settings)  # float64 from here
    cloud = downsample(cloud, settings.voxel_m)
    if robot:  # before the plane: a torso or an arm's flat side is no table
        cloud = remove_robot(cloud, list(robot), settings.robot_margin_m)
    planes = fit_planes(cloud, settings, rng)
    boxes = []
    for plane, objects in zip(planes, objects_on_planes(cloud, planes, settings)):
        groups = cluster(objects, settings.cluster_radius_m, settings.min_cluster_points)
        groups = merge_clusters(objects, groups, plane, settings.merge_gap_m)
        boxes += [box_on_plane(objects[group], plane, settings) for group in groups]
    return planes, boxes


@functools.cache
def _blas() -> ThreadpoolController:
    return ThreadpoolController()


def one_blas_thread() -> contextlib.AbstractContextManager:
    """A context in which numpy's BLAS (OpenBLAS) uses one thread. Its threads spin while they wait: on the
    2-core machine they doubled the estimator's CPU time (80.9 against 41.1 ms a frame on the saved frames,
    docs/kinect.md, Speed) and took the core the rest of the session needs; the estimator's products are
    too small to gain from a second thread."""
    return _blas().limit(limits=1, user_api="blas")


def initial_state() -> tuple:
    """The state of :func:`estimate_frame` before its first frame."""
    return (TrackerState(), 0, None, TrackerState())


def estimate_frame(
    state: tuple, points, settings: EstimatorSettings, seed: int, robot: list[Primitive] = ()
) -> tuple[tuple, Plane | None, list[EstimatedBox]]:
    """One estimator frame: (the new state, this frame's dominant plane, this frame's boxes) after the cloud
    ``points`` (W [m]), with ``state`` = (the objects' TrackerState, frames taken, the last dominant plane's
    EstimatedBox or None, the further planes' TrackerState; initially :func:`initial_state`) and RANSAC's
    draws seeded by (``seed``, frames taken). The further planes' boxes (:func:`plane_box`,
    ``further_plane_box_depth_m`` thick) are tracked as the objects are (:func:`update_tracks`), so that
    each keeps its identity. The one step of both execution paths: the ObjectPoseEstimator system and the
    ROS topic's estimator."""
    tracker, count, last_plane, further = state
    with one_blas_thread():
        planes, boxes = estimate_planes_boxes(points, settings, np.random.default_rng([seed, count]), robot)
    plane = planes[0] if planes else None
    seen = plane is not None and len(plane.hull_P) >= 3  # a plane with an area to stand on
    plane_estimate = plane_box(plane, settings.plane_box_depth_m) if seen else last_plane
    shelves = [plane_box(other, settings.further_plane_box_depth_m) for other in planes[1:] if len(other.hull_P) >= 3]
    further = update_tracks(further, shelves, settings)
    return (update_tracks(tracker, boxes, settings, robot), count + 1, plane_estimate, further), plane, boxes


def _assign(cost: np.ndarray, gate_m: float) -> list[tuple[int, int]]:
    """The Hungarian assignment's (row, column) pairs of ``cost`` (tracks x detections) within ``gate_m``."""
    if cost.size == 0:
        return []
    return [(row, col) for row, col in zip(*linear_sum_assignment(cost)) if cost[row, col] <= gate_m]


def _distances(centres: list, boxes: list[EstimatedBox]) -> np.ndarray:
    return np.linalg.norm(np.array(centres)[:, None, :] - np.array([b.p_WBo_W for b in boxes])[None, :, :], axis=2)


#: A carried box's path gets a point where it is this far from every point it has [m] (ours: a tenth of
#: the 10 cm gate).
_PATH_STEP_M = 0.01
#: A kept track follows at most this many robot shapes (ours: both grippers' and wrists' in a hand-over).
MAX_CARRIERS = 24
#: Only a track found in this many frames is kept behind the robot (ours: a cluster of a frame or two, an
#: arm's edge the removal left, is no object to keep)...
MIN_SEEN_TO_KEEP = 3
#: ... and at most this many are kept hidden at once, the most recently lost (ours: each costs about a
#: millisecond a frame; the tasks hold one object at a time in each hand).
MAX_KEPT = 8


def _box_samples_B(half: np.ndarray) -> np.ndarray:
    """A box's centre, face centres and corners in its frame B (15 x 3) [m]."""
    signs = np.array([[x, y, z] for x in (-1, 0, 1) for y in (-1, 0, 1) for z in (-1, 0, 1)], dtype=float)
    keep = np.count_nonzero(signs, axis=1) != 2  # no edge midpoints
    return signs[keep] * half


def _box_distances(X_WBs: list[np.ndarray], half: np.ndarray, robot: list[Primitive]) -> np.ndarray:
    """boxes x shapes: the smallest signed distance from a box (posed at each X_WB, half extents ``half``) to
    each robot shape, over its centre, face centres and corners [m]."""
    samples = _box_samples_B(half)
    points = np.vstack([samples @ X[:3, :3].T + X[:3, 3] for X in X_WBs])
    distances = np.column_stack([signed_distance(points, primitive) for primitive in robot])
    return distances.reshape(len(X_WBs), len(samples), len(robot)).min(axis=1)


def _pose(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    X = np.eye(4)
    X[:3, :3], X[:3, 3] = R, p
    return X


def _reach_m(settings: EstimatorSettings) -> float:
    """A box this near a robot shape may have lost points to the robot's removal: its margin and one
    cluster radius (a gap the clustering would have bridged)."""
    return settings.robot_margin_m + settings.cluster_radius_m


def _behind_robot(box: EstimatedBox, robot: list[Primitive], settings: EstimatorSettings) -> tuple | None:
    """When the box comes within reach of a robot shape (:func:`_reach_m`, over its centre, face centres and
    corners): (its carriers: (shape index, the box in that shape's frame X_GB) for each such shape, its
    path: the box's centre, 1 x 3); else None."""
    if not robot:
        return None
    X_WB = _pose(box.R_WB, box.p_WBo_W)
    near = np.flatnonzero(_box_distances([X_WB], box.half_extents, robot)[0] < _reach_m(settings))
    if len(near) == 0:
        return None
    carriers = tuple((int(i), np.linalg.solve(np.asarray(robot[i].X_WG, dtype=float), X_WB)) for i in near)
    return carriers[:MAX_CARRIERS], box.p_WBo_W[None, :]


def _carried(behind: tuple, box: EstimatedBox, robot: list[Primitive], settings: EstimatorSettings) -> tuple:
    """``behind`` after a frame: each carrier's box where its shape, as posed in ``robot``, took it added to
    the path (a carrier whose shape ``robot`` lacks is dropped). A shape within reach of a carried box is
    anchored anew to the carried box nearest it, unless its own is as near: a hand that comes to take the
    object (a hand-over) is anchored to it while it comes nearer, and keeps that anchor from where the
    hands part (its own box is then the nearer); the carriers of one hand move together and keep theirs."""
    carriers, path = behind
    carriers = [(i, X_GB) for i, X_GB in carriers if i < len(robot)]
    if not carriers:
        return behind
    X_WBs = [np.asarray(robot[i].X_WG, dtype=float) @ X_GB for i, X_GB in carriers]
    anchors = dict(carriers)  # shape index -> X_GB, oldest first
    own = {i: k for k, (i, _) in enumerate(carriers)}
    distances = _box_distances(X_WBs, box.half_extents, robot)  # carriers x shapes
    for j in np.flatnonzero(distances.min(axis=0) < _reach_m(settings)):
        j, nearest = int(j), int(np.argmin(distances[:, j]))
        if j in own and distances[own[j], j] <= distances[nearest, j]:
            continue  # its own box is as near: it carries it (or leaves with it)
        if j in anchors or len(anchors) < MAX_CARRIERS:
            anchors[j] = np.linalg.solve(np.asarray(robot[j].X_WG, dtype=float), X_WBs[nearest])
    for X_WB in X_WBs:
        if np.min(np.linalg.norm(path - X_WB[:3, 3], axis=1)) >= _PATH_STEP_M:
            path = np.vstack([path, X_WB[:3, 3]])
    return tuple(anchors.items()), path


def update_tracks(
    state: TrackerState, boxes: list[EstimatedBox], settings: EstimatorSettings, robot: list[Primitive] = ()
) -> TrackerState:
    """The tracks after one frame's ``boxes``: each matched (Hungarian assignment on centre distance, at most
    ``track_gate_m``) to at most one offered track, whose box it replaces; then the boxes left are matched
    the same way to the tracks lost behind the ``robot`` (its shapes now, in the order of every frame), on
    the nearest point of their path (from their last box, along where the shape they were lost behind took
    it); the boxes still left start new tracks (in the order given). A track unmatched for more than
    ``track_max_missed`` frames ends, unless it was lost behind the robot: then it is kept, hidden past
    ``track_max_missed``, for up to ``track_max_behind`` frames. Tracks stay ordered by identity."""
    tracks, robot = list(state.tracks), list(robot)
    offered = [row for row, track in enumerate(tracks) if not track.hidden]
    matched: dict[int, int] = {}  # row -> col
    if offered and boxes:
        cost = _distances([tracks[row].box.p_WBo_W for row in offered], boxes)
        matched = {offered[i]: col for i, col in _assign(cost, settings.track_gate_m)}
    left = [col for col in range(len(boxes)) if col not in matched.values()]
    behind = {
        row: _carried(track.behind, track.box, robot, settings)
        if track.behind is not None
        else _behind_robot(track.box, robot, settings)
        if track.seen >= MIN_SEEN_TO_KEEP
        else None
        for row, track in enumerate(tracks)
        if row not in matched
    }
    lost = [row for row, kept in behind.items() if kept is not None]
    if lost and left:
        centres = np.array([boxes[col].p_WBo_W for col in left])
        paths = [behind[row][1] for row in lost]
        cost = np.array([np.linalg.norm(path[:, None, :] - centres[None], axis=2).min(axis=0) for path in paths])
        matched |= {lost[i]: left[j] for i, j in _assign(cost, settings.track_gate_m)}
    updated = []
    for row, track in enumerate(tracks):
        if row in matched:
            updated.append(Track(track.identity, boxes[matched[row]], seen=track.seen + 1))
            continue
        behind_robot = behind[row]
        missed = track.missed + 1
        if behind_robot is not None and missed <= max(settings.track_max_behind, settings.track_max_missed):
            hidden = missed > settings.track_max_missed
            updated.append(Track(track.identity, track.box, missed, behind_robot, hidden, track.seen))
        elif missed <= settings.track_max_missed:
            updated.append(Track(track.identity, track.box, missed, seen=track.seen))
    hidden = sorted((track for track in updated if track.hidden), key=lambda track: track.missed)
    kept = {track.identity for track in hidden[:MAX_KEPT]}
    updated = [track for track in updated if not track.hidden or track.identity in kept]
    next_identity = state.next_identity
    for col, box in enumerate(boxes):
        if col not in matched.values():
            updated.append(Track(next_identity, box, 0))
            next_identity += 1
    return TrackerState(tuple(sorted(updated, key=lambda t: t.identity)), next_identity)
