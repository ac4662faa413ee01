"""Redundancy resolution of the thesis (sections 3.5 to 3.8) as plain numpy functions.

Everything here is array in, array out: no Drake context. The planner
LeafSystem and the ``move`` command call :func:`resolve_rates` once per tick;
the other public functions are its building blocks, exposed for tests and
studies.

The maths, in the thesis's numbering:

* Manipulability (3.15) ``w = sqrt(det(J J^T))``.
* Singularity-robust (SR) inverse (3.18) ``J^* = J^T (J J^T + k I)^-1`` with
  the damping (3.19) ``k = k0 (1 - w/w0)^2`` below ``w0``, else 0; at ``k = 0``
  it is the pseudoinverse (3.16).
* Weighted least-norm (WLN) solution (3.27), combined with the SR inverse:
  ``W^-1 J^T (J W^-1 J^T + k I)^-1`` with ``W = diag(1 + |dH/dq_i|)`` (3.28)
  and the joint-limit criterion gradient (3.29). An infinite weight freezes a
  joint: its column drops out of the solve exactly.
* Joint-limit conditions: the four of Alqasemi (section 3.6.2, current against
  previous angle) and the five new ones (3.6.2.2, current against the
  forecast of 3.6.2.1).
* Safety conditions (3.40, 3.41), applied to the rates or by re-solving.

Which weighting and post-filter a method uses is declared in its entry of the
registry :mod:`drake_baxter.numerics.methods`.

Units are SI: angles [rad], rates [rad/s], Jacobians with linear rows [m/rad]
first and angular rows [1] last, twists ``[v (m/s); omega (rad/s)]``. The
thesis's damping constants are cm-based; see :func:`damping_cm_to_si`.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from drake_baxter.errors import CommandError, ConfigurationError
from drake_baxter.numerics.methods import COMPILED_METHODS, PlannerMethod, planner_method
from drake_baxter.robot.baxter_spec import ArmLimits
from drake_baxter.validation import nonnegative_finite

__all__ = [
    "THESIS_W0_CM",
    "THESIS_K0_CM",
    "PINV_RCOND",
    "ORIGINAL_CONDITIONS",
    "FORECAST_CONDITIONS",
    "damping_cm_to_si",
    "RedundancyParams",
    "RateSolution",
    "manipulability",
    "sr_damping",
    "sr_inverse",
    "wln_sr_inverse",
    "joint_limit_gradient",
    "chan_dubey_weights",
    "original_condition_weights",
    "forecast_condition_weights",
    "forecast_step",
    "apply_safety",
    "resolve_rates",
]

#: The thesis's manipulability threshold w0 (section 4.3), in its cm-based units.
THESIS_W0_CM = 2e4
#: The thesis's damping at a singularity k0 (section 4.3), in its cm-based units.
THESIS_K0_CM = 570.0

#: Relative cut-off of the pseudoinverse at k = 0: singular values at or below
#: ``PINV_RCOND * sigma_max`` count as zero (as ``np.linalg.pinv(J, rcond=PINV_RCOND)``).
#: It sits far above the rounding noise of a computed Jacobian (about 1e-15
#: sigma_max), so noise directions never get rates of 1e15 times the others, and
#: far below any ratio that matters for Baxter (sigma_min / sigma_max >= 1e-5
#: whenever w >= w0).
PINV_RCOND = 1e-10

# Accepted joint ranges q_max - q_min [rad]: any real joint, and no 0/0 or inf/inf in dH/dq.
_MIN_SPAN, _MAX_SPAN = 1e-60, 1e60

# The m x m normal-equations solve is used only when cond(J J^T + k I) is provably at
# most MAX_NORMAL_COND (error about cond * 1e-16, so <= 1e-6 relative) and its trace
# is not tiny (A^-1 x could overflow); otherwise the SVD of J.
MAX_NORMAL_COND = 1e10
MIN_SOLVE_TRACE = 1e-150
# At k = 0, singular values below this also count as zero: their inverse could overflow.
_MIN_SINGULAR_VALUE = 1e-150

_DEFAULT_BAND = 0.01  # [rad], see RedundancyParams.band
_DEFAULT_EQUAL_EPS = 1e-9  # [rad], see RedundancyParams.equal_eps

#: Codes returned by :func:`original_condition_weights` (section 3.6.2, Alqasemi).
ORIGINAL_CONDITIONS = {
    1: "inside, moving towards the nearest limit: W = 1 + |dH/dq|",
    2: "inside, moving away from the nearest limit: W = 1",
    3: "on or past a limit, moving further out: W = inf (frozen)",
    4: "on or past a limit, moving back in: W = 1",
}

#: Codes returned by :func:`forecast_condition_weights` (section 3.6.2.2).
FORECAST_CONDITIONS = {
    0: "none applies (forecast as far from mid-range as q, on the other side): W = 1 + |dH/dq(q_fore)|",
    1: "both inside, forecast closer to a limit: W = 1 + |dH/dq(q_fore)|",
    2: "forecast closer to mid-range: W = 1",
    3: "forecast on or past a limit: W = inf (frozen)",
    4: "forecast equals q, q outside the very-close-to-limit band: W = 1 + |dH/dq(q_fore)|",
    5: "forecast equals q, q inside the very-close-to-limit band: W = inf (frozen)",
}


def damping_cm_to_si(w0_cm: float, k0_cm: float) -> tuple[float, float]:
    """Converts the SR-inverse constants (w0, k0) from the thesis's cm-based units to SI.

    For a 6xn Jacobian whose first three rows are linear, changing metres to
    centimetres multiplies those rows by 100: ``det(J J^T)`` grows by 100^6,
    so ``w`` by 100^3, and the linear block of ``J J^T``, to which ``k`` is
    added, by 100^2. Hence ``w0_si = w0_cm / 1e6`` and ``k0_si = k0_cm / 1e4``.

    The k conversion is exact for the linear block only: the angular rows do
    not scale, so in SI the angular block gets 1e4 times less damping than in
    the thesis's cm run (an exact match would need the non-scalar damping
    ``diag(k/1e4, k/1e4, k/1e4, k, k, k)`` in place of ``k I``).

    Returns:
        (w0 [SI: m^3], k0 [SI: m^2]).
    """
    return w0_cm / 100.0**3, k0_cm / 100.0**2


_W0_SI, _K0_SI = damping_cm_to_si(THESIS_W0_CM, THESIS_K0_CM)


@dataclass(frozen=True)
class RedundancyParams:
    """Tuning of :func:`resolve_rates`, SI units.

    Attributes:
        k0: damping at a singularity (3.19) [m^2]; default the thesis's 570 cm^2-units.
        w0: manipulability threshold below which damping starts (3.19) [m^3];
            default the thesis's 2e4 cm^3-units.
        band: width of the very-close-to-limit area of conditions 4 and 5,
            measured inwards from each limit [rad]. Default 0.01 rad (0.57 deg):
            a little over twice the +-0.25 deg accuracy Baxter's joints have
            near their limits (thesis 5.2.3), so a joint inside the band could
            be on the limit within its own position error.
        equal_eps: the forecast "equals" the current angle when
            ``|q_fore - q| <= equal_eps`` [rad] (conditions 4 and 5). Default
            1e-9 rad: well above the rounding of a zero rate times dt, far
            below any commanded step (1e-9 rad per 0.5 ms tick is 2e-6 rad/s).
        safety_allow_return: in the safety conditions, let a joint past its
            limit move back towards the range (only motion further out is
            zeroed). False reads eq. 3.40 literally (any motion is zeroed).
    """

    k0: float = _K0_SI
    w0: float = _W0_SI
    band: float = _DEFAULT_BAND
    equal_eps: float = _DEFAULT_EQUAL_EPS
    safety_allow_return: bool = True

    def __post_init__(self):
        for name, positive in (("k0", False), ("w0", True), ("band", False), ("equal_eps", False)):
            value = getattr(self, name)
            if not (_is_real(value) and (value > 0 if positive else value >= 0)):
                bound = "> 0" if positive else ">= 0"
                raise ConfigurationError(f"RedundancyParams.{name} must be finite and {bound}, got {value!r}")
        if not isinstance(self.safety_allow_return, bool):
            raise ConfigurationError(
                f"RedundancyParams.safety_allow_return must be a bool, got {self.safety_allow_return!r}"
            )


@dataclass(frozen=True, slots=True)
class RateSolution:
    """One tick of :func:`resolve_rates`.

    Attributes:
        qdot: commanded joint rates (n,) [rad/s].
        w: manipulability of J (3.15) [SI: m^3 for 6xn].
        k: SR damping used (3.19) [SI: m^2].
        weights: diagonal of W (n,) [1]; ``inf`` marks a frozen joint; all 1 for
            the unweighted methods.
        conditions: joint-limit condition code per joint (n,), see
            ORIGINAL_CONDITIONS / FORECAST_CONDITIONS; 0 when the method has none.
        q_fore: the unweighted forecast ``q + J^* twist dt`` (3.6.2.1) (n,) [rad].
            Computed for every method: it drives the forecast methods and is a
            diagnostic ("where would the plain SR inverse go") for the others.
    """

    qdot: np.ndarray
    w: float
    k: float
    weights: np.ndarray
    conditions: np.ndarray
    q_fore: np.ndarray


# --------------------------------------------------------------------------- validation


def _matrix(J, name: str = "J") -> np.ndarray:
    J = np.asarray(J, dtype=float)
    if J.ndim != 2 or J.size == 0:
        raise ConfigurationError(f"{name} must be a non-empty 2-D matrix, got shape {J.shape}")
    if not np.isfinite(J).all():
        raise CommandError(f"{name} must be finite, got {J}")
    return J


def _vector(x, name: str, n: int) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.shape != (n,):
        raise ConfigurationError(f"{name} must have shape ({n},), got {x.shape}")
    if not np.isfinite(x).all():
        raise CommandError(f"{name} must be finite, got {x}")
    return x


def _joint_vector(q, name: str = "q") -> np.ndarray:
    q = np.asarray(q, dtype=float)
    if q.ndim != 1:
        raise ConfigurationError(f"{name} must be a 1-D vector of joint values, got shape {q.shape}")
    return _vector(q, name, q.size)


class _Range(NamedTuple):
    """Validated position limits of n joints, with the terms the kernels reuse."""

    lo: np.ndarray
    hi: np.ndarray
    center: np.ndarray  # hi + lo: twice the mid-range angle
    quarter_span_sq: np.ndarray  # (hi - lo)^2 / 4


def _range(q_min, q_max, n: int) -> _Range:
    lo = np.asarray(q_min, dtype=float)
    hi = np.asarray(q_max, dtype=float)
    if lo.shape != (n,) or hi.shape != (n,):
        raise ConfigurationError(f"joint limits q_min, q_max must have shape ({n},), got {lo.shape} and {hi.shape}")
    span = hi - lo
    # The bounds keep every kernel free of 0/0 and inf/inf (any real joint is far inside
    # them); the comparisons also reject NaN and infinite limits.
    if not ((span > _MIN_SPAN) & (span < _MAX_SPAN)).all():
        raise ConfigurationError(
            f"joint limits must be finite with {_MIN_SPAN:g} < q_max - q_min < {_MAX_SPAN:g} [rad], "
            f"got q_min={lo}, q_max={hi}"
        )
    return _Range(lo, hi, hi + lo, 0.25 * span * span)


def _is_real(value) -> bool:
    """A finite real scalar (Python or numpy), not a bool."""
    return isinstance(value, numbers.Real) and not isinstance(value, bool) and math.isfinite(value)


def _time_step(dt) -> float:
    if not (_is_real(dt) and dt > 0):
        raise ConfigurationError(f"dt must be a finite scalar > 0 [s], got {dt!r}")
    return float(dt)


def _speed_limits(qdot_max, n: int, name: str = "qdot_max") -> np.ndarray:
    qdot_max = np.asarray(qdot_max, dtype=float)
    if qdot_max.shape != (n,) or not (np.isfinite(qdot_max).all() and (qdot_max > 0.0).all()):
        raise ConfigurationError(f"{name} must be {n} finite speed limits > 0 [rad/s], got {qdot_max!r}")
    return qdot_max


# --------------------------------------------------------------------------- kernels (inputs already checked)
# The kernels run under np.errstate(**_QUIET): LAPACK's LU warns on an exactly singular
# matrix (its determinant is then 0, as wanted), and dH/dq overflows to inf next to a
# limit (a frozen joint, as wanted). Callers enter it once per call, not per kernel.

_QUIET = {"divide": "ignore", "over": "ignore"}


def _manipulability_from_det(gram_det: float) -> float:
    # det(J J^T) >= 0 in exact arithmetic: rounding below 0 (or NaN after overflow) means w = 0.
    return math.sqrt(gram_det) if gram_det > 0.0 else 0.0


def _k_of_w(w: float, w0: float, k0: float) -> float:
    return k0 * (1.0 - w / w0) ** 2 if w < w0 else 0.0


def _sr_apply(J: np.ndarray, k: float, x: np.ndarray, gram_det: float | None = None) -> np.ndarray:
    """``J^*(k) @ x`` for a vector or matrix x, with J^* of eq. 3.18 (pseudoinverse at k = 0).

    ``gram_det``, if given, is det(J J^T), reused when k = 0.
    """
    m = J.shape[0]
    A = J @ J.T
    if k > 0.0:
        A.flat[:: m + 1] += k
    if _well_conditioned(A, k, gram_det if k == 0.0 else None):
        return J.T @ np.linalg.solve(A, x)
    # Ill-conditioned: J^* = V diag(s / (s^2 + k)) U^T from the SVD of J itself,
    # which does not suffer the squared condition number of J J^T.
    U, s, Vt = np.linalg.svd(J, full_matrices=False)
    if k > 0.0:
        gain = s / (s * s + k)  # <= 1 / (2 sqrt(k)): finite
    else:
        keep = s > max(PINV_RCOND * s[0], _MIN_SINGULAR_VALUE)
        gain = np.divide(1.0, s, out=np.zeros_like(s), where=keep)
    if x.ndim == 2:
        gain = gain[:, None]
    return Vt.T @ (gain * (U.T @ x))


def _well_conditioned(A: np.ndarray, k: float, det: float | None) -> bool:
    """Whether cond(A) <= MAX_NORMAL_COND is proven for A = J J^T + k I (det: det(A) if known).

    The eigenvalues of A lie in [k, trace] and lambda_min >= det / trace^(m-1), so
    cond(A) <= trace / k and cond(A) <= trace^m / det (compared as m-th roots: no overflow).
    A tiny trace goes to the SVD: there A^-1 x (up to m 1e10 |x| / trace) could overflow.
    """
    trace = float(A.trace())
    if not MIN_SOLVE_TRACE < trace < np.inf:
        return False
    if k * MAX_NORMAL_COND > trace:
        return True
    if det is None:
        det = float(np.linalg.det(A))
    m = A.shape[0]
    return det > 0.0 and det ** (1.0 / m) * MAX_NORMAL_COND ** (1.0 / m) > trace


def _wln_apply(J: np.ndarray, weights: np.ndarray, k: float, x: np.ndarray) -> np.ndarray:
    """``W^-1 J^T (J W^-1 J^T + k I)^-1 @ x`` via J_W = J W^-1/2 (eqs. 3.22 to 3.27)."""
    root_inverse = 1.0 / np.sqrt(weights)  # exactly 0 for an infinite weight: the column drops out
    y = _sr_apply(J * root_inverse, k, x)
    return (root_inverse[:, None] if y.ndim == 2 else root_inverse) * y


def _gradient(q: np.ndarray, r: _Range) -> np.ndarray:
    """dH/dq of eq. 3.29 (2q form) at q; +-inf on or past a limit."""
    to_upper, from_lower = r.hi - q, q - r.lo  # both > 0 strictly inside, exactly 0 on a limit
    product = to_upper * from_lower
    g = r.quarter_span_sq * (from_lower - to_upper) / (product * product)  # may overflow to inf
    return np.where(product > 0.0, g, np.copysign(np.inf, from_lower - to_upper))


def _mid_distance(q: np.ndarray, r: _Range) -> np.ndarray:
    """Twice the distance from mid-range [rad]; it equals the span on a limit."""
    return np.abs(2.0 * q - r.center)


def _original_conditions(q, q_prev, r: _Range):
    outward = _mid_distance(q, r) >= _mid_distance(q_prev, r)  # a tie counts as outward
    inside = (q > r.lo) & (q < r.hi)
    codes = np.where(outward, 1, 2) + np.where(inside, 0, 2)  # 1, 2 inside; 3, 4 outside
    # Outward: 1 + |dH/dq|, which is inf on or past a limit (condition 3).
    weights = np.where(outward, 1.0 + np.abs(_gradient(q, r)), 1.0)
    return weights, codes


def _forecast_conditions(q, q_fore, r: _Range, band: float, equal_eps: float):
    dist, dist_fore = _mid_distance(q, r), _mid_distance(q_fore, r)
    fore_out = (q_fore <= r.lo) | (q_fore >= r.hi)
    # Later assignments take precedence.
    codes = np.zeros(q.shape, dtype=int)
    codes[dist_fore > dist] = 1
    codes[fore_out] = 3
    codes[dist_fore < dist] = 2
    same = np.abs(q_fore - q) <= equal_eps
    any_same = bool(same.any())
    if any_same:
        codes[same] = 4
        codes[same & (np.minimum(r.hi - q, q - r.lo) <= band)] = 5
        codes[same & fore_out] = 3
    # Codes 1, 4 and 0 keep the criterion; code 3 has it infinite already (forecast on or past a limit).
    weights = 1.0 + np.abs(_gradient(q_fore, r))
    weights[codes == 2] = 1.0
    if any_same:
        weights[codes == 5] = np.inf
    return weights, codes


def _safety(q, qdot, r: _Range, qdot_max, allow_return: bool):
    if allow_return:
        stop = ((q > r.hi) & (qdot > 0.0)) | ((q < r.lo) & (qdot < 0.0))
    else:
        stop = (q > r.hi) | (q < r.lo)
    return np.minimum(np.maximum(np.where(stop, 0.0, qdot), -qdot_max), qdot_max)


def _speed_scaled(qdot, qdot_max):
    """The rates divided by one factor to within the speed limits (the direction of the motion kept)."""
    ratio = float(np.max(np.abs(qdot) / qdot_max))
    return qdot / ratio if ratio > 1.0 else qdot


def _safety_resolve(J, twist, q, qdot, weights, k: float, dt: float, r: _Range, qdot_max, allow_return: bool):
    """The safety conditions applied by re-solving: (qdot, weights) with the offending joints frozen.

    In place of 3.41's per-joint clamp, the rates are divided by one factor to within the
    speed limits, which keeps the direction of the end-effector motion. A joint offends
    when that step would end past a limit moving outwards (which covers one on or past a
    limit moving further out) or, with ``allow_return=False``, when it is past a limit at
    all (eq. 3.40 read literally). Offending joints get an infinite weight and the weighted
    SR solve is repeated, until none is left: each round freezes at least one more joint,
    so n rounds suffice (with every joint frozen the rates are 0).

    Why: the clamp of 3.40 acts only once a joint is past its limit, and then drops that
    joint's share of the motion; and condition 2's unit weight does not make the weighted
    rate point towards mid-range, so the solve can drive such a joint outwards
    (docs/thesis_ch4.md, findings 3 and 4). Here no step crosses, and the free joints
    take the frozen one's share.
    """
    weights = weights.copy()
    past = ((q < r.lo) | (q > r.hi)) & (not allow_return)
    for _ in range(q.size):
        step = _speed_scaled(qdot, qdot_max) * dt
        q_next = q + step
        offending = (((q_next < r.lo) & (step < 0.0)) | ((q_next > r.hi) & (step > 0.0)) | past) & np.isfinite(weights)
        if not offending.any():
            break
        weights[offending] = np.inf
        qdot = _wln_apply(J, weights, k, twist)
    return _speed_scaled(qdot, qdot_max), weights


# --------------------------------------------------------------------------- public functions


def manipulability(J) -> float:
    """Yoshikawa's manipulability ``w = sqrt(det(J J^T))`` (eq. 3.15) [SI: m^3 for a 6xn J].

    Zero at a singularity. A slightly negative determinant from rounding
    (J J^T is positive semidefinite) is taken as 0, so is a NaN one after overflow.
    """
    J = _matrix(J)
    with np.errstate(**_QUIET):
        return _manipulability_from_det(float(np.linalg.det(J @ J.T)))


def sr_damping(w: float, w0: float, k0: float) -> float:
    """The SR damping factor of eq. 3.19: ``k0 (1 - w/w0)^2`` for ``w < w0``, else 0.

    Continuous at ``w0`` (both branches give 0 there) and equal to k0 at a singularity.

    Args:
        w: manipulability (3.15) [same units as w0], >= 0.
        w0: threshold [m^3 in SI], > 0.
        k0: damping at a singularity (w = 0) [m^2 in SI], >= 0.
    """
    if not (_is_real(w0) and w0 > 0):
        raise ConfigurationError(f"w0 must be a finite scalar > 0, got {w0!r}")
    k0 = nonnegative_finite(k0, "k0")
    if not (_is_real(w) and w >= 0):
        raise CommandError(f"manipulability w must be a finite scalar >= 0, got {w!r}")
    return _k_of_w(float(w), float(w0), k0)


def sr_inverse(J, k: float) -> np.ndarray:
    """Nakamura's singularity-robust inverse ``J^T (J J^T + k I)^-1`` (eq. 3.18), shape (n, m).

    With ``k = 0`` it is the Moore-Penrose pseudoinverse (3.16), and stays
    defined for a singular J: singular values <= ``PINV_RCOND * sigma_max``
    are dropped, as ``np.linalg.pinv(J, rcond=PINV_RCOND)`` does (and so are
    any below 1e-150, whose inverse could overflow). The m x m system is
    solved directly (``np.linalg.solve``) when its condition number is
    provably below 1e10 (from ``cond <= trace / k`` or ``cond <= trace^m / det``),
    else the SVD of J is used; no explicit inverse is formed. For k > 0 each
    singular-value gain ``s / (s^2 + k)`` is at most ``1 / (2 sqrt(k))``, so
    ``|J^* x| <= |x| / (2 sqrt(k))``.

    Args:
        J: m x n Jacobian.
        k: damping [SI: m^2], finite and >= 0.
    """
    J = _matrix(J)
    k = nonnegative_finite(k, "damping k")
    with np.errstate(**_QUIET):
        return _sr_apply(J, k, np.eye(J.shape[0]))


def wln_sr_inverse(J, weights, k: float) -> np.ndarray:
    """Weighted least-norm SR inverse ``W^-1 J^T (J W^-1 J^T + k I)^-1`` (eq. 3.27 with 3.18), (n, m).

    Computed as ``W^-1/2 (J W^-1/2)^*`` (eqs. 3.22 to 3.26).

    Args:
        J: m x n Jacobian.
        weights: diagonal of W (n,), each > 0 (normally >= 1). ``numpy.inf``
            freezes a joint: its W^-1 entry is exactly 0, so its column drops
            out and its row of the result is exactly zero. With every joint
            frozen the result is all zeros.
        k: damping [SI: m^2], finite and >= 0. With k = 0 and singular free
            columns the result is the pseudoinverse of the reduced (weighted)
            problem: least squares over the free joints.
    """
    J = _matrix(J)
    weights = np.asarray(weights, dtype=float)
    if weights.shape != (J.shape[1],):
        raise ConfigurationError(f"weights must have shape ({J.shape[1]},), got {weights.shape}")
    if not (weights > 0.0).all():  # also rejects NaN
        raise ConfigurationError(f"weights must be > 0 (inf freezes a joint), got {weights}")
    k = nonnegative_finite(k, "damping k")
    with np.errstate(**_QUIET):
        return _wln_apply(J, weights, k, np.eye(J.shape[0]))


def joint_limit_gradient(q, q_min, q_max) -> np.ndarray:
    """Gradient of Chan and Dubey's joint-limit criterion, per joint (eq. 3.29) [1/rad].

    With ``H = sum (q_max - q_min)^2 / (4 (q_max - q)(q - q_min))``::

        dH/dq_i = (q_max - q_min)^2 (2 q_i - q_max - q_min) / (4 (q_max - q_i)^2 (q_i - q_min)^2)

    The thesis prints the factor as ``(q_i - q_max - q_min)``; that is a typo:
    the derivative of H has ``2 q_i``, and the thesis's own next sentence,
    "when the current joint angle is in the middle between maximum and minimum
    of joint limits, the value is zero", holds only for the 2q form (the
    printed one is zero at q = q_max + q_min, not at mid-range).

    The gradient is 0 at mid-range, positive above it, negative below. On or
    past a limit it is ``+inf`` (upper) or ``-inf`` (lower) by definition (the
    formula itself would fall again past the limit); within rounding of a
    limit it may overflow to inf. Never NaN.
    """
    q = _joint_vector(q)
    r = _range(q_min, q_max, q.size)
    with np.errstate(**_QUIET):
        return _gradient(q, r)


def chan_dubey_weights(q, q_min, q_max) -> np.ndarray:
    """Chan and Dubey's weights ``W_ii = 1 + |dH/dq_i|`` (eq. 3.28) [1], inf on or past a limit."""
    return 1.0 + np.abs(joint_limit_gradient(q, q_min, q_max))


def original_condition_weights(q, q_prev, q_min, q_max) -> tuple[np.ndarray, np.ndarray]:
    """Alqasemi's four joint-limit conditions (section 3.6.2): weights and condition codes.

    From the current angle q and the previous one q_prev [rad], per joint:

    1. inside the range, moving towards the nearest limit: ``W = 1 + |dH/dq(q)|``;
    2. inside, moving away from it: W = 1 (criterion term zero);
    3. on or past a limit, moving further out: ``W = inf`` (frozen);
    4. on or past a limit, moving back towards the range: W = 1.

    "Moving towards the limit" is Chan and Dubey's test ``Delta|dH/dq| >= 0``.
    As |dH/dq| grows strictly with the distance from mid-range, it is
    evaluated as ``|q - mid| >= |q_prev - mid|``, which stays finite outside
    the range. A joint that did not move (q == q_prev) counts as moving
    towards the limit and is penalised, as in Chan and Dubey; for a joint
    resting on a limit that is the joint lock the thesis reports (4.4.1, test 3).

    Returns:
        (weights (n,), codes (n,) in 1..4, see ORIGINAL_CONDITIONS).
    """
    q = _joint_vector(q)
    q_prev = _vector(q_prev, "q_prev", q.size)
    r = _range(q_min, q_max, q.size)
    with np.errstate(**_QUIET):
        return _original_conditions(q, q_prev, r)


def forecast_condition_weights(
    q, q_fore, q_min, q_max, band: float = _DEFAULT_BAND, equal_eps: float = _DEFAULT_EQUAL_EPS
) -> tuple[np.ndarray, np.ndarray]:
    """The thesis's five new joint-limit conditions (3.6.2.2): weights and condition codes.

    From the current angle q and the forecast q_fore [rad] (:func:`forecast_step`), per joint:

    1. both inside, q_fore closer to a limit than q: ``W = 1 + |dH/dq(q_fore)|``;
    2. q_fore closer to mid-range than q (wherever q is): W = 1;
    3. q_fore on or past a limit: ``W = inf`` (frozen);
    4. ``|q_fore - q| <= equal_eps`` and q not within ``band`` of a limit:
       ``W = 1 + |dH/dq(q_fore)|``;
    5. ``|q_fore - q| <= equal_eps`` and q within ``band`` of a limit: W = inf.

    The criterion is evaluated at the forecast, not at q: the thesis says "the
    weighting matrix should be really applied for the next joint angle by
    forecasting the joint motion, theta_fore, not by the current joint", and
    "use the forecasted joints in the performance criterion function".

    Precedence: 4 and 5 (no motion) come first, except that a forecast on or
    past a limit is always condition 3. Among moving joints, condition 2 wins
    over 3 when both angles are past a limit and the forecast is nearer the
    range: condition 3 is there to stop a joint crossing a limit, and freezing
    a joint on its way back would lock it outside (the problem the new
    conditions set out to solve; the thesis wants joints to "easily move back
    to the joint range from outside of joint limits"). Code 0 marks the one
    case no condition covers, a forecast as far from mid-range as q but on the
    other side, weighted like 1.

    Args:
        band: width of the very-close-to-limit area, inwards from each limit [rad], >= 0.
        equal_eps: tolerance for "forecast equals current" [rad], >= 0.

    Returns:
        (weights (n,), codes (n,) in 0..5, see FORECAST_CONDITIONS).
    """
    q = _joint_vector(q)
    q_fore = _vector(q_fore, "q_fore", q.size)
    r = _range(q_min, q_max, q.size)
    band, equal_eps = nonnegative_finite(band, "band"), nonnegative_finite(equal_eps, "equal_eps")
    with np.errstate(**_QUIET):
        return _forecast_conditions(q, q_fore, r, band, equal_eps)


def forecast_step(J, twist, q, dt: float, k: float) -> np.ndarray:
    """The forecast of 3.6.2.1: ``q_fore = q + J^*(q) twist dt`` with the unweighted SR inverse [rad].

    Args:
        J: m x n Jacobian at q.
        twist: commanded end-effector velocity (m,) [m/s, rad/s].
        q: current joint angles (n,) [rad].
        dt: time step [s], > 0.
        k: SR damping [SI: m^2], >= 0.
    """
    J = _matrix(J)
    m, n = J.shape
    twist = _vector(twist, "twist", m)
    q = _vector(q, "q", n)
    k, dt = nonnegative_finite(k, "damping k"), _time_step(dt)
    with np.errstate(**_QUIET):
        return q + _sr_apply(J, k, twist) * dt


def apply_safety(q, qdot, q_min, q_max, qdot_max, allow_return: bool = True) -> np.ndarray:
    """Alqasemi's safety conditions (eqs. 3.40 and 3.41) on commanded joint rates [rad/s].

    3.40: a joint past its limit (``q > q_max`` or ``q < q_min``, strictly) gets
    zero rate. Read literally (``allow_return=False``) that stops the joint
    for good: a joint that starts past its limit could never come back. With
    ``allow_return=True`` (default) only motion further out is zeroed and a
    rate back towards the range passes. 3.41: a rate with ``|qdot| >= qdot_max``
    becomes ``sign(qdot) qdot_max``, joint by joint (which changes the
    direction of the end-effector motion, as in the thesis).

    Args:
        q: joint angles (n,) [rad].
        qdot: commanded rates (n,) [rad/s].
        q_min, q_max: position limits (n,) [rad].
        qdot_max: speed limits (n,) [rad/s], > 0.
        allow_return: let a joint past its limit move back towards the range.
    """
    q = _joint_vector(q)
    qdot = _vector(qdot, "qdot", q.size)
    r = _range(q_min, q_max, q.size)
    return _safety(q, qdot, r, _speed_limits(qdot_max, q.size), bool(allow_return))


def resolve_rates(
    J,
    twist,
    q,
    q_prev,
    dt: float,
    limits: ArmLimits,
    method: str = "forecast_new_safety",
    params: RedundancyParams = RedundancyParams(),
) -> RateSolution:
    """One planner tick: joint rates for an end-effector twist by one of the registry's compiled methods.

    The flow of section 4.2: manipulability and damping of J (3.15, 3.19);
    the unweighted SR forecast ``q_fore = q + J^* twist dt`` (3.6.2.1); the
    weights of the method; the weighted SR solve from the current angles
    (3.27 with 3.18); the method's post-filter (the safety conditions 3.40,
    3.41, or our re-solve). The damping k comes from w of the unweighted J, in
    every solve. Each method's weighting and post-filter are declared in
    :mod:`drake_baxter.numerics.methods`:

    * ``"pinv"``: SR inverse, no weights (test 1, "without the weight matrix";
      the damping stays on, as in the thesis's planner).
    * ``"wln"``: Chan-Dubey weights at q, no conditions (test 2).
    * ``"wln_original"``: weights with Alqasemi's four conditions, q against q_prev (test 3).
    * ``"forecast"``: forecast, then the unweighted SR inverse: identical to
      ``"pinv"``, as the thesis itself observes (test 4).
    * ``"forecast_wln"``: Chan-Dubey weights at q_fore (test 5).
    * ``"forecast_original"``: the four original conditions with q_fore in
      place of q and q in place of q_prev (4.4.2, eq. 4.8).
    * ``"forecast_new"``: the five new conditions (4.4.2, eq. 4.9).
    * ``"forecast_new_safety"``: plus the safety conditions (4.4.2, eq. 4.10).
    * ``"forecast_new_safety_resolve"`` (ours): the new conditions, then the
      safety conditions by re-solving with the offending joints frozen
      (:func:`_safety_resolve`): from inside the limits no step ends past one,
      and the speed limits scale all rates alike.

    Args:
        J: m x n Jacobian at q, linear rows first [m/rad; 1] (6x7 for Baxter).
        twist: commanded end-effector velocity (m,) [m/s, rad/s], in J's frame.
        q: current joint angles (n,) [rad].
        q_prev: previous joint angles (n,) [rad], used by ``"wln_original"``;
            on the first tick pass q.
        dt: time step [s], > 0.
        limits: joint limits (``lower``, ``upper`` [rad], ``velocity`` [rad/s]).
        method: one of COMPILED_METHODS (numerics/methods.py).
        params: damping, band and safety tuning.

    Raises:
        CommandError: J, twist, q or q_prev not finite.
        ConfigurationError: wrong shapes, bad dt, limits or method.
    """
    rule = planner_method(method, COMPILED_METHODS)
    J = _matrix(J)
    m, n = J.shape
    twist = _vector(twist, "twist", m)
    q = _vector(q, "q", n)
    q_prev = _vector(q_prev, "q_prev", n)
    dt = _time_step(dt)
    r = _range(limits.lower, limits.upper, n)
    qdot_max = _speed_limits(limits.velocity, n, "limits.velocity") if rule.post_filter != "none" else None
    with np.errstate(**_QUIET):
        return _resolve(J, twist, q, q_prev, dt, r, qdot_max, rule, params)


class RateResolver:
    """``resolve_rates`` with the limits, method and parameters checked once.

    The per-tick path of the planner LeafSystem, which validates its inputs
    itself: calling it skips the per-call checks (about a fifth of the cost),
    so J, twist, q and q_prev must be finite arrays of matching shapes.
    """

    def __init__(
        self,
        limits: ArmLimits,
        method: str = "forecast_new_safety",
        params: RedundancyParams = RedundancyParams(),
        n: int = 7,
    ):
        self._rule = planner_method(method, COMPILED_METHODS)
        self.method, self.params = method, params
        self._range = _range(limits.lower, limits.upper, n)
        self._qdot_max = (
            _speed_limits(limits.velocity, n, "limits.velocity") if self._rule.post_filter != "none" else None
        )

    def __call__(self, J: np.ndarray, twist: np.ndarray, q: np.ndarray, q_prev: np.ndarray, dt: float) -> RateSolution:
        with np.errstate(**_QUIET):
            return _resolve(J, twist, q, q_prev, dt, self._range, self._qdot_max, self._rule, self.params)


def _resolve(
    J, twist, q, q_prev, dt, r: _Range, qdot_max, rule: PlannerMethod, params: RedundancyParams
) -> RateSolution:
    """resolve_rates on checked inputs, under np.errstate(**_QUIET), by the rule's weighting and post-filter."""
    n = q.size
    gram_det = float(np.linalg.det(J @ J.T))
    w = _manipulability_from_det(gram_det)
    k = _k_of_w(w, params.w0, params.k0)
    qdot_plain = _sr_apply(J, k, twist, gram_det)
    q_fore = q + qdot_plain * dt

    no_conditions = np.zeros(n, dtype=int)
    weighting = rule.weighting
    if weighting == "none":
        weights, codes = np.ones(n), no_conditions
    elif weighting == "chan_dubey":
        weights, codes = 1.0 + np.abs(_gradient(q, r)), no_conditions
    elif weighting == "chan_dubey_forecast":
        weights, codes = 1.0 + np.abs(_gradient(q_fore, r)), no_conditions
    elif weighting == "original":
        weights, codes = _original_conditions(q, q_prev, r)
    elif weighting == "original_forecast":
        weights, codes = _original_conditions(q_fore, q, r)
    else:  # "new"
        weights, codes = _forecast_conditions(q, q_fore, r, params.band, params.equal_eps)

    qdot = qdot_plain if weighting == "none" else _wln_apply(J, weights, k, twist)
    if rule.post_filter == "safety_clamp":
        qdot = _safety(q, qdot, r, qdot_max, params.safety_allow_return)
    elif rule.post_filter == "safety_resolve":
        qdot, weights = _safety_resolve(J, twist, q, qdot, weights, k, dt, r, qdot_max, params.safety_allow_return)
    return RateSolution(qdot=qdot, w=w, k=k, weights=weights, conditions=codes, q_fore=q_fore)
