"""The planner's tick compiled with numba: runs of ticks with no Python per tick.

The same numerics as the reference implementation in plain Python/numpy
(:func:`drake_baxter.numerics.planner.planner_update`, which calls
:mod:`~drake_baxter.numerics.kinematics` and :mod:`~drake_baxter.numerics.redundancy`), for every
compiled method of the registry (:mod:`~drake_baxter.numerics.methods`: the kernel branches on a
method's weighting rule and post-filter, by their codes) and every wiring; the tests compare the
two tick by tick. Only the linear algebra differs: the 6x6 systems ``J J^T + k I`` are solved by
Cholesky here (LU in the reference), and their determinants come from the same factorisation, so
results agree to rounding (about 1e-12), not bit for bit.

Ill-conditioned solves are left to the reference: the kernel uses a solve only
where the reference would (its condition number provably below 1e10, from the
trace, k and the determinant); otherwise it stops *before* that tick, with the
state untouched, and returns the tick's index. :class:`CompiledPlanner` then takes
that one tick with the reference (whose SVD path handles singular Jacobians) and
resumes the kernel after it.

State arrays are updated in place: ``q_command`` (7), ``q_prev`` (7), ``target``
(7, [p; quaternion wxyz]), ``diagnostics`` (16), ``rejected`` (1).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from drake_baxter.numerics.kinematics import DH_A, DH_TURNS, BaxterArm, dh_chain
from drake_baxter.numerics.methods import POST_FILTERS, WEIGHTINGS, planner_method
from drake_baxter.numerics.planner import FROM_MEASURED, PlannerSettings, PlannerState, planner_update
from drake_baxter.numerics.redundancy import MAX_NORMAL_COND, MIN_SOLVE_TRACE, RateResolver
from drake_baxter.robot.baxter_spec import ArmLimits

__all__ = ["CompiledPlanner"]

# The registry's rule codes, spelled out: numba freezes globals into its on-disk cache and
# invalidates that only when this file changes, so the codes are checked here, at import.
_NO_WEIGHTS, _CHAN_DUBEY, _CHAN_DUBEY_FORECAST, _ORIGINAL, _ORIGINAL_FORECAST, _NEW = range(6)
_SAFETY_CLAMP, _SAFETY_RESOLVE = 1, 2  # 0: no post-filter
assert tuple(WEIGHTINGS) == ("none", "chan_dubey", "chan_dubey_forecast", "original", "original_forecast", "new")
assert tuple(POST_FILTERS) == ("none", "safety_clamp", "safety_resolve")


@njit(cache=True)
def _matmul(A, B):
    """A @ B with loops (numba's @ needs SciPy's BLAS, which we do not depend on)."""
    C = np.zeros((A.shape[0], B.shape[1]))
    for i in range(A.shape[0]):
        for p in range(A.shape[1]):
            a = A[i, p]
            for j in range(B.shape[1]):
                C[i, j] += a * B[p, j]
    return C


@njit(cache=True)
def _matvec(A, x):
    """A @ x with loops."""
    y = np.zeros(A.shape[0])
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            y[i] += A[i, j] * x[j]
    return y


@njit(cache=True)
def _gram(J):
    """J @ J.T with loops."""
    m, n = J.shape
    A = np.zeros((m, m))
    for i in range(m):
        for j in range(i + 1):
            s = 0.0
            for p in range(n):
                s += J[i, p] * J[j, p]
            A[i, j] = s
            A[j, i] = s
    return A


# ----------------------------------------------------------------------------- kinematics


@njit(cache=True)
def _rotation_exp(x, y, z, R):
    """Rodrigues (planner.rotation_exp) into R."""
    angle = math.sqrt(x * x + y * y + z * z)
    if angle < 1e-12:
        for i in range(3):
            for j in range(3):
                R[i, j] = 1.0 if i == j else 0.0
        return
    x, y, z = x / angle, y / angle, z / angle
    s, c = math.sin(angle), math.cos(angle)
    v = 1.0 - c
    R[0, 0], R[0, 1], R[0, 2] = c + x * x * v, x * y * v - z * s, x * z * v + y * s
    R[1, 0], R[1, 1], R[1, 2] = x * y * v + z * s, c + y * y * v, y * z * v - x * s
    R[2, 0], R[2, 1], R[2, 2] = x * z * v - y * s, y * z * v + x * s, c + z * z * v


@njit(cache=True)
def _pose_from_vector(v, X):
    """kinematics.pose_from_vector into X (the quaternion normalised first)."""
    norm = math.sqrt(v[3] * v[3] + v[4] * v[4] + v[5] * v[5] + v[6] * v[6])
    w, x, y, z = v[3] / norm, v[4] / norm, v[5] / norm, v[6] / norm
    X[0, 0], X[0, 1], X[0, 2] = 1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)
    X[1, 0], X[1, 1], X[1, 2] = 2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)
    X[2, 0], X[2, 1], X[2, 2] = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    X[0, 3], X[1, 3], X[2, 3] = v[0], v[1], v[2]
    X[3, 0], X[3, 1], X[3, 2], X[3, 3] = 0.0, 0.0, 0.0, 1.0


@njit(cache=True)
def _pose_to_vector(X, v):
    """kinematics.pose_to_vector (Shepperd's method, w >= 0) into v."""
    m00, m01, m02 = X[0, 0], X[0, 1], X[0, 2]
    m10, m11, m12 = X[1, 0], X[1, 1], X[1, 2]
    m20, m21, m22 = X[2, 0], X[2, 1], X[2, 2]
    trace = m00 + m11 + m22
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        w, x, y, z = 0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        w, x, y, z = (m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        w, x, y, z = (m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        w, x, y, z = (m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    v[0], v[1], v[2] = X[0, 3], X[1, 3], X[2, 3]
    v[3], v[4], v[5], v[6] = w, x, y, z


@njit(cache=True)
def _follow_operator(X_target, twist, dt, X_ref, end_effector, max_lead_m, max_lead_rad):
    """planner.follow_operator in place on X_target: advance by the twist, then the anti-windup."""
    R = X_target[:3, :3].copy()
    v = twist[:3].copy()
    w = twist[3:].copy()
    if end_effector:
        v = _matvec(R, v)
        w = _matvec(R, w)
    step = np.empty((3, 3))
    _rotation_exp(w[0] * dt, w[1] * dt, w[2] * dt, step)
    X_target[:3, :3] = _matmul(step, R)
    for r in range(3):
        X_target[r, 3] += v[r] * dt
    dp = X_target[:3, 3] - X_ref[:3, 3]
    distance = math.sqrt(dp[0] * dp[0] + dp[1] * dp[1] + dp[2] * dp[2])
    if distance > max_lead_m:
        for r in range(3):
            X_target[r, 3] = X_ref[r, 3] + dp[r] * (max_lead_m / distance)
    R_rel = _matmul(X_ref[:3, :3].T.copy(), X_target[:3, :3].copy())
    cos_angle = min(max((R_rel[0, 0] + R_rel[1, 1] + R_rel[2, 2] - 1.0) / 2.0, -1.0), 1.0)
    if math.acos(cos_angle) > max_lead_rad:
        ax, ay, az = R_rel[2, 1] - R_rel[1, 2], R_rel[0, 2] - R_rel[2, 0], R_rel[1, 0] - R_rel[0, 1]
        norm = math.sqrt(ax * ax + ay * ay + az * az)
        if norm > 1e-9:
            _rotation_exp(ax / norm * max_lead_rad, ay / norm * max_lead_rad, az / norm * max_lead_rad, step)
            X_target[:3, :3] = _matmul(X_ref[:3, :3].copy(), step)


@njit(cache=True)
def _pose_error(X, X_target, out):
    """planner.pose_error (eq. 3.7) into out."""
    for r in range(3):
        out[r] = X_target[r, 3] - X[r, 3]
    M = _matmul(X_target[:3, :3].copy(), X[:3, :3].T.copy())
    out[3] = 0.5 * (M[2, 1] - M[1, 2])
    out[4] = 0.5 * (M[0, 2] - M[2, 0])
    out[5] = 0.5 * (M[1, 0] - M[0, 1])


# ----------------------------------------------------------------------------- redundancy


@njit(cache=True)
def _cholesky(A, L):
    """L L^T = A for a symmetric A; returns det(A), or -1.0 when A is not positive definite."""
    m = A.shape[0]
    det = 1.0
    for j in range(m):
        s = A[j, j]
        for p in range(j):
            s -= L[j, p] * L[j, p]
        if not s > 0.0:
            return -1.0
        det *= s
        L[j, j] = math.sqrt(s)
        for i in range(j + 1, m):
            t = A[i, j]
            for p in range(j):
                t -= L[i, p] * L[j, p]
            L[i, j] = t / L[j, j]
        for i in range(j):
            L[i, j] = 0.0
    return det


@njit(cache=True)
def _sr_factor(J, k, L):
    """Cholesky factor of ``J J^T + k I`` into L where redundancy._sr_apply solves directly.

    Returns (ok, det(J J^T + k I)); ok is False where the reference would take the SVD:
    its redundancy._well_conditioned test, cond <= trace / k or cond <= trace^m / det.
    """
    m = J.shape[0]
    A = _gram(J)
    trace = 0.0
    for i in range(m):
        A[i, i] += k
        trace += A[i, i]
    if not (MIN_SOLVE_TRACE < trace < np.inf):
        return False, 0.0
    det = _cholesky(A, L)
    if det <= 0.0:
        return False, det
    return (k * MAX_NORMAL_COND > trace or det ** (1.0 / m) * MAX_NORMAL_COND ** (1.0 / m) > trace), det


@njit(cache=True)
def _sr_solve(J, L, x, out):
    """``J^T (J J^T + k I)^-1 x`` into out (n), from the factor L of _sr_factor."""
    m = J.shape[0]
    y = np.empty(m)
    for i in range(m):  # L y = x
        s = x[i]
        for p in range(i):
            s -= L[i, p] * y[p]
        y[i] = s / L[i, i]
    for i in range(m - 1, -1, -1):  # L^T z = y
        s = y[i]
        for p in range(i + 1, m):
            s -= L[p, i] * y[p]
        y[i] = s / L[i, i]
    out[:] = _matvec(J.T.copy(), y)


@njit(cache=True)
def _gradient(q, lo, hi, quarter_span_sq, out):
    """redundancy._gradient (dH/dq, eq. 3.29, 2q form): +-inf on or past a limit."""
    for i in range(q.size):
        to_upper, from_lower = hi[i] - q[i], q[i] - lo[i]
        product = to_upper * from_lower
        if product > 0.0:
            out[i] = quarter_span_sq[i] * (from_lower - to_upper) / (product * product)
        else:
            out[i] = math.copysign(np.inf, from_lower - to_upper)


@njit(cache=True)
def _original_conditions(q, q_prev, lo, hi, quarter_span_sq, weights, codes):
    center = hi + lo
    g = np.empty(q.size)
    _gradient(q, lo, hi, quarter_span_sq, g)
    for i in range(q.size):
        outward = abs(2.0 * q[i] - center[i]) >= abs(2.0 * q_prev[i] - center[i])
        inside = lo[i] < q[i] < hi[i]
        codes[i] = (1 if outward else 2) + (0 if inside else 2)
        weights[i] = 1.0 + abs(g[i]) if outward else 1.0


@njit(cache=True)
def _forecast_conditions(q, q_fore, lo, hi, quarter_span_sq, band, equal_eps, weights, codes):
    center = hi + lo
    g = np.empty(q.size)
    _gradient(q_fore, lo, hi, quarter_span_sq, g)
    for i in range(q.size):
        dist, dist_fore = abs(2.0 * q[i] - center[i]), abs(2.0 * q_fore[i] - center[i])
        fore_out = q_fore[i] <= lo[i] or q_fore[i] >= hi[i]
        code = 0
        if dist_fore > dist:
            code = 1
        if fore_out:
            code = 3
        if dist_fore < dist:
            code = 2
        if abs(q_fore[i] - q[i]) <= equal_eps:
            code = 4
            if min(hi[i] - q[i], q[i] - lo[i]) <= band:
                code = 5
            if fore_out:
                code = 3
        codes[i] = code
        weights[i] = 1.0 if code == 2 else (np.inf if code == 5 else 1.0 + abs(g[i]))


@njit(cache=True)
def _wln_solve(J, weights, k, twist, L, out):
    """redundancy._wln_apply into out: J W^-1/2, its SR solve, then W^-1/2 (an infinite weight drops
    a column). Returns False, with out meaningless, where the reference would take the SVD."""
    root_inverse = 1.0 / np.sqrt(weights)
    J_W = J * root_inverse
    conditioned, _ = _sr_factor(J_W, k, L)
    if not conditioned:
        return False
    _sr_solve(J_W, L, twist, out)
    for i in range(out.size):
        out[i] *= root_inverse[i]
    return True


@njit(cache=True)
def _speed_ratio(qdot, qdot_max):
    """max |qdot_i| / qdot_max_i."""
    ratio = 0.0
    for i in range(qdot.size):
        ratio = max(ratio, abs(qdot[i]) / qdot_max[i])
    return ratio


@njit(cache=True)
def resolve_compiled(
    J,
    twist,
    q,
    q_prev,
    dt,
    weighting,
    post_filter,
    lo,
    hi,
    quarter_span_sq,
    qdot_max,
    w0,
    k0,
    band,
    equal_eps,
    allow_return,
    qdot,
    weights,
    codes,
    q_fore,
):
    """redundancy._resolve into the out arrays, by the method's weighting and post-filter codes;
    returns (ok, w, k). Nothing is meaningful if not ok."""
    n, m = q.size, J.shape[0]
    # One factorisation of J J^T gives w, and, when there is no damping, the first solve too.
    L = np.empty((m, m))
    conditioned, gram_det = _sr_factor(J, 0.0, L)
    if gram_det <= 0.0:
        return False, 0.0, 0.0
    w = math.sqrt(gram_det)
    k = k0 * (1.0 - w / w0) ** 2 if w < w0 else 0.0
    if k > 0.0:
        conditioned, _ = _sr_factor(J, k, L)
    if not conditioned:
        return False, w, k
    plain = np.empty(n)
    _sr_solve(J, L, twist, plain)
    for i in range(n):
        q_fore[i] = q[i] + plain[i] * dt
        codes[i] = 0
        weights[i] = 1.0
    if weighting == _CHAN_DUBEY or weighting == _CHAN_DUBEY_FORECAST:
        g = np.empty(n)
        _gradient(q if weighting == _CHAN_DUBEY else q_fore, lo, hi, quarter_span_sq, g)
        for i in range(n):
            weights[i] = 1.0 + abs(g[i])
    elif weighting == _ORIGINAL:
        _original_conditions(q, q_prev, lo, hi, quarter_span_sq, weights, codes)
    elif weighting == _ORIGINAL_FORECAST:
        _original_conditions(q_fore, q, lo, hi, quarter_span_sq, weights, codes)
    elif weighting == _NEW:
        _forecast_conditions(q, q_fore, lo, hi, quarter_span_sq, band, equal_eps, weights, codes)
    if weighting == _NO_WEIGHTS:
        qdot[:] = plain
    elif not _wln_solve(J, weights, k, twist, L, qdot):
        return False, w, k
    if post_filter == _SAFETY_CLAMP:
        for i in range(n):
            if allow_return:
                stop = (q[i] > hi[i] and qdot[i] > 0.0) or (q[i] < lo[i] and qdot[i] < 0.0)
            else:
                stop = q[i] > hi[i] or q[i] < lo[i]
            value = 0.0 if stop else qdot[i]
            qdot[i] = min(max(value, -qdot_max[i]), qdot_max[i])
    elif post_filter == _SAFETY_RESOLVE:
        # redundancy._safety_resolve: freeze the joints whose speed-scaled step offends, solve again.
        for _ in range(n):
            ratio = _speed_ratio(qdot, qdot_max)
            offending = False
            for i in range(n):
                step = (qdot[i] / ratio if ratio > 1.0 else qdot[i]) * dt
                q_next = q[i] + step
                crossing = (q_next < lo[i] and step < 0.0) or (q_next > hi[i] and step > 0.0)
                past = not allow_return and (q[i] < lo[i] or q[i] > hi[i])
                if (crossing or past) and np.isfinite(weights[i]):
                    weights[i] = np.inf
                    offending = True
            if not offending:
                break
            if not _wln_solve(J, weights, k, twist, L, qdot):
                return False, w, k
        ratio = _speed_ratio(qdot, qdot_max)
        if ratio > 1.0:
            for i in range(n):
                qdot[i] = qdot[i] / ratio
    return True, w, k


# ----------------------------------------------------------------------------- ticks


@njit(cache=True)
def _run_ticks(
    q_command,
    q_prev,
    target,
    diagnostics,
    rejected,
    commands,
    row0,
    row_step,
    start,
    count,
    first_tick,
    q_measured,
    settings,
    tables,
):
    """planner.planner_update for ticks ``first_tick + start`` to ``first_tick + count - 1``, at
    t = tick dt; tick ``first_tick + i`` reads the row ``row0 + i row_step`` of ``commands``
    ([twist (6), stamp (1)] rows). Returns the index i of the first tick not taken (count when
    all were): one the reference must take (an ill-conditioned solve).

    ``settings`` and ``tables`` are CompiledPlanner's packed constants (few arguments: numba's
    dispatch costs per argument).
    """
    (
        dt,
        timeout,
        measured,
        end_effector,
        correction_rate,
        max_correction_speed,
        max_lead_m,
        max_lead_rad,
        weighting,
        post_filter,
        w0,
        k0,
        band,
        equal_eps,
        allow_return,
        step_from_measured,
    ) = (
        settings[0],
        settings[1],
        settings[2] != 0.0,
        settings[3] != 0.0,
        settings[4],
        settings[5],
        settings[6],
        settings[7],
        int(settings[8]),
        int(settings[9]),
        settings[10],
        settings[11],
        settings[12],
        settings[13],
        settings[14] != 0.0,
        settings[15] != 0.0,
    )
    lo, hi, quarter_span_sq, qdot_max = tables[0], tables[1], tables[2], tables[3]
    theta_offset, a, d, turns, p_base = tables[4], tables[5], tables[6], tables[7], tables[8, :3]
    n = q_command.size
    X_ref, X_target, J = np.empty((4, 4)), np.empty((4, 4)), np.empty((6, 7))
    axes, origins = np.empty((7, 3)), np.empty((7, 3))
    error = np.empty(6)
    qdot, weights, q_fore = np.empty(n), np.empty(n), np.empty(n)
    codes = np.empty(n, dtype=np.int64)
    q_measured_ok = np.all(np.isfinite(q_measured))
    for tick in range(start, count):
        row = commands[row0 + tick * row_step]
        twist, stamp, t = row[:6], row[6], (first_tick + tick) * dt
        if not np.all(np.isfinite(twist)):
            rejected[0] += 1.0
            continue
        q_meas = q_measured if q_measured_ok else q_command
        reference = (q_meas if measured else q_command).copy()
        if not t - stamp <= timeout:
            q_prev[:] = reference  # stale: hold, and re-anchor the target on the reference pose
            dh_chain(reference, theta_offset, a, d, turns, p_base, X_ref, J, axes, origins)
            _pose_to_vector(X_ref, target)
            continue
        dh_chain(reference, theta_offset, a, d, turns, p_base, X_ref, J, axes, origins)
        _pose_from_vector(target, X_target)
        _follow_operator(X_target, twist, dt, X_ref, end_effector, max_lead_m, max_lead_rad)
        _pose_error(X_ref, X_target, error)
        for r in range(6):
            error[r] /= dt
        ok, w, k = resolve_compiled(
            J,
            error,
            reference,
            q_prev,
            dt,
            weighting,
            post_filter,
            lo,
            hi,
            quarter_span_sq,
            qdot_max,
            w0,
            k0,
            band,
            equal_eps,
            allow_return,
            qdot,
            weights,
            codes,
            q_fore,
        )
        if not ok:
            return tick
        bound = max_correction_speed * dt
        for i in range(n):
            q_next = (q_meas[i] if step_from_measured else q_command[i]) + qdot[i] * dt
            if not measured and correction_rate > 0:
                q_next += min(max(correction_rate * dt * (q_meas[i] - q_command[i]), -bound), bound)
            q_command[i] = q_next
        q_prev[:] = reference
        _pose_to_vector(X_target, target)
        diagnostics[0], diagnostics[1] = w, k
        for i in range(n):
            diagnostics[2 + i] = 0.0 if np.isinf(weights[i]) else 1.0 / weights[i]
            diagnostics[9 + i] = codes[i]
    return count


class CompiledPlanner:
    """Runs of planner ticks for one arm (:func:`drake_baxter.numerics.planner.planner_update` compiled).

    Args:
        arm, limits, settings: as for the reference planner.
        dt: tick period [s].
        command_timeout_s: a twist older than this is stale [s].
    """

    def __init__(
        self, arm: BaxterArm, limits: ArmLimits, settings: PlannerSettings, *, dt: float, command_timeout_s: float
    ):
        self._arm, self._limits, self._settings = arm, limits, settings
        self._resolver = RateResolver(limits, settings.method, settings.params)
        weighting, post_filter = planner_method(settings.method).kernel_codes
        self._dt, self._timeout = float(dt), float(command_timeout_s)
        lo, hi = np.asarray(limits.lower, dtype=float), np.asarray(limits.upper, dtype=float)
        params = settings.params
        # Packed for _run_ticks: the settings as numbers, and per-joint tables (rows).
        self._settings_array = np.array(
            [
                self._dt,
                self._timeout,
                settings.joint_feedback in FROM_MEASURED,
                settings.control_frame == "end_effector",
                settings.correction_rate,
                settings.max_correction_speed,
                settings.max_lead_m,
                settings.max_lead_rad,
                weighting,
                post_filter,
                params.w0,
                params.k0,
                params.band,
                params.equal_eps,
                params.safety_allow_return,
                settings.joint_feedback == "measured_step",
            ],
            dtype=float,
        )
        p_base = np.zeros(7)
        p_base[:3] = arm.X_Base0[:3, 3]
        self._tables = np.array(
            [lo, hi, 0.25 * (hi - lo) ** 2, limits.velocity, arm.theta_offset, DH_A, arm.d, DH_TURNS, p_base],
            dtype=float,
        )
        # Compile (the first time on a machine, some seconds; cached after) or load the kernel
        # now, when the diagram is built, rather than inside the first simulated tick.
        q_mid = 0.5 * (lo + hi)
        self.run(PlannerState.initial(arm, q_mid), np.zeros((1, 7)), 0, 1, 1, 0, q_mid)

    def run(
        self,
        state: PlannerState,
        commands: np.ndarray,
        row0: int,
        row_step: int,
        count: int,
        first_tick: int,
        q_measured: np.ndarray,
    ) -> None:
        """Takes ``count`` ticks from tick index ``first_tick`` (at t = index dt), tick i reading the
        twist and stamp in row ``row0 + i row_step`` of ``commands`` (rows [twist (6), stamp (1)]),
        with the measured angles held; updates ``state``'s arrays in place."""
        start = 0
        while start < count:
            start = _run_ticks(
                state.q_command,
                state.q_prev,
                state.target,
                state.diagnostics,
                state.rejected,
                commands,
                row0,
                row_step,
                start,
                count,
                first_tick,
                q_measured,
                self._settings_array,
                self._tables,
            )
            if start < count:  # an ill-conditioned solve: the reference takes this tick
                row = commands[row0 + start * row_step]
                planner_update(
                    self._arm,
                    self._limits,
                    self._settings,
                    state,
                    twist=row[:6],
                    stamp=float(row[6]),
                    q_measured=q_measured,
                    t=(first_tick + start) * self._dt,
                    dt=self._dt,
                    timeout=self._timeout,
                    resolver=self._resolver,
                )
                start += 1
