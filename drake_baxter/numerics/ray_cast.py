"""Where a ray first meets a shape: closed-form ray-box, ray-sphere and ray-cylinder intersections.

The wrist IR range sensor (numerics/ir_range.py) is a ray; SceneGraph in Drake 1.51 has no general
ray cast (QueryObject gives signed distances, not hits along a direction), so the hits are computed
here, in each shape's own frame G, with Drake's shape conventions: a Box centred on Go with half
sizes ``half_extents`` along Gx, Gy, Gz; a Sphere centred on Go; a Cylinder centred on Go with its
axis along Gz and total length ``length``.

Every function takes the ray's origin ``p_GoSo_G`` [m] and unit direction ``u_G`` in G and returns
the distance t >= 0 [m] along the ray to the first point of the solid (so 0 when the origin is
inside or on it), or ``math.inf`` when the ray misses it. Pure numerics, no Drake context.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["SHAPE_KINDS", "ray_box", "ray_boxes", "ray_cylinder", "ray_hit", "ray_sphere"]

#: The shapes a ray can be cast against, by kind: the parameters ray_hit passes on.
SHAPE_KINDS = ("box", "sphere", "cylinder")


def _slab(p: float, u: float, low: float, high: float) -> tuple[float, float]:
    """The ray parameters (enter, leave) within low <= p + t u <= high; (inf, -inf) when never."""
    if u == 0.0:
        return (-math.inf, math.inf) if low <= p <= high else (math.inf, -math.inf)
    a, b = (low - p) / u, (high - p) / u
    return (a, b) if a <= b else (b, a)


def ray_box(p_GoSo_G, u_G, half_extents) -> float:
    """Distance along the ray to the box (slab method: the intersection of the three slabs' intervals)."""
    enter, leave = 0.0, math.inf
    for p, u, h in zip(p_GoSo_G, u_G, half_extents):
        a, b = _slab(float(p), float(u), -float(h), float(h))
        enter, leave = max(enter, a), min(leave, b)
        if enter > leave:
            return math.inf
    return enter


def ray_boxes(p_GoSo_G: np.ndarray, u_G: np.ndarray, half_extents: np.ndarray) -> np.ndarray:
    """:func:`ray_box` of n rays and boxes at once, each row in its own box's frame ((n, 3) arrays): (n,)."""
    p, u, h = (np.asarray(a, dtype=float).reshape(-1, 3) for a in (p_GoSo_G, u_G, half_extents))
    # A tiny u overflows to +-inf: the slab's bound at infinity, as the limit says.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        a, b = (-h - p) / u, (h - p) / u
    parallel = u == 0.0  # inside the slab: no bound; outside: never
    inside = np.abs(p) <= h
    low = np.where(parallel, np.where(inside, -np.inf, np.inf), np.minimum(a, b))
    high = np.where(parallel, np.where(inside, np.inf, -np.inf), np.maximum(a, b))
    enter = np.maximum(low.max(axis=1), 0.0)
    leave = high.min(axis=1)
    return np.where(enter <= leave, enter, np.inf)


def _quadratic_entry(a: float, b: float, c: float) -> tuple[float, float]:
    """The real roots t0 <= t1 of a t^2 + 2 b t + c = 0 (a > 0); (inf, -inf) with none."""
    disc = b * b - a * c
    if disc < 0.0:
        return math.inf, -math.inf
    root = math.sqrt(disc)
    # The root that does not cancel, then the other by Vieta (c / a = t0 t1).
    q = -(b + math.copysign(root, b))
    if q == 0.0:
        return 0.0, 0.0
    t0, t1 = q / a, c / q
    return (t0, t1) if t0 <= t1 else (t1, t0)


def ray_sphere(p_GoSo_G, u_G, radius: float) -> float:
    """Distance along the ray to the ball of ``radius`` centred on Go."""
    p, u = np.asarray(p_GoSo_G, dtype=float), np.asarray(u_G, dtype=float)
    c = float(p @ p) - radius * radius
    if c <= 0.0:
        return 0.0
    t0, t1 = _quadratic_entry(float(u @ u), float(p @ u), c)
    return t0 if 0.0 <= t0 <= t1 else math.inf


def ray_cylinder(p_GoSo_G, u_G, radius: float, length: float) -> float:
    """Distance along the ray to the solid cylinder (axis Gz, centred on Go, ``length`` long): the
    intersection of the infinite round cylinder's interval with the slab |z| <= length / 2."""
    p, u = np.asarray(p_GoSo_G, dtype=float), np.asarray(u_G, dtype=float)
    enter, leave = _slab(float(p[2]), float(u[2]), -length / 2, length / 2)
    a, b, c = float(u[0] ** 2 + u[1] ** 2), float(p[0] * u[0] + p[1] * u[1]), float(p[0] ** 2 + p[1] ** 2) - radius**2
    if a == 0.0:  # parallel to the axis: inside the round part or never
        round_in, round_out = (-math.inf, math.inf) if c <= 0.0 else (math.inf, -math.inf)
    else:
        round_in, round_out = _quadratic_entry(a, b, c)
    enter, leave = max(enter, round_in, 0.0), min(leave, round_out)
    return enter if enter <= leave else math.inf


def ray_hit(kind: str, parameters: tuple, p_GoSo_G, u_G) -> float:
    """The distance of the shape ``kind`` (one of SHAPE_KINDS) with ``parameters`` (box: half extents
    (3,); sphere: (radius,); cylinder: (radius, length)) along the ray, or inf."""
    if kind == "box":
        return ray_box(p_GoSo_G, u_G, parameters)
    if kind == "sphere":
        return ray_sphere(p_GoSo_G, u_G, parameters[0])
    if kind == "cylinder":
        return ray_cylinder(p_GoSo_G, u_G, parameters[0], parameters[1])
    raise ValueError(f"shape kind must be one of {SHAPE_KINDS}, got {kind!r}")
