"""Baxter's wrist IR range sensor as a ray: where it sits, how far it sees, what it reads.

The sensor is the official description's ``{side}_hand_range`` frame S, fixed in ``{side}_hand``
(H) at p_HoSo_H = (0.032, -0.020245, 0.0288) m with roll-pitch-yaw (0, -pi/2, -pi/2), the same on
both arms (baxter_description/urdf/baxter.urdf, joints right_hand_range and left_hand_range). It
measures along Sx (sensor_msgs/Range: "0 angle corresponds to the x-axis of the sensor"), which that
rotation turns onto Hz: the gripper's approach axis.

Its range, 0.004 to 0.4 m, and its 100 Hz rate are those of the same file's Gazebo ray sensor for
the frame (``<range><min>0.004</min><max>0.4</max></range>``, ``<update_rate>100.0</update_rate>``).
Rethink's hardware specification is quoted (issue 26) as about 4 to 40 cm; we have no copy of it, so
the numbers used are the description's, a file anyone can read (its minimum, 4 mm, is the one that
differs: 4 cm may be the specification's, or a misreading of 0.004 m; ours to settle on hardware).

The reading follows REP 117 (ROS's convention for range readings): the distance [m] to the first
surface along the ray when it lies in [min_range, max_range]; ``+inf`` when nothing is within
max_range (no return); ``-inf`` when the surface is nearer than min_range (too close to measure).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from drake_baxter.numerics.ray_cast import ray_boxes, ray_hit

__all__ = [
    "IR_MAX_RANGE_M",
    "IR_MIN_RANGE_M",
    "IR_RATE_HZ",
    "X_HAND_RANGE",
    "first_hit",
    "nearest_box_hit",
    "range_reading",
    "ray_in_world",
]

#: The description's Gazebo ray sensor on {side}_hand_range: min, max [m] and rate [Hz].
IR_MIN_RANGE_M = 0.004
IR_MAX_RANGE_M = 0.4
IR_RATE_HZ = 100.0


def _rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


#: X_HS: the range frame in the hand frame (4x4), from the official description's joint origin.
X_HAND_RANGE = np.eye(4)
X_HAND_RANGE[:3, :3] = _rpy_matrix(0.0, -1.57079632679, -1.57079632679)
X_HAND_RANGE[:3, 3] = [0.032, -0.020245, 0.0288]
X_HAND_RANGE.flags.writeable = False


def ray_in_world(X_WH: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(p_WSo_W, u_W): the sensor's origin and unit measuring axis Sx in world, from the hand's pose X_WH."""
    X_WS = np.asarray(X_WH, dtype=float) @ X_HAND_RANGE
    return X_WS[:3, 3].copy(), X_WS[:3, 0].copy()


def first_hit(p_WSo_W, u_W, shapes: Iterable[tuple[str, tuple, np.ndarray]]) -> float:
    """Distance [m] along the ray to the nearest of ``shapes`` [(kind, parameters, X_WG 4x4)], or inf
    (the boxes in one vectorized slab test, the other shapes one by one)."""
    p, u = np.asarray(p_WSo_W, dtype=float), np.asarray(u_W, dtype=float)
    nearest, boxes = math.inf, []
    for kind, parameters, X_WG in shapes:
        if kind == "box":
            boxes.append((X_WG, parameters))
            continue
        R_WG, p_WG = X_WG[:3, :3], X_WG[:3, 3]
        nearest = min(nearest, ray_hit(kind, parameters, R_WG.T @ (p - p_WG), R_WG.T @ u))
    if boxes:
        X_WG = np.array([X_WG for X_WG, _ in boxes])
        nearest = min(nearest, nearest_box_hit(p, u, X_WG, np.array([h for _, h in boxes])))
    return nearest


def nearest_box_hit(p: np.ndarray, u: np.ndarray, X_WG: np.ndarray, half_extents: np.ndarray) -> float:
    """Distance [m] along the ray (origin ``p``, direction ``u`` in W) to the nearest of n boxes, their
    poses X_WG (n, 4, 4) and half extents (n, 3), or inf: :func:`first_hit`'s vectorized slab test."""
    R_GW = X_WG[:, :3, :3].transpose(0, 2, 1)
    p_G = np.einsum("nij,nj->ni", R_GW, p - X_WG[:, :3, 3])
    u_G = np.einsum("nij,j->ni", R_GW, u)
    return float(ray_boxes(p_G, u_G, half_extents).min())


def range_reading(distance_m: float, min_range_m: float = IR_MIN_RANGE_M, max_range_m: float = IR_MAX_RANGE_M) -> float:
    """The sensor's reading of a surface ``distance_m`` along the ray (REP 117; module docstring);
    a NaN distance (an unknown pose) reads -inf: as near as can be, so a display never claims free space."""
    if math.isnan(distance_m) or distance_m < min_range_m:
        return -math.inf
    if distance_m > max_range_m:
        return math.inf
    return float(distance_m)
