"""Tests of the one-axis Omni + hand model: matrix exponential, free response, exact energy bookkeeping."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.haptic_device import (
    OMNI_TIP_MASS_KG,
    DeviceParams,
    continuous_model,
    discrete_device,
    expm,
    force_source_operator,
    free_response,
    held_stylus,
    simulate_held_inputs,
)


def _msd_free(m, b, k, x0, v0, t):
    """Closed-form free response of m x'' + b x' + k x = 0 (every damping regime)."""
    if k == 0.0:
        if b == 0.0:
            return x0 + v0 * t, v0 + 0.0 * t
        a = b / m
        return x0 + v0 / a * (1.0 - np.exp(-a * t)), v0 * np.exp(-a * t)
    wn = math.sqrt(k / m)
    zeta = b / (2.0 * math.sqrt(k * m))
    if zeta < 1.0:
        wd = wn * math.sqrt(1.0 - zeta**2)
        s = zeta * wn
        B = (v0 + s * x0) / wd
        e = np.exp(-s * t)
        x = e * (x0 * np.cos(wd * t) + B * np.sin(wd * t))
        v = e * ((-s * x0 + wd * B) * np.cos(wd * t) + (-s * B - wd * x0) * np.sin(wd * t))
        return x, v
    if zeta == 1.0:
        e = np.exp(-wn * t)
        return e * (x0 + (v0 + wn * x0) * t), e * (v0 - wn * (v0 + wn * x0) * t)
    r1 = -wn * (zeta - math.sqrt(zeta**2 - 1.0))
    r2 = -wn * (zeta + math.sqrt(zeta**2 - 1.0))
    c1 = (v0 - r2 * x0) / (r1 - r2)
    c2 = x0 - c1
    return c1 * np.exp(r1 * t) + c2 * np.exp(r2 * t), c1 * r1 * np.exp(r1 * t) + c2 * r2 * np.exp(r2 * t)


# --- the matrix exponential -------------------------------------------------------


def test_expm_closed_forms():
    """Rotation generator, diagonal, nilpotent and a large-norm matrix against their exponentials."""
    w, t = 3.0, 1.7
    R = expm(np.array([[0.0, w], [-w, 0.0]]) * t)
    np.testing.assert_allclose(R, [[math.cos(w * t), math.sin(w * t)], [-math.sin(w * t), math.cos(w * t)]], atol=1e-14)
    np.testing.assert_allclose(expm(np.diag([-2.0, 0.5, 30.0])), np.diag(np.exp([-2.0, 0.5, 30.0])), rtol=1e-13)
    np.testing.assert_allclose(expm(np.array([[0.0, 4.0], [0.0, 0.0]])), [[1.0, 4.0], [0.0, 1.0]], atol=1e-15)
    np.testing.assert_allclose(expm(np.zeros((0, 0))), np.zeros((0, 0)))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-3.0, 3.0), min_size=9, max_size=9))
def test_expm_inverse_and_similarity(entries):
    """expm(A) expm(-A) = I, and expm(S A S^-1) = S expm(A) S^-1."""
    A = np.array(entries).reshape(3, 3)
    np.testing.assert_allclose(expm(A) @ expm(-A), np.eye(3), atol=1e-9 * max(1.0, np.abs(expm(A)).max()))
    S = np.array([[2.0, 1.0, 0.0], [0.0, 1.0, 0.5], [1.0, 0.0, 1.0]])
    Si = np.linalg.inv(S)
    left, right = expm(S @ A @ Si), S @ expm(A) @ Si
    np.testing.assert_allclose(left, right, atol=1e-9 * max(1.0, np.abs(right).max()))


def test_expm_rejects_bad_input():
    """Non-square or non-finite matrices raise ConfigurationError."""
    for bad in (np.zeros((2, 3)), np.array([[np.nan]]), np.zeros(3)):
        with pytest.raises(ConfigurationError, match="expm"):
            expm(bad)


# --- the model ---------------------------------------------------------------------


def test_parameter_values_and_operators():
    """Stated values (45 g tip mass), totals, and the force-source operator's bare device."""
    held = held_stylus()
    assert held.device_mass_kg == OMNI_TIP_MASS_KG == 0.045
    assert held.mass_kg == pytest.approx(0.245)
    assert held.damping_Ns_per_m == pytest.approx(4.02)
    bare = force_source_operator()
    assert (bare.hand_mass_kg, bare.hand_damping_Ns_per_m, bare.hand_stiffness_N_per_m) == (0.0, 0.0, 0.0)
    assert bare.mass_kg == 0.045 and bare.damping_Ns_per_m == 0.02


@pytest.mark.parametrize(
    "params",
    [
        held_stylus(),  # underdamped (zeta 0.29)
        DeviceParams(0.045, 0.02, 0.2, 40.0, 200.0),  # overdamped
        DeviceParams(0.05, 0.0, 0.15, 2.0 * math.sqrt(200.0 * 0.2), 200.0),  # critically damped
        force_source_operator(),  # mass-damper
        DeviceParams(0.045, 0.0, 0.0, 0.0, 0.0),  # free mass
    ],
)
def test_free_response_matches_closed_form(params):
    """The matrix-exponential free response equals the mass-spring-damper's closed form."""
    t = np.linspace(0.0, 2.0, 41)
    x, v = free_response(params, t, x0=0.003, v0=-0.02, hand_setpoint_m=0.0)
    x_ref, v_ref = _msd_free(params.mass_kg, params.damping_Ns_per_m, params.hand_stiffness_N_per_m, 0.003, -0.02, t)
    np.testing.assert_allclose(x, x_ref, atol=1e-12)
    np.testing.assert_allclose(v, v_ref, atol=1e-11)


def test_free_response_about_the_hand_setpoint():
    """With the set-point at x_h the stylus oscillates about x_h, and settles there."""
    params = held_stylus()
    x, _ = free_response(params, [0.0, 0.5, 20.0], x0=0.0, v0=0.0, hand_setpoint_m=0.004)
    x_ref, _ = _msd_free(
        params.mass_kg, params.damping_Ns_per_m, params.hand_stiffness_N_per_m, -0.004, 0.0, np.array([0.0, 0.5, 20.0])
    )
    np.testing.assert_allclose(x, x_ref + 0.004, atol=1e-12)
    assert x[-1] == pytest.approx(0.004, abs=1e-12)


def test_discrete_step_is_the_held_input_response():
    """One tick with a held force equals the closed-form forced response (step to x_h + F / k)."""
    params = held_stylus()
    dd = discrete_device(params, 0.001)
    A, _ = continuous_model(params)
    np.testing.assert_allclose(dd.Ad, expm(A * 0.001), atol=1e-15)
    F = 0.7
    z, _ = simulate_held_inputs(dd, [0.0, 0.0, 0.0], np.tile([F, 0.0, 0.0], (500, 1)))
    x_ref, _ = _msd_free(
        params.mass_kg,
        params.damping_Ns_per_m,
        params.hand_stiffness_N_per_m,
        -F / params.hand_stiffness_N_per_m,
        0.0,
        np.arange(501) * 0.001,
    )
    np.testing.assert_allclose(z[:, 0], x_ref + F / params.hand_stiffness_N_per_m, atol=1e-13)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.tuples(st.floats(-3.3, 3.3), st.floats(-0.1, 0.1), st.floats(-1.0, 1.0)), min_size=1, max_size=40),
    st.floats(0.0, 0.05),
    st.floats(1e-4, 0.02),
)
def test_energy_balance_is_exact(inputs, hand_damping, dt):
    """Kinetic energy change = wall work + hand work - device damping loss, to rounding, for any held inputs."""
    params = DeviceParams(0.045, 0.02, 0.2, hand_damping * 100.0, 200.0)
    dd = discrete_device(params, dt)
    z, energy = simulate_held_inputs(dd, [0.001, 0.03, 0.002], np.array(inputs))
    kinetic = 0.5 * params.mass_kg * (z[-1, 1] ** 2 - z[0, 1] ** 2)
    balance = energy[:, 0].sum() + energy[:, 1].sum() - energy[:, 2].sum()
    scale = max(1e-9, np.abs(energy).sum())
    assert kinetic == pytest.approx(balance, abs=1e-11 * scale)
    assert np.all(energy[:, 2] >= -1e-18)  # damping only dissipates


def test_validation():
    """Bad parameters and times raise ConfigurationError with the field's name."""
    with pytest.raises(ConfigurationError, match="device_mass_kg"):
        DeviceParams(device_mass_kg=0.0)
    with pytest.raises(ConfigurationError, match="hand_damping_Ns_per_m"):
        DeviceParams(hand_damping_Ns_per_m=-1.0)
    with pytest.raises(ConfigurationError, match="hand_stiffness_N_per_m"):
        DeviceParams(hand_stiffness_N_per_m=True)
    with pytest.raises(ConfigurationError, match="dt"):
        discrete_device(held_stylus(), 0.0)
    with pytest.raises(ConfigurationError, match="times"):
        free_response(held_stylus(), [-1.0], 0.0, 0.0)
    with pytest.raises(ConfigurationError, match="x0"):
        free_response(held_stylus(), [1.0], math.nan, 0.0)
    with pytest.raises(ConfigurationError, match="inputs"):
        simulate_held_inputs(discrete_device(held_stylus()), [0, 0, 0], np.zeros((3, 2)))
