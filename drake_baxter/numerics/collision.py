"""Sphere-against-box collision force feedback (thesis section 5.2.4, eqs. 5.1 to 5.7).

The end effector is a sphere of radius ``r`` centred at ``p_WEo_W``; every obstacle is an oriented box
(the thesis's "rectangle" from the Object Pose Estimation system). Contact is recognised when the
shortest distance ``D`` from the sphere centre to the box surface is at most ``r`` (``D <= r``).

The thesis treats an axis-aligned box and splits the space around it by which coordinates of the
sphere centre lie beyond the box's extents: over a face (eq. 5.4) the force is perpendicular to that
face; beside an edge ("y-corner", eq. 5.6) or a corner it points along the vector from the closest
point of the edge or corner to the centre, i.e. its components are ``F |d_i| / D`` (eq. 5.7). Here the
same split is done in the box frame B of an oriented box, with the centre ``p_BE = X_WB^-1 p_WE``:

- no coordinate beyond its half extent: ``"inside"``;
- one coordinate beyond: a face, ``"face+x"`` ... ``"face-z"``;
- two coordinates beyond: one of the 12 edges, ``"edge+x+y"`` (the edge parallel to z at
  ``x = +h_x, y = +h_y``), ``"edge-y+z"``, ...;
- three coordinates beyond: one of the 8 corners, ``"corner+x+y-z"``, ...

A coordinate on its bound (``|p_i| = h_i``) counts as within it, as the ``<=`` of eq. 5.4.

Signed distance: outside, ``signed_distance = D - r`` with ``D = |p_BE - clip(p_BE, -h, h)|``; with the
centre inside the box, ``signed_distance = -depth - r`` where ``depth`` is the distance to the nearest
face. It is continuous everywhere and contact means ``signed_distance <= 0``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from numba import njit
from pydrake.math import RigidTransform, RollPitchYaw

from drake_baxter.errors import CommandError, ConfigurationError
from drake_baxter.validation import finite_vector, positive_finite

__all__ = [
    "FORCE_MODELS",
    "MAX_EXTENT_M",
    "MAX_FORCE_N",
    "MAX_RENDERED_STIFFNESS_N_PER_M",
    "MAX_STIFFNESS_N_PER_M",
    "REGIONS",
    "CollisionFeedback",
    "CompiledFeedback",
    "OrientedBox",
    "SphereBoxResult",
    "feedback_force",
    "sphere_box_contact",
    "validate_feedback_parameters",
]

#: Force models: "constant" (the thesis: a fixed magnitude F on contact) or "spring" (k * penetration).
FORCE_MODELS = ("constant", "spring")
#: Stiffest spring a scenario may ask for [N/m]: a Phantom Omni renders about 1 N/mm stably,
#: and at 1e5 N/m a 0.03 mm penetration already saturates its 3.3 N peak.
MAX_RENDERED_STIFFNESS_N_PER_M = 1e5
#: What these functions accept at all: boxes, radii and distances up to 1000 km, springs up to
#: 1e9 N/m, forces up to 1e4 N. Within them no product or sum of squares can overflow, so a
#: failure can only be the position's (the estimator relies on that), never a silent zero force.
MAX_EXTENT_M = 1e6
MAX_STIFFNESS_N_PER_M = 1e9
MAX_FORCE_N = 1e4

_AXES = "xyz"


def _region_name(kind: str, signs: np.ndarray, axes: Iterable[int]) -> str:
    return kind + "".join(("+" if signs[i] > 0 else "-") + _AXES[i] for i in axes)


def _all_region_names() -> tuple[str, ...]:
    names = ["inside"]
    for n_beyond, kind in ((1, "face"), (2, "edge"), (3, "corner")):
        for code in np.ndindex(3, 3, 3):
            signs = np.array(code) - 1
            axes = np.flatnonzero(signs)
            if len(axes) == n_beyond:
                names.append(_region_name(kind, signs, axes))
    return tuple(names)


#: Every region name: "inside", 6 faces, 12 edges, 8 corners.
REGIONS = _all_region_names()


@dataclass(frozen=True, eq=False)
class OrientedBox:
    """A box obstacle: frame B at the box centre, axes along its edges.

    ``eq=False``: boxes compare by identity, since element-wise array equality has no single truth
    value. The pose and extents are stored as private copies, so the caller's objects may change freely.

    Attributes:
        name: label reported as ``nearest_box_name``.
        X_WB: pose of the box frame B in world W.
        half_extents: half of the box's size along B's x, y, z [m], each finite and > 0.
    """

    name: str
    X_WB: RigidTransform
    half_extents: np.ndarray
    _R_WB: np.ndarray = field(init=False, repr=False)
    _p_WBo_W: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        if not isinstance(self.name, str) or not self.name:
            raise ConfigurationError(f"OrientedBox.name must be a non-empty string, got {self.name!r}")
        if not isinstance(self.X_WB, RigidTransform):
            raise ConfigurationError(
                f"OrientedBox {self.name!r}: X_WB must be a pydrake RigidTransform, got "
                f"{type(self.X_WB).__name__} (use OrientedBox.from_xyz_rpy for position + rpy)"
            )
        if not np.all(np.isfinite(self.X_WB.GetAsMatrix4())):
            raise ConfigurationError(f"OrientedBox {self.name!r}: X_WB must be finite")
        if np.linalg.norm(self.X_WB.translation()) > MAX_EXTENT_M:
            raise ConfigurationError(
                f"OrientedBox {self.name!r}: X_WB's origin must be within {MAX_EXTENT_M:g} m of W's"
            )
        half_extents = finite_vector(
            self.half_extents, f"OrientedBox {self.name!r}: half_extents", error=ConfigurationError
        )
        if np.any(half_extents <= 0.0) or np.any(half_extents > MAX_EXTENT_M):
            raise ConfigurationError(
                f"OrientedBox {self.name!r}: half_extents must all be > 0 and <= {MAX_EXTENT_M:g} m, got {half_extents}"
            )
        half_extents.setflags(write=False)
        # Frozen dataclass: object.__setattr__ stores private copies and the cached rotation/translation.
        object.__setattr__(self, "X_WB", RigidTransform(self.X_WB))
        object.__setattr__(self, "half_extents", half_extents)
        R_WB = self.X_WB.rotation().matrix()
        p_WBo_W = self.X_WB.translation()
        R_WB.setflags(write=False)
        p_WBo_W.setflags(write=False)
        object.__setattr__(self, "_R_WB", R_WB)
        object.__setattr__(self, "_p_WBo_W", p_WBo_W)

    @classmethod
    def from_xyz_rpy(cls, name: str, p_WBo_W, rpy_WB, half_extents) -> OrientedBox:
        """A box from its centre ``p_WBo_W`` [m], roll-pitch-yaw ``rpy_WB`` [rad], half extents [m]."""
        p = finite_vector(p_WBo_W, f"OrientedBox {name!r}: p_WBo_W", error=ConfigurationError)
        rpy = finite_vector(rpy_WB, f"OrientedBox {name!r}: rpy_WB", error=ConfigurationError)
        return cls(name=name, X_WB=RigidTransform(RollPitchYaw(rpy), p), half_extents=half_extents)


@dataclass(frozen=True)
class SphereBoxResult:
    """Where a sphere stands relative to one box.

    Attributes:
        box_name: the box's name.
        region: "inside", "face+x", "edge+x-z", "corner-x+y+z", ... (see the module docstring).
        signed_distance: centre-to-surface distance minus the radius [m]; <= 0 means contact.
        normal_W: unit vector from the box towards the sphere centre, in W: the face normal over a face,
            (p - closest) / |p - closest| beside an edge or corner (eq. 5.7), the nearest face's outward
            normal when the centre is inside.
        closest_point_W: closest point of the box surface to the centre, in W [m].
    """

    box_name: str
    region: str
    signed_distance: float
    normal_W: np.ndarray
    closest_point_W: np.ndarray

    @property
    def in_contact(self) -> bool:
        """True when the sphere touches or overlaps the box (D <= r)."""
        return self.signed_distance <= 0.0

    @property
    def penetration(self) -> float:
        """How far the sphere overlaps the box, max(0, -signed_distance) [m]."""
        return max(0.0, -self.signed_distance)


def _validate_radius(radius) -> float:
    return positive_finite(radius, "radius", maximum=MAX_EXTENT_M)


def _contact_in_box_frame(p_BE: np.ndarray, half_extents: np.ndarray):
    """Region, unsigned centre-to-surface distance, outward unit normal and closest point, all in B."""
    beyond = np.abs(p_BE) > half_extents
    signs = np.where(p_BE >= 0.0, 1.0, -1.0)
    n_beyond = int(np.count_nonzero(beyond))
    if n_beyond == 0:
        # Inside: push out through the nearest face (lowest axis index on ties).
        depths = half_extents - np.abs(p_BE)
        axis = int(np.argmin(depths))
        closest = p_BE.copy()
        closest[axis] = signs[axis] * half_extents[axis]
        normal = np.zeros(3)
        normal[axis] = signs[axis]
        return "inside", -float(depths[axis]), normal, closest
    closest = np.clip(p_BE, -half_extents, half_extents)
    axes = np.flatnonzero(beyond)
    if n_beyond == 1:
        # Over a face (eq. 5.4): distance along the face normal only.
        axis = int(axes[0])
        normal = np.zeros(3)
        normal[axis] = signs[axis]
        distance = float(abs(p_BE[axis]) - half_extents[axis])
        return _region_name("face", signs, axes), distance, normal, closest
    # Beside an edge or a corner (eqs. 5.6, 5.7): along the closest-point-to-centre vector.
    offset = p_BE - closest
    distance = float(np.linalg.norm(offset))
    kind = "edge" if n_beyond == 2 else "corner"
    return _region_name(kind, signs, axes), distance, offset / distance, closest


def sphere_box_contact(p_WEo_W, radius: float, box: OrientedBox) -> SphereBoxResult:
    """Classifies the sphere centre against one box and measures their signed distance.

    Args:
        p_WEo_W: sphere (end-effector) centre in world [m], finite (3,); else CommandError (also when
            it is so large that the distance overflows).
        radius: sphere radius [m], finite and > 0; else ConfigurationError.
        box: the obstacle.

    Returns:
        The region, signed distance [m], outward normal and closest surface point in W.
    """
    p_WE = finite_vector(p_WEo_W, "p_WEo_W", error=CommandError)
    r = _validate_radius(radius)
    if not isinstance(box, OrientedBox):
        raise ConfigurationError(f"box must be an OrientedBox, got {type(box).__name__}")
    return _sphere_box_contact(p_WE, r, box)


def _sphere_box_contact(p_WE: np.ndarray, radius: float, box: OrientedBox) -> SphereBoxResult:
    # A finite centre near float max can overflow; report it as a bad command, not as a NaN distance.
    with np.errstate(over="ignore", invalid="ignore"):
        p_BE = box._R_WB.T @ (p_WE - box._p_WBo_W)
        region, surface_distance, normal_B, closest_B = _contact_in_box_frame(p_BE, box.half_extents)
    if not (np.isfinite(surface_distance) and np.all(np.isfinite(normal_B))):
        raise CommandError(f"p_WEo_W = {p_WE} is too far from box {box.name!r} to measure (floating-point overflow)")
    return SphereBoxResult(
        box_name=box.name,
        region=region,
        signed_distance=surface_distance - radius,
        normal_W=box._R_WB @ normal_B,
        closest_point_W=box._R_WB @ closest_B + box._p_WBo_W,
    )


class CollisionFeedback(NamedTuple):
    """Result of :func:`feedback_force` (unpacks as a 4-tuple).

    Attributes:
        force_W: feedback force on the operator's hand, in W [N], norm <= max_force_N.
        min_signed_distance: smallest signed distance over the boxes [m]; no_obstacle_distance
            when there is no box.
        in_contact: True when any box has signed distance <= 0.
        nearest_box_name: name of the box with the smallest signed distance; None without boxes.
    """

    force_W: np.ndarray
    min_signed_distance: float
    in_contact: bool
    nearest_box_name: str | None


def validate_feedback_parameters(
    radius,
    boxes,
    model,
    constant_force_N,
    stiffness_N_per_m,
    max_force_N,
    no_obstacle_distance,
) -> tuple[OrientedBox, ...]:
    """Checks the parameters of :func:`feedback_force` and returns the boxes as a tuple.

    Raises ConfigurationError naming the bad field: radius, forces, stiffness and no_obstacle_distance
    must be finite, > 0 and within MAX_EXTENT_M, MAX_FORCE_N, MAX_STIFFNESS_N_PER_M; model one of
    FORCE_MODELS; boxes OrientedBox objects with distinct names.
    """
    _validate_radius(radius)
    if not isinstance(model, str) or model not in FORCE_MODELS:
        raise ConfigurationError(f"model must be one of {FORCE_MODELS}, got {model!r}")
    positive_finite(constant_force_N, "constant_force_N", maximum=MAX_FORCE_N)
    positive_finite(stiffness_N_per_m, "stiffness_N_per_m", maximum=MAX_STIFFNESS_N_PER_M)
    positive_finite(max_force_N, "max_force_N", maximum=MAX_FORCE_N)
    positive_finite(no_obstacle_distance, "no_obstacle_distance", maximum=MAX_EXTENT_M)
    try:
        boxes = tuple(boxes)
    except TypeError as exc:
        raise ConfigurationError(f"boxes must be an iterable of OrientedBox, got {boxes!r}") from exc
    for box in boxes:
        if not isinstance(box, OrientedBox):
            raise ConfigurationError(f"boxes must hold OrientedBox objects, got {type(box).__name__}")
    names = [box.name for box in boxes]
    duplicates = sorted({name for name in names if names.count(name) > 1})
    if duplicates:
        raise ConfigurationError(f"boxes must have distinct names, repeated: {duplicates}")
    return boxes


def feedback_force(
    p_WEo_W,
    radius: float,
    boxes: Iterable[OrientedBox],
    *,
    model: str,
    constant_force_N: float = 0.88,
    stiffness_N_per_m: float = 200.0,
    max_force_N: float = 3.3,
    no_obstacle_distance: float = 10.0,
) -> CollisionFeedback:
    """The collision force fed back to the haptic device for one end-effector sphere.

    For every box in contact (signed distance <= 0) a force along that box's ``normal_W`` is added:
    magnitude ``constant_force_N`` for ``model="constant"`` (the thesis's constant F), or
    ``stiffness_N_per_m * penetration`` for ``model="spring"`` (so exactly zero at first touch). The
    sum is then saturated to norm ``max_force_N``. Forces from boxes on opposite sides may cancel.

    Args:
        p_WEo_W: sphere centre in world [m], finite (3,); else CommandError (also on overflow).
        radius: sphere radius [m].
        boxes: the obstacles; may be empty.
        model: one of FORCE_MODELS.
        constant_force_N: force magnitude per box in contact for the constant model [N]; default
            0.88 N, the Phantom Omni's continuous force.
        stiffness_N_per_m: spring stiffness for the spring model [N/m].
        max_force_N: saturation of the total force norm [N]; default 3.3 N, the Omni's peak force.
        no_obstacle_distance: reported distance when there is no box [m]: a large finite stand-in for
            "nothing in range", because downstream signals must stay finite.

    Returns:
        CollisionFeedback(force_W [N], min_signed_distance [m], in_contact, nearest_box_name).
    """
    boxes = validate_feedback_parameters(
        radius, boxes, model, constant_force_N, stiffness_N_per_m, max_force_N, no_obstacle_distance
    )
    p_WE = finite_vector(p_WEo_W, "p_WEo_W", error=CommandError)
    force_W = np.zeros(3)
    min_signed_distance = float(no_obstacle_distance)
    nearest_box_name = None
    in_contact = False
    for box in boxes:
        result = _sphere_box_contact(p_WE, float(radius), box)
        if nearest_box_name is None or result.signed_distance < min_signed_distance:
            min_signed_distance = result.signed_distance
            nearest_box_name = box.name
        if result.in_contact:
            in_contact = True
            magnitude = constant_force_N if model == "constant" else stiffness_N_per_m * result.penetration
            force_W += magnitude * result.normal_W
    norm = float(np.linalg.norm(force_W))
    if not math.isfinite(norm):  # unreachable within the parameter ranges; never a silent zero force
        raise CommandError(f"p_WEo_W = {p_WE}: the contact force overflows (floating-point overflow)")
    if norm > max_force_N:
        force_W *= max_force_N / norm
    return CollisionFeedback(force_W, min_signed_distance, in_contact, nearest_box_name)


@njit(cache=True)
def _feedback_kernel(
    p_WE,
    R_WB,
    p_WBo_W,
    half_extents,
    radius,
    spring,
    constant_force_N,
    stiffness_N_per_m,
    max_force_N,
    no_obstacle_distance,
    force_W,
):
    """feedback_force for boxes stacked in arrays; returns (min signed distance, in contact, nearest
    box index or -1, ok). ``ok`` is False when a distance or normal is not finite (overflow)."""
    force_W[:] = 0.0
    min_distance, nearest, in_contact = no_obstacle_distance, -1, False
    p_BE, normal_B = np.empty(3), np.empty(3)
    for b in range(half_extents.shape[0]):
        h = half_extents[b]
        for i in range(3):  # p_BE = R_WB^T (p_WE - p_WBo_W)
            p_BE[i] = (
                R_WB[b, 0, i] * (p_WE[0] - p_WBo_W[b, 0])
                + R_WB[b, 1, i] * (p_WE[1] - p_WBo_W[b, 1])
                + R_WB[b, 2, i] * (p_WE[2] - p_WBo_W[b, 2])
            )
        n_beyond, axis = 0, -1
        for i in range(3):
            if abs(p_BE[i]) > h[i]:
                n_beyond += 1
                axis = i
        normal_B[:] = 0.0
        if n_beyond == 0:  # inside: out through the nearest face (lowest axis on ties)
            axis = 0
            for i in range(1, 3):
                if h[i] - abs(p_BE[i]) < h[axis] - abs(p_BE[axis]):
                    axis = i
            distance = -(h[axis] - abs(p_BE[axis]))
            normal_B[axis] = 1.0 if p_BE[axis] >= 0.0 else -1.0
        elif n_beyond == 1:  # over a face (eq. 5.4)
            distance = abs(p_BE[axis]) - h[axis]
            normal_B[axis] = 1.0 if p_BE[axis] >= 0.0 else -1.0
        else:  # beside an edge or a corner (eqs. 5.6, 5.7)
            for i in range(3):
                normal_B[i] = p_BE[i] - min(max(p_BE[i], -h[i]), h[i])
            distance = math.sqrt(normal_B[0] ** 2 + normal_B[1] ** 2 + normal_B[2] ** 2)
            for i in range(3):
                normal_B[i] /= distance
        if not (math.isfinite(distance) and np.all(np.isfinite(normal_B))):
            return 0.0, False, -1, False
        signed = distance - radius
        if nearest < 0 or signed < min_distance:
            min_distance, nearest = signed, b
        if signed <= 0.0:
            in_contact = True
            magnitude = stiffness_N_per_m * max(0.0, -signed) if spring else constant_force_N
            for i in range(3):
                force_W[i] += magnitude * (
                    R_WB[b, i, 0] * normal_B[0] + R_WB[b, i, 1] * normal_B[1] + R_WB[b, i, 2] * normal_B[2]
                )
    norm = math.sqrt(force_W[0] ** 2 + force_W[1] ** 2 + force_W[2] ** 2)
    if not math.isfinite(norm):  # unreachable within the parameter ranges; never a silent zero force
        return 0.0, False, -1, False
    if norm > max_force_N:
        for i in range(3):
            force_W[i] *= max_force_N / norm
    return min_distance, in_contact, nearest, True


class CompiledFeedback:
    """:func:`feedback_force` for fixed boxes and parameters, compiled: no Python per box.

    Agrees with feedback_force to rounding (the tests compare them); a position that is not
    finite or overflows raises CommandError, as there.
    """

    def __init__(
        self,
        radius: float,
        boxes: Iterable[OrientedBox],
        *,
        model: str,
        constant_force_N: float = 0.88,
        stiffness_N_per_m: float = 200.0,
        max_force_N: float = 3.3,
        no_obstacle_distance: float = 10.0,
    ):
        self._boxes = validate_feedback_parameters(
            radius, boxes, model, constant_force_N, stiffness_N_per_m, max_force_N, no_obstacle_distance
        )
        n = len(self._boxes)
        self._R_WB = np.array([box._R_WB for box in self._boxes]).reshape(n, 3, 3)
        self._p_WBo_W = np.array([box._p_WBo_W for box in self._boxes]).reshape(n, 3)
        self._half_extents = np.array([box.half_extents for box in self._boxes]).reshape(n, 3)
        self._parameters = (
            float(radius),
            model == "spring",
            float(constant_force_N),
            float(stiffness_N_per_m),
            float(max_force_N),
            float(no_obstacle_distance),
        )
        self(np.zeros(3))  # compile or load the kernel now, not inside the first simulated step

    @property
    def boxes(self) -> tuple[OrientedBox, ...]:
        return self._boxes

    def __call__(self, p_WEo_W) -> CollisionFeedback:
        p_WE = finite_vector(p_WEo_W, "p_WEo_W", error=CommandError)
        force_W = np.empty(3)
        distance, contact, nearest, ok = _feedback_kernel(
            p_WE, self._R_WB, self._p_WBo_W, self._half_extents, *self._parameters, force_W
        )
        if not ok:
            raise CommandError(f"p_WEo_W = {p_WE} is too far from the boxes to measure (floating-point overflow)")
        return CollisionFeedback(force_W, distance, contact, self._boxes[nearest].name if nearest >= 0 else None)
