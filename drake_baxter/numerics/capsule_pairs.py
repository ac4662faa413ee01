"""The self-collision broad phase's capsule-pair distances, compiled with numba (one loop, no temporaries).

:func:`capsule_pair_distances` is robot.capsule_fit.segment_pair_distances (Ericson's clamped
closest points, vectorized in numpy) minus the two radii, for pairs of rows of one table of
segments, with numpy's own order of operations, so the two agree bit for bit where numpy sums as
measured here (numpy 2.4 on x86-64: ``einsum("ij,ij->i")`` of 3-vectors is (x0 y0 + x2 y2) + x1 y1,
``linalg.norm(axis=1)`` is sqrt((x0^2 + x1^2) + x2^2); np.clip's NaN and signed-zero rules).
tests/test_self_collision.py checks it on random segments, degenerate ones too.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["capsule_pair_distances"]

#: segment_pair_distances' threshold for a degenerate (point) segment or parallel pair.
_TINY = 1e-18


@njit(cache=True)
def _clip01(x):
    """np.clip(x, 0, 1) as numpy computes it: max then min, a NaN passed through."""
    if not math.isnan(x):
        x = x if x > 0.0 else 0.0
    if not math.isnan(x):
        x = x if x < 1.0 else 1.0
    return x


@njit(cache=True)
def _dot(x0, x1, x2, y0, y1, y2):
    """einsum("ij,ij->i")'s sum of three products, in its order."""
    return (x0 * y0 + x2 * y2) + x1 * y1


@njit(cache=True)
def capsule_pair_distances(start, end, rows_a, rows_b, radius_a, radius_b):
    """For each k: the distance between segments rows_a[k] and rows_b[k] of ``start``..``end`` ((m, 3)
    each) minus radius_a[k] and radius_b[k] [m] ((n,) each): capsule pairs' signed distance."""
    out = np.empty(rows_a.shape[0])
    for k in range(rows_a.shape[0]):
        i, j = rows_a[k], rows_b[k]
        p1x, p1y, p1z = start[i, 0], start[i, 1], start[i, 2]
        p2x, p2y, p2z = start[j, 0], start[j, 1], start[j, 2]
        d1x, d1y, d1z = end[i, 0] - p1x, end[i, 1] - p1y, end[i, 2] - p1z
        d2x, d2y, d2z = end[j, 0] - p2x, end[j, 1] - p2y, end[j, 2] - p2z
        rx, ry, rz = p1x - p2x, p1y - p2y, p1z - p2z
        a = _dot(d1x, d1y, d1z, d1x, d1y, d1z)
        e = _dot(d2x, d2y, d2z, d2x, d2y, d2z)
        b = _dot(d1x, d1y, d1z, d2x, d2y, d2z)
        c = _dot(d1x, d1y, d1z, rx, ry, rz)
        f = _dot(d2x, d2y, d2z, rx, ry, rz)
        denom = a * e - b * b
        s = _clip01((b * f - c * e) / denom) if denom > _TINY else 0.0
        if not e > _TINY:  # a point for segment 2
            s = _clip01(-c / (a if a > _TINY else 1.0))
        if not a > _TINY:
            s = 0.0
        t = (b * s + f) / e if e > _TINY else 0.0
        t_clamped = _clip01(t)
        if t != t_clamped:  # clamp t and recompute s for it
            s = _clip01((b * t_clamped - c) / (a if a > _TINY else 1.0))
        if not a > _TINY:
            s = 0.0
        wx = (p1x + s * d1x) - (p2x + t_clamped * d2x)
        wy = (p1y + s * d1y) - (p2y + t_clamped * d2y)
        wz = (p1z + s * d1z) - (p2z + t_clamped * d2z)
        out[k] = math.sqrt((wx * wx + wy * wy) + wz * wz) - radius_a[k] - radius_b[k]
    return out
