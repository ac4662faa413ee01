"""Enclosing capsules fitted to point clouds (a link mesh's vertices), and how far they stand off.

A capsule is a segment ``p_start``..``p_end`` and a radius r: the points within r of the segment.
:func:`fit_capsule` finds one that contains every given point with a small volume
(pi r^2 L + 4/3 pi r^3): the axis and length start from the points' principal axis, then
Nelder-Mead moves the two end points, the radius always being the largest point-to-segment
distance, so containment holds by construction whatever the optimiser returns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize
from scipy.spatial import ConvexHull, QhullError, cKDTree

__all__ = ["Capsule", "fit_capsule", "segment_distances", "standoff"]


@dataclass(frozen=True)
class Capsule:
    """A capsule in some frame F: the segment p_FStart..p_FEnd [m] swept by a sphere of ``radius`` [m]."""

    p_start: tuple[float, float, float]
    p_end: tuple[float, float, float]
    radius: float

    @property
    def length(self) -> float:
        """Length of the segment (Drake's Capsule length) [m]."""
        return float(np.linalg.norm(np.subtract(self.p_end, self.p_start)))

    @property
    def volume(self) -> float:
        """Volume [m^3]."""
        return float(np.pi * self.radius**2 * self.length + 4.0 / 3.0 * np.pi * self.radius**3)


def segment_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance of each row of ``points`` (n, 3) to the segment a..b [m]."""
    ab = b - a
    length2 = float(ab @ ab)
    t = np.zeros(len(points)) if length2 == 0.0 else np.clip((points - a) @ ab / length2, 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def fit_capsule(points: np.ndarray) -> Capsule:
    """A small capsule containing every row of ``points`` (n >= 4, 3) [m]."""
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 4 or not np.all(np.isfinite(points)):
        raise ValueError(f"fit_capsule needs at least 4 finite 3-D points, got shape {points.shape}")
    try:
        hull = points[ConvexHull(points).vertices]  # a capsule is convex: only the hull's vertices matter
    except QhullError:  # flat points (a thin band of a mesh): all of them
        hull = points
    centre = hull.mean(axis=0)
    axis = np.linalg.svd(hull - centre, full_matrices=False)[2][0]
    along = (hull - centre) @ axis
    radial = np.linalg.norm((hull - centre) - np.outer(along, axis), axis=1)
    r0 = float(radial.max())
    half = max(0.5 * (along.max() - along.min()) - r0, 0.0)
    mid = centre + 0.5 * (along.max() + along.min()) * axis

    def volume(x):
        a, b = x[:3], x[3:]
        r = segment_distances(hull, a, b).max()
        return np.pi * r * r * np.linalg.norm(b - a) + 4.0 / 3.0 * np.pi * r**3

    x0 = np.concatenate([mid - half * axis, mid + half * axis])
    best = minimize(volume, x0, method="Nelder-Mead", options={"xatol": 1e-5, "fatol": 1e-9, "maxiter": 4000})
    x = best.x if best.fun < volume(x0) else x0
    a, b = x[:3], x[3:]
    radius = float(segment_distances(points, a, b).max())
    return Capsule(tuple(map(float, a)), tuple(map(float, b)), radius)


def _sample_capsule_surface(capsule: Capsule, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` points on the capsule's surface, uniform by area [m]."""
    a, b, r = np.asarray(capsule.p_start), np.asarray(capsule.p_end), capsule.radius
    length = capsule.length
    axis = (b - a) / length if length > 0.0 else np.array([0.0, 0.0, 1.0])
    directions = rng.normal(size=(count, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    caps = np.where((directions @ axis >= 0.0)[:, None], b, a) + r * directions  # two half spheres
    radial = directions - np.outer(directions @ axis, axis)
    radial /= np.maximum(np.linalg.norm(radial, axis=1, keepdims=True), 1e-12)
    side = a + np.outer(rng.uniform(0.0, length, size=count), axis) + r * radial
    on_side = rng.uniform(size=count) < length / (length + 2.0 * r)  # 2 pi r L of 2 pi r L + 4 pi r^2
    return np.where(on_side[:, None], side, caps)


def _sample_triangles(vertices: np.ndarray, triangles: np.ndarray, count: int, rng: np.random.Generator) -> np.ndarray:
    """``count`` points on a triangle mesh's surface, uniform by area [m]."""
    corners = vertices[triangles]
    areas = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    chosen = rng.choice(len(triangles), size=count, p=areas / areas.sum())
    u, v = rng.uniform(size=(2, count))
    flip = u + v > 1.0
    u, v = np.where(flip, 1.0 - u, u), np.where(flip, 1.0 - v, v)
    c = corners[chosen]
    return c[:, 0] + u[:, None] * (c[:, 1] - c[:, 0]) + v[:, None] * (c[:, 2] - c[:, 0])


def standoff(
    capsule: Capsule, vertices: np.ndarray, triangles: np.ndarray, *, samples: int = 20000, seed: int = 0
) -> dict[str, float]:
    """How well ``capsule`` fits a mesh [m]: ``vertex_outside_max``/``_mean``, how far mesh vertices lie
    outside it (0 when it encloses them), and ``surface_gap_max``/``_mean``, the distance from points
    spread over the capsule's surface to the nearest point of the mesh's surface (``samples`` of each)."""
    rng = np.random.default_rng(seed)
    outside = np.maximum(
        segment_distances(vertices, np.asarray(capsule.p_start), np.asarray(capsule.p_end)) - capsule.radius, 0.0
    )
    mesh_points = np.vstack([vertices, _sample_triangles(vertices, triangles, samples, rng)])
    gaps, _ = cKDTree(mesh_points).query(_sample_capsule_surface(capsule, samples, rng))
    return {
        "vertex_outside_max": float(outside.max()),
        "vertex_outside_mean": float(outside.mean()),
        "surface_gap_max": float(gaps.max()),
        "surface_gap_mean": float(gaps.mean()),
    }


def segment_pair_distances(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> np.ndarray:
    """Distance between segments p1..q1 and p2..q2, row by row ((n, 3) each) [m].

    The clamped closest-point parameters of Ericson, Real-Time Collision Detection, 5.1.9, vectorized;
    a capsule pair's signed distance is this minus the two radii."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e = np.einsum("ij,ij->i", d1, d1), np.einsum("ij,ij->i", d2, d2)
    b, c, f = np.einsum("ij,ij->i", d1, d2), np.einsum("ij,ij->i", d1, r), np.einsum("ij,ij->i", d2, r)
    tiny = 1e-18
    denom = a * e - b * b
    s = np.where(denom > tiny, np.clip((b * f - c * e) / np.where(denom > tiny, denom, 1.0), 0.0, 1.0), 0.0)
    s = np.where(e > tiny, s, np.clip(-c / np.where(a > tiny, a, 1.0), 0.0, 1.0))  # a point for segment 2
    s = np.where(a > tiny, s, 0.0)
    t = np.where(e > tiny, (b * s + f) / np.where(e > tiny, e, 1.0), 0.0)
    # t outside [0, 1]: clamp it and recompute s for the clamped t.
    t_clamped = np.clip(t, 0.0, 1.0)
    s = np.where(t != t_clamped, np.clip((b * t_clamped - c) / np.where(a > tiny, a, 1.0), 0.0, 1.0), s)
    s = np.where(a > tiny, s, 0.0)
    closest1 = p1 + s[:, None] * d1
    closest2 = p2 + t_clamped[:, None] * d2
    return np.linalg.norm(closest1 - closest2, axis=1)
