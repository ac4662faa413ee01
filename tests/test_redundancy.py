"""Tests of drake_baxter.numerics.redundancy: SR inverse, weighted least norm, joint-limit and safety conditions."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from drake_baxter.errors import CommandError, ConfigurationError
from drake_baxter.numerics import redundancy as rd
from drake_baxter.numerics.methods import COMPILED_METHODS, REGISTRY, planner_method
from drake_baxter.robot.baxter_spec import ArmLimits, arm_limits

LIMITS = arm_limits()
LO, HI = LIMITS.lower, LIMITS.upper
FAST = settings(max_examples=60, deadline=None)

# Entries 0 or of magnitude 1e-6..10: (sub)normal-tiny entries would make pseudoinverses overflow.
finite = st.one_of(st.just(0.0), st.floats(1e-6, 10.0), st.floats(-10.0, -1e-6))


def jacobians(m=6, n=7):
    """Random m x n matrices, including rank-deficient ones (a product through a thin middle)."""
    full = arrays(float, (m, n), elements=finite)
    thin = (
        st.integers(0, m - 1)
        .flatmap(lambda r: st.tuples(arrays(float, (m, r), elements=finite), arrays(float, (r, n), elements=finite)))
        .map(lambda ab: ab[0] @ ab[1])
    )
    return st.one_of(full, thin)


def two_link(theta1=np.radians(30.0), theta2=np.radians(-45.0), l1=10.0, l2=10.0):
    """The two-link planar Jacobian of the thesis's example (Craig 5.67) [m/rad]."""
    s1, c1 = np.sin(theta1), np.cos(theta1)
    s12, c12 = np.sin(theta1 + theta2), np.cos(theta1 + theta2)
    return np.array([[-l1 * s1 - l2 * s12, -l2 * s12], [l1 * c1 + l2 * c12, l2 * c12]])


def damped_least_squares(J, k, x):
    """Independent reference: argmin |J qd - x|^2 + k |qd|^2 as a stacked least-squares problem."""
    n = J.shape[1]
    A = np.vstack([J, np.sqrt(k) * np.eye(n)])
    b = np.concatenate([x, np.zeros(n)])
    return np.linalg.lstsq(A, b, rcond=None)[0]


# --------------------- two-link example (3.30 to 3.33, 3.36; 3.34/3.35/3.37/3.38 do not match: docs/redundancy.md)


def test_two_link_identity_weight_inverse_matches_thesis():
    """With W1 = I the WLN SR inverse is J^-1 = [[-0.1366, 0.0366], [0.2591, 0.0341]] (3.33)."""
    J = two_link()
    expected = np.array([[-0.1366, 0.0366], [0.2591, 0.0341]])
    np.testing.assert_allclose(rd.wln_sr_inverse(J, [1.0, 1.0], 0.0), expected, atol=5e-5)
    np.testing.assert_allclose(rd.sr_inverse(J, 0.0), np.linalg.inv(J), rtol=1e-12)


def test_two_link_identity_weight_rates_exact_and_thesis():
    """W1 rates are [-15.3524, 207.0678] deg/s, and the thesis's 4-digit [-15.3495, 207.0669] to 5e-3."""
    J, v = two_link(), np.array([10.0, 30.0])
    rates = np.degrees(rd.wln_sr_inverse(J, [1.0, 1.0], 0.0) @ v)
    np.testing.assert_allclose(rates, [-15.3524, 207.0678], atol=5e-5)
    np.testing.assert_allclose(rates, np.degrees(np.linalg.solve(J, v)), rtol=1e-12)
    np.testing.assert_allclose(rates, [-15.3495, 207.0669], atol=5e-3)


@pytest.mark.parametrize("frozen", [0, 1])
def test_two_link_one_joint_frozen_is_least_squares_over_the_other(frozen):
    """W2/W3: the frozen joint has exactly zero rate; the other is the least-squares fit c.v / |c|^2."""
    J, v = two_link(), np.array([10.0, 30.0])
    weights = np.ones(2)
    weights[frozen] = np.inf
    qdot = rd.wln_sr_inverse(J, weights, 0.0) @ v
    free = 1 - frozen
    column = J[:, free]
    assert qdot[frozen] == 0.0
    assert qdot[free] == pytest.approx(column @ v / (column @ column), rel=1e-12)
    assert qdot[free] == pytest.approx(np.linalg.lstsq(column[:, None], v, rcond=None)[0][0], rel=1e-12)


# --------------------------------------------------------------------------- manipulability, damping


def test_manipulability_is_product_of_singular_values():
    """w = sqrt(det(J J^T)) equals the product of J's singular values, and |det J| for a square J."""
    rng = np.random.default_rng(1)
    J = rng.normal(size=(6, 7))
    assert rd.manipulability(J) == pytest.approx(np.prod(np.linalg.svd(J, compute_uv=False)), rel=1e-10)
    assert rd.manipulability(two_link()) == pytest.approx(abs(np.linalg.det(two_link())), rel=1e-12)


@FAST
@given(jacobians())
def test_manipulability_finite_and_nonnegative(J):
    """w is finite and >= 0 for any finite J, rank-deficient ones included (no NaN from a det < 0)."""
    w = rd.manipulability(J)
    assert np.isfinite(w) and w >= 0.0


def test_manipulability_of_rank_deficient_matrix_is_zero():
    """A J with two equal rows (det(J J^T) rounds to about +-1e-16) gives w close to 0, never NaN."""
    rng = np.random.default_rng(2)
    J = rng.normal(size=(6, 7))
    J[5] = J[4]
    w = rd.manipulability(J)
    assert np.isfinite(w) and w < 1e-6


def test_cm_to_si_conversion_matches_rescaled_jacobian():
    """damping_cm_to_si gives (0.02, 0.057), and w of a J with linear rows in cm is 1e6 times w in m."""
    w0, k0 = rd.damping_cm_to_si(rd.THESIS_W0_CM, rd.THESIS_K0_CM)
    assert (w0, k0) == pytest.approx((0.02, 0.057))
    params = rd.RedundancyParams()
    assert params.w0 == pytest.approx(0.02) and params.k0 == pytest.approx(0.057)
    rng = np.random.default_rng(3)
    J_m = rng.normal(size=(6, 7))
    J_cm = np.diag([100.0, 100.0, 100.0, 1.0, 1.0, 1.0]) @ J_m
    assert rd.manipulability(J_cm) == pytest.approx(1e6 * rd.manipulability(J_m), rel=1e-9)


def test_sr_damping_values_and_continuity_at_threshold():
    """k = k0 at w = 0, k0 (1 - w/w0)^2 below w0, 0 at and above w0, continuous at w0."""
    assert rd.sr_damping(0.0, 0.02, 0.057) == pytest.approx(0.057)
    assert rd.sr_damping(0.01, 0.02, 0.057) == pytest.approx(0.057 * 0.25)
    assert rd.sr_damping(0.02, 0.02, 0.057) == 0.0
    assert rd.sr_damping(1.0, 0.02, 0.057) == 0.0
    below = rd.sr_damping(0.02 * (1 - 1e-9), 0.02, 0.057)
    assert 0.0 < below < 1e-18


@pytest.mark.parametrize(
    "w, w0, k0", [(0.1, 0.0, 1.0), (0.1, -1.0, 1.0), (0.1, 1.0, -1.0), (0.1, np.nan, 1.0), (0.1, 1.0, np.inf)]
)
def test_sr_damping_rejects_bad_parameters(w, w0, k0):
    """w0 <= 0, k0 < 0 or non-finite parameters raise ConfigurationError."""
    with pytest.raises(ConfigurationError):
        rd.sr_damping(w, w0, k0)


def test_sr_damping_rejects_nan_manipulability():
    """A NaN manipulability raises CommandError instead of giving a NaN damping."""
    with pytest.raises(CommandError):
        rd.sr_damping(np.nan, 0.02, 0.057)


def test_redundancy_params_validation():
    """RedundancyParams rejects w0 <= 0, negative or non-finite fields, with the field's name."""
    with pytest.raises(ConfigurationError, match="w0"):
        rd.RedundancyParams(w0=0.0)
    with pytest.raises(ConfigurationError, match="band"):
        rd.RedundancyParams(band=-0.1)
    with pytest.raises(ConfigurationError, match="k0"):
        rd.RedundancyParams(k0=np.nan)
    with pytest.raises(ConfigurationError, match="safety_allow_return"):
        rd.RedundancyParams(safety_allow_return=1)


# --------------------------------------------------------------------------- SR inverse


@FAST
@given(arrays(float, (6, 7), elements=finite))
def test_sr_inverse_at_zero_damping_is_pseudoinverse(J):
    """k = 0 gives np.linalg.pinv(J, rcond=PINV_RCOND), for full-rank and singular J alike."""
    np.testing.assert_allclose(
        rd.sr_inverse(J, 0.0),
        np.linalg.pinv(J, rcond=rd.PINV_RCOND),
        atol=1e-8 * max(1.0, np.abs(np.linalg.pinv(J, rcond=rd.PINV_RCOND)).max()),
    )


def test_sr_inverse_of_singular_matrix_is_finite_pseudoinverse():
    """A rank-4 J at k = 0 gives the finite Moore-Penrose pseudoinverse (the SVD fallback)."""
    rng = np.random.default_rng(4)
    J = rng.normal(size=(6, 4)) @ rng.normal(size=(4, 7))
    P = rd.sr_inverse(J, 0.0)
    assert np.isfinite(P).all()
    np.testing.assert_allclose(P, np.linalg.pinv(J, rcond=rd.PINV_RCOND), atol=1e-10)
    np.testing.assert_allclose(J @ P @ J, J, atol=1e-10)  # a Moore-Penrose condition


def test_sr_inverse_equals_pinv_when_w_above_threshold():
    """For w >= w0 the damping is 0 and the SR inverse is the pseudoinverse J^T (J J^T)^-1 (3.16)."""
    rng = np.random.default_rng(5)
    J = rng.normal(size=(6, 7))
    params = rd.RedundancyParams()
    w = rd.manipulability(J)
    assert w >= params.w0
    k = rd.sr_damping(w, params.w0, params.k0)
    assert k == 0.0
    np.testing.assert_allclose(rd.sr_inverse(J, k), J.T @ np.linalg.inv(J @ J.T), rtol=1e-9, atol=1e-12)


@FAST
@given(jacobians(), arrays(float, 6, elements=finite), st.floats(1e-6, 10.0))
def test_sr_inverse_is_damped_least_squares_and_bounded(J, x, k):
    """J^*(k) x solves min |J qd - x|^2 + k |qd|^2, and |J^* x| <= |x| / (2 sqrt(k))."""
    qd = rd.sr_inverse(J, k) @ x
    assert np.isfinite(qd).all()
    np.testing.assert_allclose(qd, damped_least_squares(J, k, x), atol=1e-7 * (1 + np.linalg.norm(x) / k))
    assert np.linalg.norm(qd) <= np.linalg.norm(x) / (2 * np.sqrt(k)) * (1 + 1e-9) + 1e-12


def test_damping_bounds_rates_near_singularity():
    """Near a singularity the damped rates stay bounded while the pseudoinverse rates blow up."""
    rng = np.random.default_rng(6)
    U, _, Vt = np.linalg.svd(rng.normal(size=(6, 7)))
    s = np.array([1.0, 0.8, 0.6, 0.5, 0.3, 1e-7])
    J = U @ np.hstack([np.diag(s), np.zeros((6, 1))]) @ Vt
    x = U[:, 5]  # the nearly lost direction
    params = rd.RedundancyParams()
    k = rd.sr_damping(rd.manipulability(J), params.w0, params.k0)
    assert k == pytest.approx(params.k0, rel=1e-4)
    assert np.linalg.norm(rd.sr_inverse(J, 0.0) @ x) == pytest.approx(1e7, rel=1e-5)
    assert np.linalg.norm(rd.sr_inverse(J, k) @ x) <= 1.0 / (2 * np.sqrt(k))


@pytest.mark.parametrize("k", [0.0, 1e-300, 5e-324])
def test_sr_inverse_of_tiny_jacobian_is_finite(k):
    """A J of subnormal entries (and subnormal k) gives a finite inverse: such directions count as zero."""
    J = np.full((6, 7), 5e-324)
    assert np.isfinite(rd.sr_inverse(J, k)).all()
    assert np.isfinite(rd.wln_sr_inverse(J, np.ones(7), k)).all()


def test_sr_inverse_rejects_bad_input():
    """Negative or NaN damping raise ConfigurationError; a NaN in J raises CommandError."""
    J = np.eye(6, 7)
    with pytest.raises(ConfigurationError):
        rd.sr_inverse(J, -1.0)
    with pytest.raises(ConfigurationError):
        rd.sr_inverse(J, np.nan)
    J[0, 0] = np.nan
    with pytest.raises(CommandError):
        rd.sr_inverse(J, 0.1)


# --------------------------------------------------------------------------- weighted least norm


@FAST
@given(jacobians(), st.floats(0.0, 1.0))
def test_wln_with_unit_weights_equals_unweighted(J, k):
    """All weights 1 give exactly the unweighted SR inverse."""
    np.testing.assert_allclose(rd.wln_sr_inverse(J, np.ones(7), k), rd.sr_inverse(J, k), rtol=0, atol=0)


@FAST
@given(
    arrays(float, (6, 7), elements=st.floats(-1.0, 1.0)).filter(
        lambda J: np.linalg.svd(J, compute_uv=False)[-1] > 0.05
    ),
    arrays(float, 7, elements=st.floats(1.0, 1e3)),
    arrays(float, 6, elements=finite),
)
def test_wln_matches_closed_form_and_tracks_twist(J, weights, x):
    """With finite weights and k = 0 the result is W^-1 J^T (J W^-1 J^T)^-1 x (3.27) and J qdot = x."""
    Winv = np.diag(1.0 / weights)
    expected = Winv @ J.T @ np.linalg.solve(J @ Winv @ J.T, x)
    qd = rd.wln_sr_inverse(J, weights, 0.0) @ x
    np.testing.assert_allclose(qd, expected, rtol=1e-6, atol=1e-9 * (1 + np.abs(expected).max()))
    np.testing.assert_allclose(J @ qd, x, atol=1e-7 * (1 + np.abs(x).max()))


@FAST
@given(jacobians(), st.sets(st.integers(0, 6), max_size=7), st.floats(0.0, 1.0), arrays(float, 6, elements=finite))
def test_wln_frozen_joints_have_exactly_zero_rate(J, frozen, k, x):
    """An infinite weight gives its joint exactly zero rate; with all frozen the inverse is zero (7x6)."""
    weights = np.ones(7)
    weights[list(frozen)] = np.inf
    P = rd.wln_sr_inverse(J, weights, k)
    assert P.shape == (7, 6) and np.isfinite(P).all()
    for joint in frozen:
        assert np.all(P[joint] == 0.0)
    if len(frozen) == 7:
        assert np.all(P == 0.0)
    qd = P @ x
    assert np.isfinite(qd).all() and all(qd[j] == 0.0 for j in frozen)


def test_wln_singular_free_columns_give_least_squares_over_free_joints():
    """With k = 0 and free columns not spanning the rows, the rates are the least-squares fit over them."""
    rng = np.random.default_rng(7)
    J = rng.normal(size=(6, 7))
    weights = np.array([np.inf, 2.0, np.inf, 1.0, np.inf, 5.0, np.inf])  # three free columns for six rows
    x = rng.normal(size=6)
    qd = rd.wln_sr_inverse(J, weights, 0.0) @ x
    free = np.isfinite(weights)
    scale = 1.0 / np.sqrt(weights[free])
    reference = scale * np.linalg.lstsq(J[:, free] * scale, x, rcond=None)[0]
    np.testing.assert_allclose(qd[free], reference, rtol=1e-10)
    assert np.all(qd[~free] == 0.0)
    # It is the least-squares fit: the residual is orthogonal to every free column.
    np.testing.assert_allclose(J[:, free].T @ (J @ qd - x), 0.0, atol=1e-10)


def test_wln_rejects_bad_weights():
    """Zero, negative, NaN or wrongly shaped weights raise ConfigurationError."""
    J = np.eye(6, 7)
    for weights in ([0.0] * 7, [-1.0] + [1.0] * 6, [np.nan] + [1.0] * 6, [1.0] * 6):
        with pytest.raises(ConfigurationError, match="weights"):
            rd.wln_sr_inverse(J, weights, 0.0)


# --------------------------------------------------------------------------- joint-limit gradient (3.29)


def _criterion(q, lo, hi):
    """Chan and Dubey's H for one joint."""
    return (hi - lo) ** 2 / (4 * (hi - q) * (q - lo))


def test_gradient_zero_at_mid_range_unlike_the_printed_formula():
    """dH/dq is 0 at mid-range (the thesis's claim); the printed (q - q_max - q_min) factor is not."""
    mid = (LO + HI) / 2  # rounded: 2 mid - q_max - q_min may be one ulp off zero
    np.testing.assert_allclose(rd.joint_limit_gradient(mid, LO, HI), 0.0, atol=1e-14)
    assert rd.joint_limit_gradient([0.5], [-1.0], [2.0])[0] == 0.0  # an exactly representable mid
    printed = (HI - LO) ** 2 * (mid - HI - LO) / (4 * (HI - mid) ** 2 * (mid - LO) ** 2)
    asymmetric = np.abs(HI + LO) > 1e-3  # joints whose range is not centred on 0
    assert np.all(np.abs(printed[asymmetric]) > 1e-3)


@FAST
@given(st.lists(st.floats(0.02, 0.98), min_size=7, max_size=7))
def test_gradient_matches_finite_differences_and_2q_formula(fractions):
    """Inside the range dH/dq equals a central difference of H and the literal 2q formula."""
    q = LO + np.array(fractions) * (HI - LO)
    g = rd.joint_limit_gradient(q, LO, HI)
    h = 1e-6
    fd = (_criterion(q + h, LO, HI) - _criterion(q - h, LO, HI)) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6)
    literal = (HI - LO) ** 2 * (2 * q - HI - LO) / (4 * (HI - q) ** 2 * (q - LO) ** 2)
    np.testing.assert_allclose(g, literal, rtol=1e-12, atol=1e-15)


def test_gradient_infinite_on_and_past_limits():
    """On or past the upper limit dH/dq is +inf, on or past the lower limit -inf; never NaN."""
    np.testing.assert_array_equal(rd.joint_limit_gradient(HI, LO, HI), np.inf)
    np.testing.assert_array_equal(rd.joint_limit_gradient(HI + 0.5, LO, HI), np.inf)
    np.testing.assert_array_equal(rd.joint_limit_gradient(LO, LO, HI), -np.inf)
    np.testing.assert_array_equal(rd.joint_limit_gradient(LO - 1e3, LO, HI), -np.inf)
    weights = rd.chan_dubey_weights(np.nextafter(HI, 0.0), LO, HI)  # one ulp inside
    assert not np.isnan(weights).any() and np.all(weights > 1e10)


@FAST
@given(arrays(float, 7, elements=st.floats(-1e6, 1e6)))
def test_gradient_never_nan(q):
    """For any finite q the gradient is a number or +-inf with the sign of q - mid."""
    g = rd.joint_limit_gradient(q, LO, HI)
    assert not np.isnan(g).any()
    clear = np.abs(2 * q - HI - LO) > 1e-12  # away from mid-range, where rounding may flip the sign
    assert np.all(np.sign(g[clear]) == np.sign(2 * q - HI - LO)[clear])


def test_chan_dubey_weights_are_one_plus_abs_gradient():
    """W_ii = 1 + |dH/dq_i| (3.28): 1 at mid-range, larger towards each limit."""
    mid = (LO + HI) / 2
    np.testing.assert_allclose(rd.chan_dubey_weights(mid, LO, HI), 1.0, rtol=1e-14)
    q = mid + 0.4 * (HI - LO)
    expected = 1 + np.abs(rd.joint_limit_gradient(q, LO, HI))
    np.testing.assert_allclose(rd.chan_dubey_weights(q, LO, HI), expected)


def test_gradient_rejects_bad_limits():
    """Limits with q_min >= q_max, NaN or inf raise ConfigurationError; NaN q raises CommandError."""
    with pytest.raises(ConfigurationError):
        rd.joint_limit_gradient([0.0], [1.0], [0.0])
    with pytest.raises(ConfigurationError):
        rd.joint_limit_gradient([0.0], [-np.inf], [1.0])
    with pytest.raises(CommandError):
        rd.joint_limit_gradient([np.nan], [-1.0], [1.0])


# --------------------------------------------------------------------------- original conditions (3.6.2)

ONE_LO, ONE_HI = np.array([-1.0]), np.array([1.0])


@pytest.mark.parametrize(
    "q, q_prev, code, weight",
    [
        (0.8, 0.7, 1, "criterion"),  # inside, towards the upper limit
        (-0.8, -0.7, 1, "criterion"),  # inside, towards the lower limit
        (0.7, 0.8, 2, 1.0),  # inside, away from the limit
        (-0.2, 0.3, 2, 1.0),  # crossed mid-range, now nearer the middle
        (1.2, 1.1, 3, np.inf),  # outside, further out
        (1.0, 0.9, 3, np.inf),  # on the limit counts as outside
        (1.1, 1.2, 4, 1.0),  # outside, coming back
        (-1.1, -1.2, 4, 1.0),
        (0.5, 0.5, 1, "criterion"),  # no motion: penalised (Chan and Dubey's >=)
        (1.0, 1.0, 3, np.inf),  # resting on the limit: frozen (the thesis's test-3 lock)
    ],
)
def test_original_conditions_hand_built(q, q_prev, code, weight):
    """Alqasemi's four conditions give the expected code and weight on hand-built cases."""
    weights, codes = rd.original_condition_weights([q], [q_prev], ONE_LO, ONE_HI)
    assert codes[0] == code
    expected = 1 + abs(rd.joint_limit_gradient([q], ONE_LO, ONE_HI)[0]) if weight == "criterion" else weight
    assert weights[0] == expected


# --------------------------------------------------------------------------- new conditions (3.6.2.2)


@pytest.mark.parametrize(
    "q, q_fore, code, weight",
    [
        (0.5, 0.6, 1, "criterion"),  # both inside, forecast nearer the upper limit
        (-0.5, -0.6, 1, "criterion"),
        (0.6, 0.5, 2, 1.0),  # forecast nearer mid-range
        (1.0, 0.99, 2, 1.0),  # leaving the limit inwards
        (1.3, 1.2, 2, 1.0),  # past the limit, coming back: 2 wins over 3
        (0.99, 1.0, 3, np.inf),  # forecast on the limit
        (0.99, 1.2, 3, np.inf),  # forecast past the limit
        (1.2, 1.3, 3, np.inf),  # past and going further
        (0.5, 0.5, 4, "criterion"),  # no motion, far from the limit
        (0.98, 0.98, 4, "criterion"),  # no motion, just outside the 0.01 band
        (0.995, 0.995, 5, np.inf),  # no motion inside the band
        (-0.995, -0.995, 5, np.inf),
        (1.0, 1.0, 3, np.inf),  # no motion on the limit: forecast on the limit
        (-0.2, 0.2, 0, "criterion"),  # mirrored about mid-range: no condition applies
    ],
)
def test_forecast_conditions_hand_built(q, q_fore, code, weight):
    """The five new conditions give the expected code and weight (criterion at q_fore) on hand-built cases."""
    weights, codes = rd.forecast_condition_weights([q], [q_fore], ONE_LO, ONE_HI, band=0.01, equal_eps=1e-9)
    assert codes[0] == code
    criterion = 1 + abs(rd.joint_limit_gradient([q_fore], ONE_LO, ONE_HI)[0])
    expected = criterion if weight == "criterion" else weight
    assert weights[0] == expected


def test_forecast_conditions_equal_tolerance():
    """A forecast within equal_eps of q counts as no motion (4/5); just beyond it, as motion."""
    _, codes = rd.forecast_condition_weights(
        [0.995, 0.995], [0.995 + 5e-10, 0.995 - 2e-9], [-1.0, -1.0], [1.0, 1.0], band=0.01, equal_eps=1e-9
    )
    np.testing.assert_array_equal(codes, [5, 2])


def test_forecast_conditions_criterion_uses_forecast_angle():
    """Conditions 1 and 4 weight with dH/dq at q_fore, not at q."""
    weights, _ = rd.forecast_condition_weights([0.5], [0.9], ONE_LO, ONE_HI)
    assert weights[0] == 1 + abs(rd.joint_limit_gradient([0.9], ONE_LO, ONE_HI)[0])
    assert weights[0] != 1 + abs(rd.joint_limit_gradient([0.5], ONE_LO, ONE_HI)[0])


def test_forecast_conditions_reject_bad_band():
    """A negative or NaN band raises ConfigurationError naming it."""
    with pytest.raises(ConfigurationError, match="band"):
        rd.forecast_condition_weights([0.0], [0.0], ONE_LO, ONE_HI, band=-1.0)
    with pytest.raises(ConfigurationError, match="band"):
        rd.forecast_condition_weights([0.0], [0.0], ONE_LO, ONE_HI, band=np.nan)


# --------------------------------------------------------------------------- forecast step and safety


def test_forecast_step_is_unweighted_sr_step():
    """q_fore = q + J^*(q) twist dt with the unweighted SR inverse."""
    rng = np.random.default_rng(8)
    J, twist, q = rng.normal(size=(6, 7)), rng.normal(size=6), rng.normal(size=7)
    np.testing.assert_allclose(
        rd.forecast_step(J, twist, q, 0.01, 0.05), q + damped_least_squares(J, 0.05, twist) * 0.01, rtol=1e-10
    )
    with pytest.raises(ConfigurationError, match="dt"):
        rd.forecast_step(J, twist, q, 0.0, 0.05)
    with pytest.raises(CommandError, match="twist"):
        rd.forecast_step(J, np.full(6, np.nan), q, 0.01, 0.05)


def test_safety_literal_and_allow_return():
    """Past a limit: literal 3.40 zeroes any rate; allow_return zeroes only motion further out."""
    q = np.array([1.1, 1.1, -1.1, -1.1, 1.0, 0.0])
    qdot = np.array([0.5, -0.5, -0.5, 0.5, 0.5, 0.5])
    lo, hi, vmax = np.full(6, -1.0), np.full(6, 1.0), np.full(6, 2.0)
    literal = rd.apply_safety(q, qdot, lo, hi, vmax, allow_return=False)
    np.testing.assert_array_equal(literal, [0.0, 0.0, 0.0, 0.0, 0.5, 0.5])  # on the limit is not past it
    returning = rd.apply_safety(q, qdot, lo, hi, vmax, allow_return=True)
    np.testing.assert_array_equal(returning, [0.0, -0.5, 0.0, 0.5, 0.5, 0.5])


def test_safety_clamps_to_signed_velocity_limit():
    """|qdot| >= qdot_max becomes sign(qdot) qdot_max (3.41); smaller rates pass unchanged."""
    qdot = np.array([3.0, -3.0, 1.5, -0.2])
    out = rd.apply_safety(np.zeros(4), qdot, np.full(4, -1.0), np.full(4, 1.0), np.full(4, 1.5))
    np.testing.assert_array_equal(out, [1.5, -1.5, 1.5, -0.2])


@FAST
@given(arrays(float, 7, elements=st.floats(-5.0, 5.0)), arrays(float, 7, elements=st.floats(-1e6, 1e6)), st.booleans())
def test_safety_output_within_velocity_limits(q, qdot, allow_return):
    """Safety-clamped rates are within the velocity limits, and zero where moving further past a limit."""
    out = rd.apply_safety(q, qdot, LO, HI, LIMITS.velocity, allow_return)
    assert np.all(np.abs(out) <= LIMITS.velocity)
    assert np.all(out[(q > HI) & (qdot > 0)] == 0.0) and np.all(out[(q < LO) & (qdot < 0)] == 0.0)


def test_safety_rejects_bad_speed_limits():
    """Non-positive speed limits raise ConfigurationError naming qdot_max."""
    with pytest.raises(ConfigurationError, match="qdot_max"):
        rd.apply_safety(np.zeros(7), np.zeros(7), LO, HI, np.zeros(7))


# --------------------------------------------------------------------------- resolve_rates

TWO_LINK_LIMITS = ArmLimits(
    lower=np.radians([-170.0, -170.0]),
    upper=np.radians([170.0, 170.0]),
    velocity=np.array([10.0, 10.0]),
    effort=np.array([1.0, 1.0]),
)


def test_resolve_rates_two_link_pinv():
    """The two-link example through resolve_rates (w >= w0: no damping) gives J^-1 v."""
    J, v = two_link(), np.array([10.0, 30.0])
    q = np.radians([30.0, -45.0])
    sol = rd.resolve_rates(J, v, q, q, 0.01, TWO_LINK_LIMITS, "pinv")
    assert sol.k == 0.0 and sol.w == pytest.approx(abs(np.linalg.det(J)))
    np.testing.assert_allclose(np.degrees(sol.qdot), [-15.3524, 207.0678], atol=5e-5)
    np.testing.assert_allclose(sol.q_fore, q + sol.qdot * 0.01)


def test_resolve_rates_forecast_identical_to_pinv():
    """The "forecast" method (no weights) gives the same rates as "pinv", as the thesis observes (4.4.1)."""
    rng = np.random.default_rng(9)
    J, twist = rng.normal(size=(6, 7)), rng.normal(size=6)
    q = (LO + HI) / 2 + 0.3
    a = rd.resolve_rates(J, twist, q, q, 0.01, LIMITS, "pinv")
    b = rd.resolve_rates(J, twist, q, q, 0.01, LIMITS, "forecast")
    np.testing.assert_array_equal(a.qdot, b.qdot)
    np.testing.assert_array_equal(b.weights, 1.0)


def test_resolve_rates_weighted_methods_with_unit_weights_equal_pinv():
    """With limits centred on q every Chan-Dubey weight is exactly 1, and "wln" equals "pinv"."""
    rng = np.random.default_rng(10)
    J, twist = rng.normal(size=(6, 7)), rng.normal(size=6)
    limits = ArmLimits(lower=np.full(7, -2.0), upper=np.full(7, 2.0), velocity=LIMITS.velocity, effort=LIMITS.effort)
    mid = np.zeros(7)
    a = rd.resolve_rates(J, twist, mid, mid, 0.01, limits, "wln")
    np.testing.assert_array_equal(a.weights, 1.0)
    np.testing.assert_array_equal(a.qdot, rd.resolve_rates(J, twist, mid, mid, 0.01, limits, "pinv").qdot)


def test_resolve_rates_wln_original_locks_joint_resting_on_limit():
    """wln_original with q == q_prev on a limit freezes that joint (the thesis's test 3)."""
    rng = np.random.default_rng(11)
    J, twist = rng.normal(size=(6, 7)), rng.normal(size=6)
    q = (LO + HI) / 2
    q[4] = LO[4]
    sol = rd.resolve_rates(J, twist, q, q, 0.01, LIMITS, "wln_original")
    assert sol.conditions[4] == 3 and sol.weights[4] == np.inf and sol.qdot[4] == 0.0


def test_resolve_rates_forecast_new_releases_joint_on_limit_moving_inwards():
    """forecast_new lets a joint on its limit move back in when the forecast points inwards (condition 2)."""
    rng = np.random.default_rng(12)
    J = rng.normal(size=(6, 7))
    q = (LO + HI) / 2
    q[4] = LO[4]
    qdot_wanted = np.zeros(7)
    qdot_wanted[4] = 0.5  # inwards
    twist = J @ qdot_wanted
    sol = rd.resolve_rates(J, twist, q, q, 0.01, LIMITS, "forecast_new")
    assert sol.conditions[4] == 2 and sol.weights[4] == 1.0 and sol.qdot[4] > 0.0


def test_resolve_rates_forecast_new_freezes_joint_about_to_cross():
    """forecast_new freezes a joint whose forecast crosses its limit (condition 3): exactly zero rate."""
    rng = np.random.default_rng(13)
    J = rng.normal(size=(6, 7))
    q = (LO + HI) / 2
    q[4] = LO[4] + 1e-3
    qdot_wanted = np.zeros(7)
    qdot_wanted[4] = -1.0  # outwards, 1e-2 rad in one step
    sol = rd.resolve_rates(J, J @ qdot_wanted, q, q, 0.01, LIMITS, "forecast_new")
    assert sol.conditions[4] == 3 and sol.qdot[4] == 0.0
    assert sol.q_fore[4] < LO[4]


def test_registry_methods_and_their_rules():
    """Each registry method is declared once with its own rules (pinv and forecast are the thesis's one
    identical pair); resolve_rates takes exactly the compiled ones; unknown names fail listing the choices."""
    names = [m.name for m in REGISTRY]
    assert len(names) == len(set(names))
    compiled = [m for m in REGISTRY if m.compiled]
    assert COMPILED_METHODS == tuple(m.name for m in compiled)
    rules = {}
    for m in compiled:
        rules.setdefault(m.kernel_codes, []).append(m.name)
    assert [group for group in rules.values() if len(group) > 1] == [["pinv", "forecast"]]
    with pytest.raises(ConfigurationError, match="no compiled form"):
        planner_method("drake_qp", names).kernel_codes
    with pytest.raises(ConfigurationError, match=r"method must be one of \('pinv'.*forecast_new_safety_resolve'\)"):
        rd.resolve_rates(np.eye(6, 7), np.zeros(6), (LO + HI) / 2, (LO + HI) / 2, 0.01, LIMITS, "drake_qp")


@FAST
@given(
    st.lists(st.floats(0.0, 1.0), min_size=7, max_size=7),
    st.lists(st.floats(-1.0, 1.0), min_size=6, max_size=6),
    st.floats(0.1, 20.0),
    st.booleans(),
)
def test_safety_resolve_never_crosses(fractions, twist_dir, gain, allow_return):
    """From inside the limits a forecast_new_safety_resolve step never ends past a limit or over a speed limit."""
    kinematics = pytest.importorskip("drake_baxter.numerics.kinematics")
    q = LO + np.array(fractions) * (HI - LO)
    J = kinematics.BaxterArm("right").jacobian(q)
    params = rd.RedundancyParams(safety_allow_return=allow_return)
    sol = rd.resolve_rates(J, gain * np.array(twist_dir), q, q, 0.01, LIMITS, "forecast_new_safety_resolve", params)
    q_next = q + sol.qdot * 0.01
    assert np.all(q_next >= LO - 1e-12) and np.all(q_next <= HI + 1e-12)
    assert np.all(np.abs(sol.qdot) <= LIMITS.velocity * (1 + 1e-12))
    assert np.all(sol.qdot[np.isinf(sol.weights)] == 0.0)


def test_resolve_rates_rejects_bad_input():
    """Bad method, shapes or dt raise ConfigurationError; a non-finite twist or q raises CommandError."""
    J, q = np.eye(6, 7), (LO + HI) / 2
    with pytest.raises(ConfigurationError, match="method"):
        rd.resolve_rates(J, np.zeros(6), q, q, 0.01, LIMITS, "magic")
    with pytest.raises(ConfigurationError, match="twist"):
        rd.resolve_rates(J, np.zeros(5), q, q, 0.01, LIMITS)
    with pytest.raises(ConfigurationError, match="q"):
        rd.resolve_rates(J, np.zeros(6), q[:6], q, 0.01, LIMITS)
    with pytest.raises(ConfigurationError, match="dt"):
        rd.resolve_rates(J, np.zeros(6), q, q, -0.01, LIMITS)
    with pytest.raises(CommandError, match="twist"):
        rd.resolve_rates(J, np.array([np.inf, 0, 0, 0, 0, 0]), q, q, 0.01, LIMITS)
    bad_q = q.copy()
    bad_q[0] = np.nan
    with pytest.raises(CommandError, match="q"):
        rd.resolve_rates(J, np.zeros(6), bad_q, q, 0.01, LIMITS)


@FAST
@given(
    jacobians(),
    arrays(float, 6, elements=finite),
    st.sampled_from(COMPILED_METHODS),
    arrays(float, 7, elements=st.floats(-4.0, 4.0)),
)
def test_every_method_finite_on_random_jacobians(J, twist, method, q):
    """Every method gives finite rates, weights >= 1 or inf, and zero rate for frozen joints, any finite J."""
    sol = rd.resolve_rates(J, twist, q, q, 0.005, LIMITS, method)
    assert np.isfinite(sol.qdot).all() and np.isfinite(sol.q_fore).all()
    assert np.isfinite(sol.w) and np.isfinite(sol.k)
    assert np.all(sol.weights >= 1.0)
    assert np.all(sol.qdot[np.isinf(sol.weights)] == 0.0)


# --------------------------------------------------------------------------- on Baxter's arm


def _baxter_q(data, where):
    """A right-arm configuration inside, on, near or past the limits."""
    fractions = np.array(data.draw(st.lists(st.floats(0.0, 1.0), min_size=7, max_size=7)))
    q = LO + fractions * (HI - LO)
    joints = data.draw(st.sets(st.integers(0, 6), min_size=1, max_size=3))
    upper = data.draw(st.booleans())
    for j in joints:
        limit = HI[j] if upper else LO[j]
        inward = -1.0 if upper else 1.0
        offset = {"inside": 0.0, "on": 0.0, "near": 1e-4, "past": -0.05}[where]
        if where != "inside":
            q[j] = limit + inward * offset
    return q


@FAST
@given(st.data(), st.sampled_from(COMPILED_METHODS), st.sampled_from(["inside", "on", "near", "past"]))
def test_baxter_every_method_finite_near_limits(data, method, where):
    """On Baxter every method is finite with q inside, on, near or past limits; frozen joints get 0."""
    kinematics = pytest.importorskip("drake_baxter.numerics.kinematics")
    arm = kinematics.BaxterArm("right")
    q = _baxter_q(data, where)
    twist = np.array(data.draw(st.lists(st.floats(-0.5, 0.5), min_size=6, max_size=6)))
    sol = rd.resolve_rates(arm.jacobian(q), twist, q, q, 0.005, LIMITS, method)
    assert np.isfinite(sol.qdot).all() and np.isfinite(sol.q_fore).all()
    assert np.all(sol.qdot[np.isinf(sol.weights)] == 0.0)
    if planner_method(method).post_filter != "none":
        assert np.all(np.abs(sol.qdot) <= LIMITS.velocity)


@FAST
@given(st.data())
def test_baxter_wln_tracks_twist_when_free_columns_full_rank(data):
    """On Baxter with Chan-Dubey weights (some frozen), J qdot = twist when J W^-1/2 has full row rank."""
    kinematics = pytest.importorskip("drake_baxter.numerics.kinematics")
    arm = kinematics.BaxterArm("right")
    q = _baxter_q(data, data.draw(st.sampled_from(["inside", "on"])))
    J = arm.jacobian(q)
    twist = np.array(data.draw(st.lists(st.floats(-0.2, 0.2), min_size=6, max_size=6)))
    weights = rd.chan_dubey_weights(q, LO, HI)
    free = np.isfinite(weights)
    qd = rd.wln_sr_inverse(J, weights, 0.0) @ twist
    assert np.all(qd[~free] == 0.0)
    weighted_s = np.linalg.svd(J / np.sqrt(weights), compute_uv=False)  # huge weights count as frozen
    if weighted_s[-1] > 1e-4 * weighted_s[0]:
        np.testing.assert_allclose(J @ qd, twist, atol=1e-9)


@FAST
@given(st.data())
def test_baxter_unit_weights_equal_unweighted(data):
    """On Baxter, wln_sr_inverse with all weights 1 equals sr_inverse at the resolved damping."""
    kinematics = pytest.importorskip("drake_baxter.numerics.kinematics")
    arm = kinematics.BaxterArm("right")
    q = _baxter_q(data, "inside")
    J = arm.jacobian(q)
    params = rd.RedundancyParams()
    k = rd.sr_damping(rd.manipulability(J), params.w0, params.k0)
    np.testing.assert_array_equal(rd.wln_sr_inverse(J, np.ones(7), k), rd.sr_inverse(J, k))


@pytest.mark.parametrize("method", ["forecast_new_safety", "forecast_new_safety_resolve"])
def test_baxter_safety_takes_joint_back_from_past_limit(method):
    """Integrating a safety method from w0 past its limit, a twist asking w0 inwards brings it back."""
    kinematics = pytest.importorskip("drake_baxter.numerics.kinematics")
    arm = kinematics.BaxterArm("right")
    q = np.array([0.2, -0.5, 0.3, 1.2, LO[4] - 0.01, 0.6, 0.1])
    qdot_wanted = np.zeros(7)
    qdot_wanted[4] = 0.5
    dt = 0.005
    for _ in range(20):
        J = arm.jacobian(q)
        sol = rd.resolve_rates(J, J @ qdot_wanted, q, q, dt, LIMITS, method)
        q = q + sol.qdot * dt
    assert q[4] > LO[4]


def test_safety_resolve_literal_freezes_a_joint_past_its_limit():
    """With safety_allow_return=False (eq. 3.40 read literally) the re-solve freezes a joint past its limit,
    even one asked to move back in; the other joints still move."""
    kinematics = pytest.importorskip("drake_baxter.numerics.kinematics")
    q = np.array([0.2, -0.5, 0.3, 1.2, LO[4] - 0.01, 0.6, 0.1])
    J = kinematics.BaxterArm("right").jacobian(q)
    qdot_wanted = np.array([0.1, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0])
    literal = rd.RedundancyParams(safety_allow_return=False)
    sol = rd.resolve_rates(J, J @ qdot_wanted, q, q, 0.005, LIMITS, "forecast_new_safety_resolve", literal)
    assert sol.qdot[4] == 0.0 and np.isinf(sol.weights[4]) and np.abs(sol.qdot).max() > 0.0
    back = rd.resolve_rates(J, J @ qdot_wanted, q, q, 0.005, LIMITS, "forecast_new_safety_resolve")
    assert back.qdot[4] > 0.0


def test_rate_resolver_equals_resolve_rates():
    """RateResolver (checks once) gives exactly resolve_rates' solution for every method."""
    from drake_baxter.numerics.kinematics import BaxterArm
    from drake_baxter.numerics.redundancy import RateResolver, resolve_rates
    from drake_baxter.robot.baxter_spec import arm_limits

    limits = arm_limits()
    rng = np.random.default_rng(11)
    arm = BaxterArm("right")
    for method in COMPILED_METHODS:
        resolver = RateResolver(limits, method)
        for _ in range(20):
            q = rng.uniform(limits.lower, limits.upper)
            q_prev = q + rng.normal(scale=0.01, size=7)
            J = arm.jacobian(q)
            twist = rng.normal(size=6)
            a = resolve_rates(J, twist, q, q_prev, 0.01, limits, method)
            b = resolver(J, twist, q, q_prev, 0.01)
            np.testing.assert_array_equal(a.qdot, b.qdot)
            np.testing.assert_array_equal(a.weights, b.weights)
