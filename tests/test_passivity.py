"""Tests of the passivity observer and controller, the wave transform, the rate limiter and the walls."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.passivity import (
    MIN_CONTROL_SPEED_M_S,
    energy_limited_hold,
    implicit_wall_step,
    local_wall_force,
    observed_energy,
    passivity_control,
    passivity_observer_controller,
    rate_limit,
    wall_force,
    wave_decode,
    wave_encode,
    wave_lowpass,
    wave_master,
    wave_power,
    wave_slave,
)

DT = 1e-3
A, W = 0.002, 2 * math.pi * 3.0  # stylus swing: 2 mm at 3 Hz
K = 500.0


def _swing(duration=2.0, delay=0.0):
    t = np.arange(int(round(duration / DT))) * DT
    return t, A * np.sin(W * (t - delay)), A * W * np.cos(W * t)


# --- the observer on constructed signals -------------------------------------------


def test_observer_passive_wall():
    """A spring-damper wall on a sampled swing: the observed energy never goes below zero and ends at the
    closed form, stored spring energy plus the damper's mean power B A^2 w^2 / 2 times the time."""
    B = 2.0
    t, x, v = _swing()
    E = observed_energy(K * x + B * v, v, DT)
    assert E.min() >= 0.0
    expected = 0.5 * K * x[-1] ** 2 + 0.5 * B * (A * W) ** 2 * (t[-1] + DT)
    assert E[-1] == pytest.approx(expected, rel=0.02)


def test_observer_active_wall():
    """A spring wall that sees the stylus 15 ms late: mean power -K A^2 w sin(w tau) / 2 (closed form), so
    the observed energy falls below zero and keeps falling."""
    tau = 0.015
    t, x_late, v = _swing(delay=tau)
    E = observed_energy(K * x_late, v, DT)
    rate = -0.5 * K * A**2 * W * math.sin(W * tau)
    whole = int(round(1.0 / 3.0 / DT)) * 6  # six whole periods
    assert E[whole - 1] == pytest.approx(rate * whole * DT, rel=0.02)
    assert E[-1] < 0.0 and E.min() < rate * 1.5


def test_controller_on_active_wall_keeps_energy_nonnegative():
    """The controller dissipates exactly the deficit: energy >= 0 wherever it can act, damping >= 0; on the
    passive wall it never acts."""
    tau = 0.015
    _, x_late, v = _swing(delay=tau)
    out, E, alpha = passivity_observer_controller(K * x_late, v, DT)
    movable = np.abs(v) > MIN_CONTROL_SPEED_M_S
    assert E[movable].min() >= -1e-15
    assert np.all(alpha >= 0.0) and alpha.max() > 0.0
    np.testing.assert_allclose(out, K * x_late + alpha * v)
    _, x, v = _swing()
    out, E, alpha = passivity_observer_controller(K * x + 2.0 * v, v, DT)
    assert np.all(alpha == 0.0)


def test_passivity_control_step():
    """One step: alpha = -E_pred / (dt v^2) when the prediction is negative, nothing otherwise or at rest."""
    f, alpha = passivity_control(-0.01, 0.5, -0.1, DT, MIN_CONTROL_SPEED_M_S)
    predicted = -0.01 + 0.5 * -0.1 * DT
    assert alpha == pytest.approx(-predicted / (DT * 0.01))
    assert (-0.01 + f * -0.1 * DT) == pytest.approx(0.0, abs=1e-15)
    assert passivity_control(0.01, 0.5, -0.1, DT, MIN_CONTROL_SPEED_M_S) == (0.5, 0.0)
    assert passivity_control(-0.01, 0.5, 0.0, DT, MIN_CONTROL_SPEED_M_S) == (0.5, 0.0)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-0.01, 0.01), min_size=2, max_size=60), st.floats(1.0, 5000.0))
def test_pairing_of_a_held_spring(x, stiffness):
    """A sampled spring held for each tick really exchanges K x_n^2/2 - K x_0^2/2 - K sum dx^2 / 2 (active by
    exactly Colgate's energy), while pairing each force with the previous tick's backward-difference
    velocity would read + K sum dx^2 / 2 (passive)."""
    x = np.array(x)
    dx = np.diff(x)
    spring = 0.5 * stiffness * (x[-1] ** 2 - x[0] ** 2)
    held = observed_energy(stiffness * x[:-1], dx / DT, DT)[-1]
    backward = observed_energy(stiffness * x[1:], dx / DT, DT)[-1]
    scale = stiffness * max(1e-12, float(np.sum(x**2)))
    assert held == pytest.approx(spring - 0.5 * stiffness * np.sum(dx**2), abs=1e-12 * scale)
    assert backward == pytest.approx(spring + 0.5 * stiffness * np.sum(dx**2), abs=1e-12 * scale)


def test_observer_rejects_bad_signals():
    """Mismatched, non-finite or 2-D signals, and a bad dt, raise ConfigurationError."""
    with pytest.raises(ConfigurationError, match="one length"):
        observed_energy([1.0, 2.0], [1.0], DT)
    with pytest.raises(ConfigurationError, match="finite"):
        observed_energy([1.0, np.nan], [1.0, 1.0], DT)
    with pytest.raises(ConfigurationError, match="dt"):
        observed_energy([1.0], [1.0], 0.0)
    with pytest.raises(ConfigurationError, match="min_speed"):
        passivity_observer_controller([1.0], [1.0], DT, -1.0)


# --- wave variables ------------------------------------------------------------------

finite = st.floats(-1e3, 1e3)


@settings(max_examples=300, deadline=None)
@given(finite, finite, st.floats(1e-3, 1e3))
def test_wave_power_identity(velocity, force, impedance):
    """F x' = (u^2 - w^2) / 2 for any velocity, force and impedance; decode inverts encode."""
    u, w = wave_encode(velocity, force, impedance)
    scale = max(1.0, abs(force * velocity), impedance * velocity**2, force**2 / impedance)
    assert wave_power(u, w) == pytest.approx(force * velocity, abs=1e-12 * scale)
    v2, f2 = wave_decode(u, w, impedance)
    assert v2 == pytest.approx(velocity, abs=1e-9 * max(1.0, abs(velocity), abs(force) / impedance))
    assert f2 == pytest.approx(force, abs=1e-9 * max(1.0, abs(force), impedance * abs(velocity)))


@settings(max_examples=200, deadline=None)
@given(finite, finite, st.floats(1e-2, 1e2))
def test_wave_ports_are_consistent(velocity, wave, impedance):
    """The master and slave port formulas produce waves that encode their own force and velocity."""
    f, u = wave_master(velocity, wave, impedance)
    np.testing.assert_allclose(wave_encode(velocity, f, impedance), (u, wave), atol=1e-9 * (1 + abs(u) + abs(wave)))
    v, w = wave_slave(wave, f, impedance)
    np.testing.assert_allclose(wave_encode(v, f, impedance), (wave, w), atol=1e-9 * (1 + abs(w) + abs(wave)))


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-10.0, 10.0), min_size=1, max_size=80), st.floats(0.0, 0.999))
def test_wave_lowpass_adds_no_energy(samples, coefficient):
    """A first-order low-pass from rest never outputs more wave energy than it took in."""
    out, previous = [], 0.0
    for s in samples:
        previous = wave_lowpass(previous, s, coefficient)
        out.append(previous)
    assert np.cumsum(np.square(out)).max() <= np.cumsum(np.square(samples)).max() * (1 + 1e-12) + 1e-300
    assert np.all(np.cumsum(np.square(out)) <= np.cumsum(np.square(samples)) * (1 + 1e-12) + 1e-300)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(-5.0, 5.0), st.floats(0.0, 1e-2)), min_size=1, max_size=60))
def test_energy_limited_hold_spends_no_more_than_sent(packets):
    """Whatever arrives, the receiver's output energy never exceeds the sender's cumulative energy."""
    budget, spent = 0.0, 0.0
    for sample, added in packets:
        budget += added
        out, spent = energy_limited_hold(sample, budget, spent, DT)
        assert spent <= budget * (1 + 1e-12) + 1e-18
        assert abs(out) <= abs(sample) + 1e-15 and (out == 0.0 or math.copysign(1, out) == math.copysign(1, sample))
    out, spent = energy_limited_hold(0.3, 1.0, 0.0, DT)
    assert out == 0.3 and spent == pytest.approx(0.5 * 0.09 * DT)


@settings(max_examples=100, deadline=None)
@given(st.lists(st.floats(-2.0, 2.0), min_size=1, max_size=80), st.floats(0.5, 50.0), st.floats(10.0, 1e4))
def test_implicit_wall_is_passive(waves, impedance, stiffness):
    """Backward-Euler wall behind the wave channel: solves its implicit equation, and its energy
    sum f (x_k+1 - x_k) is at least the rise of the (saturating) spring's potential."""
    dt, f_max = 0.01, 3.3
    x, energy = -0.001, 0.0

    def potential(p):
        pen = max(p, 0.0)
        knee = f_max / stiffness
        return 0.5 * stiffness * min(pen, knee) ** 2 + f_max * max(pen - knee, 0.0)

    start = potential(x)
    for u in waves:
        x_new, f, v, w = implicit_wall_step(x, u, impedance, dt, 0.0, stiffness, f_max)
        assert f == pytest.approx(min(stiffness * max(x_new, 0.0), f_max), abs=1e-12)
        assert x_new == pytest.approx(x + dt * (math.sqrt(2 * impedance) * u - f) / impedance, abs=1e-12)
        assert w == pytest.approx((impedance * v - f) / math.sqrt(2 * impedance), abs=1e-9)
        energy += f * (x_new - x)
        x = x_new
    assert energy >= potential(x) - start - 1e-12


# --- rate limit and walls ---------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(st.floats(-5, 5), st.floats(-5, 5), st.floats(0.0, 100.0))
def test_rate_limit(previous, target, max_rate):
    """The output moves towards the target by at most max_rate dt, and reaches it when close enough."""
    out = rate_limit(previous, target, max_rate, DT)
    assert abs(out - previous) <= max_rate * DT + 1e-15
    assert abs(out - target) <= abs(previous - target) + 1e-15
    if abs(target - previous) <= max_rate * DT:
        assert out == target


def test_walls():
    """Spring force on the stylus: zero off the wall, -K p inside, saturated; the local wall is zero until a
    geometry has been received."""
    assert wall_force(-0.001, 0.0, 100.0, 3.3) == 0.0
    assert wall_force(0.0, 0.0, 100.0, 3.3) == 0.0
    assert wall_force(0.01, 0.0, 100.0, 3.3) == pytest.approx(-1.0)
    assert wall_force(0.1, 0.0, 100.0, 3.3) == -3.3
    assert wall_force(0.02, 0.01, 100.0, 3.3) == pytest.approx(-1.0)
    assert local_wall_force(0.01, math.nan, 100.0, 3.3) == 0.0
    assert local_wall_force(0.01, 0.0, 100.0, 3.3) == pytest.approx(-1.0)
