"""Tests of the force-feedback stability analysis: closed-form bounds, the schedule, the exact lift, the loop
simulator and its boundary, and the remedies' energy on random jittered links."""

import argparse
import json
import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from drake_baxter.analysis.force_feedback_stability import (
    LoopConfig,
    add_arguments,
    colgate_max_stiffness,
    contact_metrics,
    delay_equation_max_stiffness,
    delayed_max_stiffness,
    effective_delay_s,
    lifted_max_stiffness,
    lifted_spectral_radius,
    measured_max_stiffness,
    operator,
    packet_uniform_arrays,
    recommend_remedy,
    remote_wall_lags,
    run,
    simulate_loop,
    zoh_wall_max_stiffness,
)
from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.haptic_device import DeviceParams, force_source_operator, held_stylus
from drake_baxter.numerics.passivity import MIN_CONTROL_SPEED_M_S
from drake_baxter.systems.rate_mismatch_delay import packet_uniforms

T_DEV = 1e-3


# --- closed forms ------------------------------------------------------------------


def test_colgate_and_delayed_bounds():
    """K_max = 2 (b - |B|) / T; with delay (b - |B|) / (T / 2 + t_d); no margin left gives 0."""
    assert colgate_max_stiffness(4.0, 0.001) == pytest.approx(8000.0)
    assert colgate_max_stiffness(4.0, 0.001, virtual_damping=-1.0) == pytest.approx(6000.0)
    assert colgate_max_stiffness(1.0, 0.01, virtual_damping=2.0) == 0.0
    assert delayed_max_stiffness(4.0, 0.01, 0.0) == colgate_max_stiffness(4.0, 0.01)
    assert delayed_max_stiffness(4.0, 0.01, 0.02) == pytest.approx(4.0 / 0.025)
    with pytest.raises(ConfigurationError, match="period"):
        colgate_max_stiffness(1.0, 0.0)
    with pytest.raises(ConfigurationError, match="dead_time"):
        delayed_max_stiffness(1.0, 0.01, -1.0)


@pytest.mark.parametrize("delta", [1e-4, 1e-3, 1e-2])
def test_zoh_exact_bound_tends_to_colgate(delta):
    """Gil et al.'s exact bound = 2 b / T (1 + delta / 6 + O(delta^2)): Colgate's is its small-delta limit."""
    m, T = 0.045, 1e-3
    b = delta * m / T
    ratio = zoh_wall_max_stiffness(m, b, T) / colgate_max_stiffness(b, T)
    assert ratio - 1.0 == pytest.approx(delta / 6.0, abs=delta**2)


@pytest.mark.parametrize(
    "mass,damping,period", [(0.045, 0.02, 1e-3), (0.045, 0.02, 2e-2), (0.3, 4.0, 1e-3), (0.1, 20.0, 5e-3)]
)
def test_lift_reproduces_the_zoh_closed_form(mass, damping, period):
    """The exact lift of a local wall (lag 0) on a mass-damper equals the closed form, for small and large
    delta = b T / m (up to 1.0)."""
    device = DeviceParams(mass, damping, 0.0, 0.0, 0.0)
    lifted = lifted_max_stiffness(device, [0], 1.0 / period, rel_tol=1e-9)
    assert lifted == pytest.approx(zoh_wall_max_stiffness(mass, damping, period), rel=1e-6)


def test_lift_at_and_around_the_bound():
    """Spectral radius below 1 just under the closed-form bound, above it just over."""
    dev = force_source_operator()
    k = zoh_wall_max_stiffness(dev.mass_kg, dev.damping_Ns_per_m, T_DEV)
    assert lifted_spectral_radius(dev, 0.999 * k, [0]) < 1.0 < lifted_spectral_radius(dev, 1.001 * k, [0])
    with pytest.raises(ConfigurationError, match="lags"):
        lifted_spectral_radius(dev, k, [])


@pytest.mark.parametrize("delay", [1e-4, 1e-3, 0.01, 0.1])
def test_delay_equation(delay):
    """The delay-equation boundary solves both of its equations, and tends to the linear condition b / tau
    as the delay shrinks against the contact's period."""
    m, b, k_h = 0.245, 4.02, 200.0
    K = delay_equation_max_stiffness(m, b, k_h, delay)
    # Recover w from the imaginary part, b w = K sin(w tau) (b w / sin rises on the first branch), and
    # check the real part.
    lo, hi = 1e-9, math.pi / delay
    for _ in range(200):
        w = 0.5 * (lo + hi)
        if b * w / math.sin(w * delay) < K:
            lo = w
        else:
            hi = w
    assert k_h - m * w * w + K * math.cos(w * delay) == pytest.approx(0.0, abs=1e-6 * K)
    if delay <= 1e-3:
        assert K == pytest.approx(b / delay, rel=0.02)
    assert delay_equation_max_stiffness(m, b, k_h, 0.0) == math.inf


# --- the schedule ---------------------------------------------------------------------


@pytest.mark.parametrize("rate", [50.0, 100.0, 200.0, 500.0, 1000.0])
@pytest.mark.parametrize("delay", [0.0, 0.0005, 0.001, 0.01, 0.0137, 0.05])
def test_effective_delay_closed_form(rate, delay):
    """Aligned clocks: T / 2 + 2 max(1, ceil(d / T_dev)) T_dev (the link never delivers in the tick it sent)."""
    expected = 0.5 / rate + 2 * max(1, math.ceil(delay / T_DEV - 1e-9)) * T_DEV
    assert effective_delay_s(1000.0, rate, delay) == pytest.approx(expected, abs=1e-12)


def test_lags_repeat_over_the_hyperperiod():
    """At 100 Hz against 1 kHz with no delay the ages run 2 .. 11 device ticks."""
    lags, ticks = remote_wall_lags(1000.0, 100.0, 0.0)
    assert ticks == 10 and sorted(lags.tolist()) == list(range(2, 12))
    # A non-divisor: 300 Hz ticks fall between device ticks (hyperperiod 10 ms); a sample taken 1/3 ms
    # before a force tick reaches the stylus at the next device tick, one tick after it was taken.
    lags, ticks = remote_wall_lags(1000.0, 300.0, 0.0)
    assert ticks == 10 and lags.min() == 1


def test_packet_uniforms_match_the_link():
    """The vectorised draw equals the link's own per-packet SplitMix64 draw."""
    loss, jitter = packet_uniform_arrays(12345, 50)
    for n in (0, 1, 17, 49):
        assert (loss[n], jitter[n]) == packet_uniforms(12345, n)


# --- the simulator ---------------------------------------------------------------------


def test_simulated_sample_age_is_the_schedule():
    """The loop's recorded sample ages equal the schedule's effective delay (jitter-free)."""
    for rate, delay in ((100.0, 0.0), (200.0, 0.01), (50.0, 0.05), (300.0, 0.0), (300.0, 0.0137)):
        cfg = LoopConfig(force_rate_hz=rate, delay_s=delay, stiffness_N_per_m=50.0)
        m = contact_metrics(simulate_loop(cfg))
        assert m["mean_sample_age_s"] == pytest.approx(effective_delay_s(1000.0, rate, delay), abs=2e-4)


def test_stable_and_active_contacts():
    """Well under the boundary: calm, settles at the ideal wall's depth with no energy made by the display;
    well over: active and buzzing."""
    calm = contact_metrics(simulate_loop(LoopConfig(stiffness_N_per_m=100.0, force_rate_hz=100.0)))
    assert calm["calm"] and calm["growth_rate_per_s"] < -1.0
    assert calm["final_penetration_m"] == pytest.approx(calm["ideal_penetration_m"], rel=1e-6)
    active = contact_metrics(simulate_loop(LoopConfig(stiffness_N_per_m=1500.0, force_rate_hz=100.0)))
    assert active["active"] and active["buzzing"] and active["min_display_energy_J"] < 0.0


@pytest.mark.parametrize(
    "name,rate,delay", [("held", 100.0, 0.0), ("held", 1000.0, 0.01), ("force_source", 200.0, 0.01)]
)
def test_measured_boundary_matches_the_lift(name, rate, delay):
    """Bisection on the simulated contact lands on the exact lift's boundary (the simulator and the
    analysis agree on the same loop); the boundary's tolerance is 0.5 %."""
    dev = operator(name)
    lags, _ = remote_wall_lags(1000.0, rate, delay)
    lifted = lifted_max_stiffness(dev, lags)
    measured = measured_max_stiffness(LoopConfig(device=dev, force_rate_hz=rate, delay_s=delay), lifted)
    assert measured == pytest.approx(lifted, rel=0.005)


def test_closed_form_within_ten_percent_where_the_delay_is_short():
    """Short dead time against the contact period (0 ms, 200 Hz): the linear condition is within 10 %; at
    50 ms it is not (about a third of the measured boundary) and the delay equation is (within 2 %)."""
    dev = held_stylus()
    tau = effective_delay_s(1000.0, 200.0, 0.0)
    closed = delayed_max_stiffness(dev.damping_Ns_per_m, 1 / 200.0, tau - 1 / 400.0)
    measured = measured_max_stiffness(LoopConfig(force_rate_hz=200.0), closed)
    assert abs(measured / closed - 1.0) < 0.10
    tau = effective_delay_s(1000.0, 200.0, 0.05)
    closed = delayed_max_stiffness(dev.damping_Ns_per_m, 1 / 200.0, tau - 1 / 400.0)
    measured = measured_max_stiffness(LoopConfig(force_rate_hz=200.0, delay_s=0.05), closed)
    assert measured / closed > 2.5
    de = delay_equation_max_stiffness(dev.mass_kg, dev.damping_Ns_per_m, dev.hand_stiffness_N_per_m, tau)
    assert measured == pytest.approx(de, rel=0.02)


def test_local_wall_meets_colgate():
    """The local wall is Colgate and Schenkel's setting: the measured boundary of the force-source operator
    is within 1 % of 2 b / T at 1 kHz, whatever the link's delay."""
    dev = force_source_operator()
    bound = colgate_max_stiffness(dev.damping_Ns_per_m, T_DEV)
    for delay in (0.0, 0.05):
        cfg = LoopConfig(device=dev, force_rate_hz=100.0, delay_s=delay, remedy="local_wall")
        assert measured_max_stiffness(cfg, bound) == pytest.approx(bound, rel=0.01)


# --- remedies: observed energy on random jittered links --------------------------------

links = dict(
    rate=st.sampled_from([50.0, 100.0, 200.0, 500.0, 1000.0]),
    delay=st.floats(0.0, 0.05),
    jitter=st.floats(0.0, 0.01),
    loss=st.floats(0.0, 0.2),
    seed=st.integers(0, 2**32),
)


@settings(max_examples=25, deadline=None)
@given(stiffness=st.floats(50.0, 5000.0), **links)
def test_passivity_controller_keeps_observed_energy_nonnegative(stiffness, rate, delay, jitter, loss, seed):
    """After every tick the controller could act on (the stylus moving, the force inside the Omni's limit),
    the energy into the rendered environment is non-negative up to that tick's own prediction error
    |F| |dx - v dt|: each deficit is dissipated at once, however active the wall behind the link. Only
    the Omni's force limit can stop it (the ticks left out)."""
    cfg = LoopConfig(
        stiffness_N_per_m=stiffness,
        force_rate_hz=rate,
        delay_s=delay,
        jitter_s=jitter,
        loss_probability=loss,
        seed=seed,
        remedy="passivity",
        duration_s=1.5,
    )
    r = simulate_loop(cfg)
    dx = np.diff(r.x)
    v_hat = np.concatenate([[0.0], dx[:-1] / T_DEV])
    acted = (np.abs(v_hat) > MIN_CONTROL_SPEED_M_S) & (np.abs(r.force) < cfg.max_force_N)
    slack = np.abs(r.force) * np.abs(dx - v_hat * T_DEV)
    after = r.observed_energy[1:]
    assert np.all(after[acted] >= -slack[acted] * (1 + 1e-9) - 1e-15)
    plain = simulate_loop(replace(cfg, remedy="none"))
    if contact_metrics(plain)["active"]:
        assert plain.observed_energy.min() < 0.0  # the plain wall made energy: the controller had work to do


@settings(max_examples=25, deadline=None)
@given(stiffness=st.floats(50.0, 20000.0), impedance=st.one_of(st.none(), st.floats(0.1, 50.0)), **links)
def test_wave_channel_never_makes_energy(stiffness, impedance, rate, delay, jitter, loss, seed):
    """Wave variables with energy-limited holds: the energy stored in the two links never goes negative,
    whatever the delay, jitter, loss, rate change, stiffness or impedance."""
    cfg = LoopConfig(
        stiffness_N_per_m=stiffness,
        force_rate_hz=rate,
        delay_s=delay,
        jitter_s=jitter,
        loss_probability=loss,
        seed=seed,
        remedy="wave",
        wave_impedance_Ns_per_m=impedance,
        duration_s=1.5,
    )
    r = simulate_loop(cfg)
    assert r.channel_energy.min() >= -1e-12 * max(1e-9, r.channel_energy.max())


@settings(max_examples=25, deadline=None)
@given(fraction=st.floats(0.01, 1.0), held=st.booleans(), hand=st.floats(0.0, 10.0), **links)
def test_local_wall_display_is_passive_under_colgate(fraction, held, hand, rate, delay, jitter, loss, seed):
    """The local wall with K <= 2 b_dev / T: the energy the operator's hand has put into the display never
    goes negative (the display never gives energy back), for any hand and any link (it only carries the
    geometry)."""
    dev = DeviceParams(0.045, 0.02, 0.2 if held else 0.0, hand if held else 0.0, 200.0 if held else 0.0)
    bound = colgate_max_stiffness(dev.device_damping_Ns_per_m, T_DEV)
    cfg = LoopConfig(
        device=dev,
        stiffness_N_per_m=fraction * bound,
        force_rate_hz=rate,
        delay_s=delay,
        jitter_s=jitter,
        loss_probability=loss,
        seed=seed,
        remedy="local_wall",
        duration_s=2.0,
    )
    r = simulate_loop(cfg)
    assert r.display_energy.min() >= -1e-12 * max(1e-12, np.abs(r.hand_work).max())
    if not held:  # the bound is tight: half as much again and the contact itself grows
        assert contact_metrics(simulate_loop(replace(cfg, stiffness_N_per_m=1.5 * bound)))["active"]


def test_rate_limit_does_not_restore_passivity():
    """Force-rate limiting is not a passivity fix: over the plain boundary the contact is still active and
    the display still returns energy to the hand."""
    cfg = LoopConfig(stiffness_N_per_m=1500.0, force_rate_hz=100.0, delay_s=0.01, remedy="rate_limit")
    m = contact_metrics(simulate_loop(cfg))
    assert m["active"] and m["min_display_energy_J"] < 0.0


# --- recommendation, config, CLI ----------------------------------------------------------


def test_recommend_remedy_rule():
    """Calm everywhere first, then the smaller force error, then the smaller penetration."""

    def row(remedy, calm, err, pen):
        return {"remedy": remedy, "calm": calm, "force_rms_error_N": err, "max_penetration_m": pen}

    rows = [
        row("a", True, 0.5, 0.01),
        row("a", True, 0.5, 0.01),
        row("b", True, 0.1, 0.01),
        row("b", False, 0.1, 0.01),
        row("c", True, 0.5, 0.005),
        row("c", True, 0.5, 0.005),
    ]
    assert recommend_remedy(rows) == "c"
    assert recommend_remedy(rows[:4]) == "a"
    assert recommend_remedy([]) is None


def test_config_validation():
    """Unknown remedies and out-of-range values raise ConfigurationError naming the field."""
    with pytest.raises(ConfigurationError, match="remedy"):
        LoopConfig(remedy="magic")
    with pytest.raises(ConfigurationError, match="delay_s"):
        LoopConfig(delay_s=-0.01)
    with pytest.raises(ConfigurationError, match="loss_probability"):
        LoopConfig(loss_probability=1.0)
    with pytest.raises(ConfigurationError, match="device"):
        LoopConfig(device="omni")
    with pytest.raises(ConfigurationError, match="operator"):
        operator("robot")


def test_cli_tiny_grid(tmp_path):
    """add_arguments/run on one cell writes the CSVs, the JSON (with a recommendation) and the PNGs."""
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--out", str(tmp_path), "--force-hz", "1000", "--delay-ms", "10", "--jitter-ms", "1"])
    assert run(args) == 0
    summary = json.loads((tmp_path / "force_feedback_stability.json").read_text())
    assert summary["recommended_remedy"] in ("none", "passivity", "wave", "local_wall", "rate_limit")
    for name in (
        "boundaries.csv",
        "colgate.csv",
        "remedies.csv",
        "stiffness_map.csv",
        "boundaries.png",
        "stiffness_map.png",
        "remedies.png",
        "contact_examples.png",
    ):
        assert (tmp_path / name).stat().st_size > 0
