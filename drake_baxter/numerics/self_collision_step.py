"""The step limit of the self-collision avoidance: the closest safe joint step to a requested one.

For the checked pairs near each other, d_i is the pair's signed distance predicted at the current
command and g_i = dd_i/dq its gradient (the pair's normal times the difference of the witness
points' Jacobians). A step delta keeps a pair at least ``margin`` apart to first order when

    d_i + g_i . delta >= margin          (a pair already inside the margin: g_i . delta >= 0),

that is g_i . delta >= -max(0, d_i - margin): a step may always move a pair apart or keep it, never
bring it closer than the margin, and never needs to push it away (so delta = 0, holding, is always
allowed). With a ``fraction`` below 1 a step may close only that fraction of the remaining gap
(a velocity damper: the approach decays geometrically onto the margin). The joint and speed limits are the box lower
<= delta <= upper (containing 0).
:func:`limit_step` projects the request onto the intersection (Dykstra's alternating projections),
then scales the result down to the largest fraction that satisfies every constraint exactly, so the
step it returns is feasible whatever the number of iterations.
"""

from __future__ import annotations

import numpy as np

__all__ = ["distance_constraint_bounds", "limit_step"]


def distance_constraint_bounds(distances: np.ndarray, margin: float, fraction: float = 1.0) -> np.ndarray:
    """The lower bound b_i of g_i . delta for each pair [m]: -fraction * max(0, d_i - margin).

    ``fraction`` in (0, 1] is how much of the remaining gap one step may close (1: all of it, the
    plain margin constraint; less: a velocity damper, the approach slows as the gap closes, so the
    servo following the command is not stopped abruptly at the margin)."""
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"fraction must be in (0, 1], got {fraction!r}")
    return -fraction * np.maximum(0.0, np.asarray(distances, dtype=float) - margin)


def limit_step(
    request: np.ndarray,
    gradients: np.ndarray,
    bounds: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    *,
    iterations: int = 60,
) -> tuple[np.ndarray, np.ndarray]:
    """The step nearest ``request`` (n) with ``gradients @ step >= bounds`` (m, n; m) and
    ``lower <= step <= upper`` (lower <= 0 <= upper), and which constraints the request broke.

    Returns (step, binding): ``binding[i]`` is True where the request would have brought pair i
    closer than allowed (``gradients[i] @ request < bounds[i]``)."""
    request = np.asarray(request, dtype=float)
    G = np.asarray(gradients, dtype=float).reshape(-1, request.size)
    b = np.asarray(bounds, dtype=float)
    lower, upper = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    step = np.clip(request, lower, upper)
    binding = G @ request < b
    if not np.any(G @ step < b):
        return step, binding
    norms2 = np.einsum("ij,ij->i", G, G)
    usable = norms2 > 1e-18
    # Dykstra: the box, then each half-space, each with its correction term.
    x = step.copy()
    corrections = np.zeros((len(b) + 1, x.size))
    for _ in range(iterations):
        y = x + corrections[0]
        x = np.clip(y, lower, upper)
        corrections[0] = y - x
        for i in np.flatnonzero(usable):
            y = x + corrections[i + 1]
            violation = b[i] - G[i] @ y
            x = y + (violation / norms2[i]) * G[i] if violation > 0.0 else y
            corrections[i + 1] = y - x
    x = np.clip(x, lower, upper)
    # Exact feasibility: the largest alpha in [0, 1] with G (alpha x) >= b (alpha = 0 always works, b <= 0).
    gx = G @ x
    alpha = 1.0
    for i in np.flatnonzero(gx < b):
        alpha = min(alpha, b[i] / gx[i])  # gx < b <= 0, so the ratio is in [0, 1)
    return np.clip(alpha, 0.0, 1.0) * x, binding
