"""Tests of the one-joint planner/robot loop: simulator, exact lift, polynomial, Jury, boundary."""

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from drake_baxter.analysis.rate_loop_analysis import (
    FEEDFORWARD_SERVO_PEAK_GAIN,
    _servo2_flow,
    characteristic_polynomial,
    diagram_boundary_hz,
    diagram_loop_arguments,
    diagram_monodromy,
    diagram_spectral_radius,
    is_stable_jury,
    lifted_monodromy,
    own_command_small_gain,
    servo_flow,
    simulate_one_joint,
    slow_planner_polynomial,
    spectral_radius,
    stability_boundary,
)
from drake_baxter.errors import ConfigurationError

TAU = 0.05  # Baxter-like servo lag [s]
GRID_HAPTIC = (50, 100, 250, 500, 1000, 2000)  # [Hz]
GRID_ROBOT = (10, 30, 100, 300, 1000)  # [Hz]
GRID_DELAY = (0.0, 0.01, 0.05, 0.2)  # [s]


def _d1_closed_form(a):
    """K bound for one robot period of delay (cubic Jury condition)."""
    return (math.sqrt((1 - a) ** 2 + 4) - (1 + a)) / (2 * (1 - a))


# --- Jury's test -------------------------------------------------------------------


@settings(max_examples=300, deadline=None)
@given(st.lists(st.floats(-2.0, 2.0), min_size=2, max_size=10))
def test_jury_matches_numpy_roots(coeffs):
    """Jury's table says stable exactly when every numpy root has modulus < 1."""
    assume(abs(coeffs[0]) > 1e-3)
    radius = np.max(np.abs(np.roots(coeffs)))
    assume(abs(radius - 1.0) > 1e-6)
    assert is_stable_jury(coeffs) == (radius < 1.0)


def test_jury_known_cases():
    """Jury on hand-made polynomials: inside, on and outside the circle, constants, scaling."""
    assert is_stable_jury(np.poly([0.5, -0.5, 0.9j, -0.9j]).real)
    assert not is_stable_jury([1.0, -1.0])  # root at 1: marginal
    assert not is_stable_jury(np.poly([0.2, 1.1]))
    assert is_stable_jury([3.0])
    assert is_stable_jury([0.0, 0.0, -2.0, 1.0])  # leading zeros dropped, root 0.5
    assert is_stable_jury([1.0, 0.0, 0.0, 0.0])  # triple root at 0


def test_jury_rejects_bad_coefficients():
    """Non-finite or all-zero coefficients raise ConfigurationError."""
    for bad in ([1.0, np.nan], [0.0, 0.0], []):
        with pytest.raises(ConfigurationError, match="coeffs"):
            is_stable_jury(bad)


# --- closed forms ------------------------------------------------------------------


@pytest.mark.parametrize("tau", [0.005, 0.05, 0.5])
@pytest.mark.parametrize("gain", [0.3, 1.0])
def test_delay_free_boundary_is_gain_times_ratio_below_one(tau, gain):
    """Without delay the naive loop is stable iff g f_h / f_r < 1, for any servo lag."""
    f_r = 100.0
    for n in (0.5, 1, 2, 3, 4, 7, 10):
        k = gain * n
        if abs(k - 1.0) < 1e-3:
            continue
        coeffs = characteristic_polynomial(n * f_r, f_r, 0.0, tau, gain)
        assert is_stable_jury(coeffs) == (k < 1.0)
    assert stability_boundary([f_r], 0.0, tau, gain)[0] == pytest.approx(f_r / gain, rel=1e-9)


@pytest.mark.parametrize("tau", [0.002, 0.02, 0.05, 1.0])
def test_one_period_delay_boundary_matches_closed_form(tau):
    """With T_d = T_r the averaged boundary is f_r [sqrt((1-a)^2+4) - (1+a)] / (2 (1-a))."""
    f_r = 100.0
    a = math.exp(-1.0 / (f_r * tau))
    expected = f_r * _d1_closed_form(a)
    assert stability_boundary([f_r], 1.0 / f_r, tau)[0] == pytest.approx(expected, rel=1e-9)
    # Jury on either side of the closed form.
    poly = lambda k: np.polyadd(np.polymul([1, 0], np.poly([1, a])), [k * (1 - a)])  # noqa: E731
    assert is_stable_jury(poly(0.99 * _d1_closed_form(a)))
    assert not is_stable_jury(poly(1.01 * _d1_closed_form(a)))


def test_marginal_mode_frequency_at_unit_gain():
    """At f_h = f_r, g = 1, no delay, the poles sit on the circle at angle acos((1+a)/2)."""
    a = math.exp(-0.01 / TAU)
    roots = np.roots(characteristic_polynomial(100, 100, 0.0, TAU))
    roots = roots[np.abs(roots) > 1e-9]
    np.testing.assert_allclose(np.abs(roots), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.sort(np.abs(np.angle(roots))), [math.acos((1 + a) / 2)] * 2, atol=1e-12)


# --- polynomial vs exact lift ------------------------------------------------------


@pytest.mark.parametrize("fix", ["none", "own_command"])
@pytest.mark.parametrize(
    "f_h, f_r, delay", [(100, 100, 0.0), (1000, 100, 0.0), (1000, 100, 0.013), (300, 100, 0.05), (400, 200, 0.0125)]
)
def test_polynomial_roots_are_monodromy_eigenvalues(fix, f_h, f_r, delay):
    """For integer f_h/f_r the robot-period polynomial has the exact lift's nonzero poles."""
    phi, _, n_robot = lifted_monodromy(f_h, f_r, delay, TAU, 1.0, fix)
    assert n_robot == 1
    eig = np.linalg.eigvals(phi)
    roots = np.roots(characteristic_polynomial(f_h, f_r, delay, TAU, 1.0, fix))
    eig = np.sort_complex(eig[np.abs(eig) > 1e-7])
    roots = np.sort_complex(roots[np.abs(roots) > 1e-7])
    np.testing.assert_allclose(eig, roots, atol=1e-6)


def test_own_command_polynomial_needs_integer_ratio():
    """own_command with a non-integer f_h/f_r is refused by the polynomial (use the lift)."""
    with pytest.raises(ConfigurationError, match="integer"):
        characteristic_polynomial(150, 100, 0.0, TAU, 1.0, "own_command")


# --- the three wirings -------------------------------------------------------------


def test_naive_marginal_at_equal_rates_and_unstable_at_ten_times():
    """Naive wiring, tau 50 ms: marginal at f_h = f_r (g = 1), stable if g < 1, unstable at 10x."""
    assert spectral_radius(100, 100, 0.0, TAU) == pytest.approx(1.0, abs=1e-9)
    assert spectral_radius(100, 100, 0.0, TAU, gain=0.8) < 0.99
    assert spectral_radius(1000, 100, 0.0, TAU) > 1.5
    assert not is_stable_jury(characteristic_polynomial(1000, 100, 0.0, TAU))


def test_rate_match_is_stable_without_delay_and_ignores_haptic_rate():
    """rate_match: strictly stable on the grid for g < 1 at zero delay, marginal at g = 1."""
    for f_r in GRID_ROBOT:
        for gain in (0.5, 0.9):
            radii = {round(spectral_radius(f_h, f_r, 0.0, TAU, gain, "rate_match"), 12) for f_h in GRID_HAPTIC}
            assert len(radii) == 1 and radii.pop() < 1.0
        marginal = spectral_radius(500, f_r, 0.0, TAU, 1.0, "rate_match")
        assert marginal == pytest.approx(1.0, abs=1e-9)
    assert stability_boundary(GRID_ROBOT, 0.0, TAU, 1.0, "rate_match").max() == 0.0
    assert np.all(np.isinf(stability_boundary(GRID_ROBOT, 0.0, TAU, 0.5, "rate_match")))


def test_own_command_stable_over_the_grid():
    """own_command is strictly stable for every haptic rate, robot rate and delay of the grid."""
    for f_h in GRID_HAPTIC:
        assert own_command_small_gain(f_h) < 1.0
        for f_r in GRID_ROBOT:
            for delay in GRID_DELAY:
                assert spectral_radius(f_h, f_r, delay, TAU, 1.0, "own_command") < 1.0


def test_clock_offset_limits_agree():
    """A planner clock a hair after or a hair before the robot's gives the same loop (delay 0)."""
    for f_h in (100, 1000):
        t_h = 1.0 / f_h
        reference = spectral_radius(f_h, 100, 0.0, TAU)
        for offset in (1e-7, t_h - 1e-7):
            assert spectral_radius(f_h, 100, 0.0, TAU, planner_offset_s=offset) == pytest.approx(reference, rel=1e-9)


def test_exact_boundary_at_100_hz():
    """Exact boundary at f_r = 100 Hz, tau = 50 ms: 86 / 49 / 9 Hz for 0 / 10 / 100 ms delay."""
    exact = [stability_boundary([100], d, TAU, model="exact")[0] for d in (0.0, 0.01, 0.1)]
    assert exact == [86.0, 49.0, 9.0]
    assert spectral_radius(87, 100, 0.0, TAU) > 1.0 > spectral_radius(86, 100, 0.0, TAU)


# --- simulator ---------------------------------------------------------------------


def test_servo_flow_matches_fine_integration():
    """The exact servo solution agrees with a fine explicit integration of the clipped ODE."""
    for q, u, limit in ((0.0, 1.0, 1.5), (0.3, -0.4, 2.0), (0.0, 0.01, 1.5), (1.0, 0.0, np.inf)):
        dt, steps = 0.3, 3000
        h, x = dt / steps, q
        f = lambda x: np.clip((u - x) / TAU, -limit, limit)  # noqa: E731
        for _ in range(steps):  # classical Runge-Kutta
            k1 = f(x)
            k2 = f(x + h / 2 * k1)
            k3 = f(x + h / 2 * k2)
            x += h / 6 * (k1 + 2 * k2 + 2 * k3 + f(x + h * k3))
        assert servo_flow(q, u, dt, TAU, limit) == pytest.approx(x, abs=1e-6)
    assert servo_flow(0.0, 1.0, 0.1, TAU, 1.5) == pytest.approx(0.15)  # still saturated


@pytest.mark.parametrize(
    "f_h, f_r, delay, fix",
    [(1000, 100, 0.0, "none"), (87, 100, 0.0, "none"), (50, 100, 0.01, "none"), (300, 200, 0.05, "own_command")],
)
def test_linear_simulation_equals_monodromy_powers(f_h, f_r, delay, fix):
    """Without speed limit or target, the simulator at hyperperiod ends equals Phi^k x0."""
    phi, period, _ = lifted_monodromy(f_h, f_r, delay, TAU, 1.0, fix)
    periods = 6
    out = simulate_one_joint(
        f_h,
        f_r,
        delay,
        fix,
        tau=TAU,
        speed_limit=np.inf,
        target=lambda t: 0.0,
        q0=1e-3,
        duration=periods * period,
        log_rate_hz=1.0 / period,
        max_correction_rate=np.inf,
    )
    x = np.full(phi.shape[0], 1e-3)  # at rest at q0: every state component equals q0
    expected = [x[0]]
    for _ in range(periods):
        x = phi @ x
        expected.append(x[0])
    np.testing.assert_allclose(out["q"], expected, rtol=1e-9, atol=1e-15)


@pytest.mark.parametrize(
    "f_h, f_r, delay",
    [(1000, 100, 0.0), (87, 100, 0.0), (86, 100, 0.0), (50, 100, 0.0), (60, 100, 0.01), (20, 100, 0.1)],
)
def test_simulation_growth_follows_spectral_radius(f_h, f_r, delay):
    """With no speed limit, the envelope grows or decays at the rate rho predicts."""
    rho = spectral_radius(f_h, f_r, delay, TAU)
    n = int(min(2000, max(200, 14 / abs(math.log(rho)))))  # robot periods, ~1e6 change
    out = simulate_one_joint(
        f_h, f_r, delay, tau=TAU, speed_limit=np.inf, target=lambda t: 0.0, q0=1e-4, duration=n / f_r, log_rate_hz=f_r
    )
    q, w = np.abs(out["q"]), n // 5
    measured = (q[-w:].max() / q[w : 2 * w].max()) ** (1.0 / (n + 1 - 2 * w))  # per robot period
    assert (measured > 1.0) == (rho > 1.0)
    assert measured == pytest.approx(rho, rel=1e-2)


def test_speed_limit_bounds_the_unstable_loop():
    """The unstable naive loop hits the speed limit and stays bounded (a limit cycle)."""
    out = simulate_one_joint(1000, 100, 0.01, tau=TAU, speed_limit=1.5, duration=6.0)
    assert np.max(np.abs(out["qdot"])) <= 1.5 + 1e-12
    assert np.all(np.isfinite(out["q"])) and np.ptp(out["q"][3000:]) > 4 * 0.1


def test_simulation_outputs_and_sampling():
    """Logs are uniform at log_rate_hz; planner and robot ticks come at their rates."""
    out = simulate_one_joint(250, 100, 0.02, duration=1.0, log_rate_hz=500)
    np.testing.assert_allclose(np.diff(out["t"]), 1 / 500, atol=1e-12)
    assert len(out["t"]) == 501 and len(out["planner_t"]) == 251 and len(out["robot_t"]) == 101
    for key in ("q", "qdot", "u", "c", "target"):
        assert out[key].shape == out["t"].shape
    rm = simulate_one_joint(1000, 100, 0.0, "rate_match", duration=0.5)
    np.testing.assert_allclose(np.diff(rm["planner_t"]), 0.01, atol=1e-12)


@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(f_h=0.0), "f_h"),
        (dict(f_r=-1.0), "f_r"),
        (dict(f_h=np.nan), "f_h"),
        (dict(delay_s=-0.1), "delay_s"),
        (dict(fix="fast"), "fix"),
        (dict(gain=1.5), "gain"),
        (dict(tau=0.0), "tau"),
        (dict(planner_offset_s=0.5), "planner_offset_s"),
        (dict(speed_limit=0.0), "speed_limit"),
        (dict(target=3.0), "target"),
    ],
)
def test_bad_parameters_raise(kwargs, field):
    """Invalid parameters raise ConfigurationError naming the field."""
    args = dict(f_h=100.0, f_r=100.0, delay_s=0.0, fix="none")
    args.update(kwargs)
    with pytest.raises(ConfigurationError, match=field):
        simulate_one_joint(duration=0.1, **args)


def test_analysis_bad_parameters_raise():
    """The analysis functions validate their inputs too."""
    with pytest.raises(ConfigurationError, match="f_r"):
        spectral_radius(100, 0, 0.0)
    with pytest.raises(ConfigurationError, match="model"):
        spectral_radius(100, 100, 0.0, model="guess")
    with pytest.raises(ConfigurationError, match="max_events"):
        lifted_monodromy(1000.001, 100, 0.0, max_events=1000)
    with pytest.raises(ConfigurationError, match="fix"):
        stability_boundary([100], 0.0, fix="other")


# --- the diagram's loop: link ends at the planner, the guard's following, a second-order servo -----


def test_second_order_servo_flow_matches_fine_integration():
    """The closed-form critically damped flow with velocity feed-forward agrees with RK4 on the ODE."""
    omega, dt, steps = 25.0, 0.07, 7000
    for q, v, s, v_ff in ((0.0, 0.0, 1.0, 0.0), (0.2, -1.0, -0.3, 0.5), (0.0, 2.0, 0.0, -1.0)):
        f = lambda x: np.array([x[1], omega**2 * (s - x[0]) + 2 * omega * (v_ff - x[1])])  # noqa: E731
        x, h = np.array([q, v]), dt / steps
        for _ in range(steps):
            k1 = f(x)
            k2 = f(x + h / 2 * k1)
            k3 = f(x + h / 2 * k2)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + f(x + h * k3))
        rows = {"q": np.array(q), "v": np.array(v), "s": np.array(s), "v_ff": np.array(v_ff)}
        _servo2_flow(rows, dt, omega)
        np.testing.assert_allclose([rows["q"], rows["v"]], x, atol=1e-9)


@pytest.mark.parametrize("gain", [0.3, 0.6, 1.0])
@pytest.mark.parametrize("link_latency", [True, False])
def test_slow_planner_limit_is_the_closed_form(gain, link_latency):
    """A 1 Hz planner against a 100 Hz robot, a near-instant servo, no following, short delays: the
    lift's poles over one planner period are the roots of z^3 - z^2 + g (the diagram's link ends)
    or z - (1 - g) (read-compute-send)."""
    phi, period, _ = diagram_monodromy(
        1.0, 100.0, 0.0025, 0.0025, 0.005, 5000.0, gain, follow=False, link_latency=link_latency
    )
    assert period == 1.0
    eig = np.linalg.eigvals(phi)
    eig = np.sort_complex(eig[np.abs(eig) > 1e-3])
    roots = np.roots(slow_planner_polynomial(gain, link_latency))
    roots = np.sort_complex(roots[np.abs(roots) > 1e-3])
    np.testing.assert_allclose(eig, roots, atol=1e-6)


def test_slow_planner_gain_bound_is_the_golden_ratio():
    """Jury on z^3 - z^2 + g: stable iff g < (sqrt 5 - 1)/2; the lift changes verdict there too."""
    bound = (math.sqrt(5.0) - 1.0) / 2.0
    assert is_stable_jury(slow_planner_polynomial(0.99 * bound))
    assert not is_stable_jury(slow_planner_polynomial(1.01 * bound))
    radius = lambda g: diagram_spectral_radius(
        1.0,
        100.0,
        0.0025,
        0.0025,
        0.005,
        5000.0,
        g,  # noqa: E731
        follow=False,
    )
    assert radius(0.97 * bound) < 1.0 < radius(1.03 * bound)
    np.testing.assert_allclose(np.abs(np.roots(slow_planner_polynomial(1.0))).max(), 1.1510, atol=1e-4)


@pytest.mark.parametrize("omega", [10.0, 25.0, 50.0])
def test_thesis_wiring_in_the_diagram_is_unstable_at_every_planner_rate(omega):
    """With the diagram's link ends the measured wiring is unstable from 1 Hz to 1 kHz for any servo in
    10..50 rad/s; read-compute-send is stable at 10 Hz for all of them (100 Hz robot, 10 ms each way)."""
    for f_p in (1.0, 5.0, 10.0, 20.0, 100.0, 1000.0):
        assert diagram_spectral_radius(f_p, 100.0, 0.01, 0.01, 0.002, omega) > 1.0
    assert diagram_spectral_radius(10.0, 100.0, 0.01, 0.01, 0.002, omega, link_latency=False) < 1.0
    assert diagram_boundary_hz(100.0, 0.01, 0.01, 0.002, omega, f_p_values=[1, 2, 5, 10]) == 0.0


def test_read_compute_send_boundary_moves_with_the_servo():
    """Read-compute-send boundary (100 Hz robot, 10 ms each way, smooth following): 10 Hz at 10 rad/s,
    20 Hz at 25 rad/s, 25 Hz at 50 rad/s on the rates 1, 2, 4, 5, 10, 20, 25, 50 Hz."""
    rates = [1, 2, 4, 5, 10, 20, 25, 50]
    bounds = [
        diagram_boundary_hz(100.0, 0.01, 0.01, 0.002, w, f_p_values=rates, link_latency=False)
        for w in (10.0, 25.0, 50.0)
    ]
    assert bounds == [10.0, 20.0, 25.0]


def test_following_matters_only_for_a_slower_sender():
    """At f_p >= f_r the guard follows tick by tick, so switching the following off changes nothing."""
    for f_p in (100.0, 1000.0):
        assert diagram_spectral_radius(f_p, 100.0, 0.01, 0.01, 0.002, 25.0) == pytest.approx(
            diagram_spectral_radius(f_p, 100.0, 0.01, 0.01, 0.002, 25.0, follow=False), rel=1e-12
        )
    assert diagram_spectral_radius(20.0, 100.0, 0.01, 0.01, 0.002, 25.0, link_latency=False) > diagram_spectral_radius(
        20.0, 100.0, 0.01, 0.01, 0.002, 25.0, link_latency=False, follow=False
    )


def test_diagram_model_bad_parameters_raise():
    """The diagram model names its bad inputs."""
    for kwargs, field in (
        (dict(f_p=0.0), "f_p"),
        (dict(omega=-1.0), "omega"),
        (dict(guard_latency_s=0.5), "guard"),
        (dict(command_delay_s=np.nan), "command_delay_s"),
        (dict(joint_feedback="x"), "joint_feedback"),
    ):
        args = dict(f_p=10.0, f_r=100.0, command_delay_s=0.01, feedback_delay_s=0.01, guard_latency_s=0.002)
        args.update(kwargs)
        with pytest.raises(ConfigurationError, match=field):
            diagram_monodromy(**args)


# --- the Drake diagram against the diagram model -----------------------------------


@pytest.fixture(scope="module")
def low_rate_runs():
    """The thesis's wiring (diagrams/rate_mismatch.yaml) at a 10 and a 20 Hz Omni, 25 rad/s servo."""
    from drake_baxter.jobs.fixes import sweep_scenario
    from drake_baxter.jobs.sweep_grid import DEFAULT_SWEEP_SCENARIO
    from drake_baxter.runs.scenario_run import run_scenario
    from drake_baxter.scenario import load_scenario

    base = load_scenario(DEFAULT_SWEEP_SCENARIO)
    runs = {}
    for haptic_hz in (10.0, 20.0):
        scenario = sweep_scenario(base, haptic_hz, 100.0, 10.0, "none")
        runs[haptic_hz] = (scenario, run_scenario(scenario, progress=False)[0]["right"])
    return runs


def test_diagram_applies_a_command_one_planner_period_late(low_rate_runs):
    """The element the one-joint model misses, measured in the Drake diagram: the guard starts moving
    towards a new command one planner period plus the command delay plus the guard latency after the
    planner computed it (at 10 Hz: 100 + 10 + 2 ms)."""
    scenario, log = low_rate_runs[10.0]
    q_command, q_guard = log.signals["q_command"], log.signals["desired_state"][:, :7]
    first_command = np.argmax(np.any(np.abs(q_command - q_command[0]) > 1e-9, axis=1))
    first_motion = np.argmax(np.any(np.abs(q_guard - q_guard[0]) > 1e-9, axis=1))
    latency = log.t[first_motion] - log.t[first_command]
    expected = 1.0 / scenario.planner_rate_hz + scenario.command_link.delay_s + scenario.plant.time_step
    assert abs(latency - expected) <= 1.0 / scenario.log_rate_hz + 1e-9


def test_low_rate_drift_is_the_diagram_models_unstable_mode(low_rate_runs):
    """At 10 and 20 Hz the Drake diagram drifts off the path at the frequency of the diagram model's
    unstable pole (within 15 %), where both older models call the loop stable at 10 Hz."""
    from drake_baxter.analysis.rate_loop_analysis import analytic_stable, servo2_stable

    for haptic_hz, (scenario, log) in low_rate_runs.items():
        phi, period, _ = diagram_monodromy(**diagram_loop_arguments(scenario))
        eig = np.linalg.eigvals(phi)
        pole = eig[np.argmax(np.abs(eig))]
        assert abs(pole) > 1.0
        predicted_hz = abs(np.angle(pole)) / (2 * math.pi * period)
        keep = log.t > 1.0
        qdot = log.qdot[keep] - log.qdot[keep].mean(axis=0)
        power = (np.abs(np.fft.rfft(qdot * np.hanning(len(qdot))[:, None], axis=0)) ** 2).sum(axis=1)
        freqs = np.fft.rfftfreq(len(qdot), log.t[1] - log.t[0])
        measured_hz = freqs[1 + np.argmax(power[1:])]
        assert measured_hz == pytest.approx(predicted_hz, rel=0.15)
    assert analytic_stable(low_rate_runs[10.0][0], 0.096) and servo2_stable(low_rate_runs[10.0][0])


# --- the diagram's servo in the peak norm, and the measured_step wiring ------------------------


def test_feedforward_servo_overshoots_and_its_peak_gain_is_1_27():
    """(2ws + w^2)/(s + w)^2 (the diagram's servo with velocity feed-forward), by scipy.signal at 25 rad/s:
    the step overshoots by e^-2 = 13.5 % and the impulse response's L1 norm is 1 + 2e^-2 = 1.2707."""
    from scipy import signal

    omega = 25.0
    servo = signal.lti([2 * omega, omega**2], [1.0, 2 * omega, omega**2])
    t = np.linspace(0.0, 40.0 / omega, 400_001)
    _, step = signal.step(servo, T=t)
    _, impulse = signal.impulse(servo, T=t)
    assert step.max() - 1.0 == pytest.approx(math.exp(-2.0), rel=1e-4)
    assert np.sum(np.abs(impulse)) * (t[1] - t[0]) == pytest.approx(FEEDFORWARD_SERVO_PEAK_GAIN, rel=1e-4)
    assert FEEDFORWARD_SERVO_PEAK_GAIN == pytest.approx(1.2707, abs=1e-4)


def test_own_command_certificate_with_the_diagrams_servo():
    """With the servo's gain 1.27 the own_command certificate at g = 1 holds iff f_h > (1 + 1.27) alpha."""
    alpha, boundary = 0.5, (1.0 + FEEDFORWARD_SERVO_PEAK_GAIN) * 0.5
    assert own_command_small_gain(boundary * 1.01, 1.0, alpha, FEEDFORWARD_SERVO_PEAK_GAIN) < 1.0
    assert own_command_small_gain(boundary * 0.99, 1.0, alpha, FEEDFORWARD_SERVO_PEAK_GAIN) > 1.0
    assert own_command_small_gain(8.0, 1.0, alpha, FEEDFORWARD_SERVO_PEAK_GAIN) < 0.1  # the grids' slowest Omni


@pytest.mark.parametrize("link_latency", [True, False])
@pytest.mark.parametrize("f_p", [10.0, 20.0, 100.0, 1000.0])
def test_measured_step_is_stable_in_the_diagram_model_where_measured_is_not(f_p, link_latency):
    """measured_step (c = (1 - g) y): stable in the diagram model at g = 1 and g = 0.5 (|1 - g| 1.27 < 1) at
    every planner rate, with or without the link-end latency, where the measured wiring is unstable."""
    common = (f_p, 100.0, 0.01, 0.01, 0.002, 25.0)
    for gain in (1.0, 0.5):
        assert diagram_spectral_radius(*common, gain, "measured_step", link_latency=link_latency) < 1.0
    if link_latency:
        assert diagram_spectral_radius(*common, 1.0, "measured") > 1.0
