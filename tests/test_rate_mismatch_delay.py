"""Tests for drake_baxter.systems.rate_mismatch_delay (the network link)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import BasicVector, DiagramBuilder, LeafSystem
from pydrake.systems.primitives import DiscreteTimeDelay, Sine, TrajectorySource, ZeroOrderHold
from pydrake.trajectories import PiecewisePolynomial

from drake_baxter.errors import ConfigurationError
from drake_baxter.systems.rate_mismatch_delay import (
    TIME_TOLERANCE_S,
    RateMismatchDelay,
    packet_uniforms,
    ring_capacity,
    select_delivery,
    splitmix64,
)
from drake_baxter.systems.tick_order import LINK_SHIFT_S

INITIAL = -1.0  # distinct from every ramp value, so "nothing delivered yet" is visible
# Sends read their input LINK_SHIFT_S before the nominal tick (the t = 0 one at exactly 0), so a
# continuous ramp arrives up to that much below its value at the nominal send time [s].
READ_EARLY = 1.01 * LINK_SHIFT_S


class RampSource(LeafSystem):
    """Outputs ``t * (1, 2, ..., size)``, NaN inside the given [start, end) windows [s]."""

    def __init__(self, size: int, nan_windows=()):
        super().__init__()
        self._scale = np.arange(1.0, size + 1.0)
        self._nan_windows = tuple(nan_windows)
        self.DeclareVectorOutputPort("ramp", BasicVector(size), self._calc, prerequisites_of_calc={self.time_ticket()})

    def _calc(self, context, output):
        t = context.get_time()
        value = t * self._scale
        if any(start <= t < end for start, end in self._nan_windows):
            value = value.copy()
            value[-1] = np.nan
        output.SetFromVector(value)


def _run(link: RateMismatchDelay, times, source: LeafSystem | None = None) -> dict:
    """Simulates source -> link and samples every output port at the sorted ``times``."""
    builder = DiagramBuilder()
    source = builder.AddSystem(source or RampSource(link.get_input_port().size()))
    builder.AddSystem(link)
    builder.Connect(source.get_output_port(0), link.get_input_port())
    simulator = Simulator(builder.Build())
    context = link.GetMyContextFromRoot(simulator.get_mutable_context())
    names = ("output", "age", "delivered_count", "lost_count", "rejected_count")
    samples = {name: [] for name in names}
    for t in times:
        simulator.AdvanceTo(t)
        for name in names:
            samples[name].append(link.GetOutputPort(name).Eval(context).copy())
    return {name: np.array(values) for name, values in samples.items()}


def _midpoints(rate_hz: float, count: int, offset_s: float = 0.0) -> np.ndarray:
    """Middles of the first ``count`` receiver intervals [s], away from every tick."""
    return offset_s + (np.arange(count) + 0.5) / rate_hz


def _reference_send_times(
    *,
    sender_rate_hz,
    receiver_rate_hz,
    delay_s=0.0,
    jitter_s=0.0,
    loss_probability=0.0,
    seed=0,
    offset_s=0.0,
    times,
    nan_windows=(),
):
    """Brute force: send time of the packet on the output at each time (NaN: none yet).

    Keeps every packet in a list (no ring buffer) and replays the receiver ticks.
    """
    t_end = max(times)
    packets = []
    for n in range(int(t_end * sender_rate_hz) + 2):
        send = n / sender_rate_hz
        if any(start <= send < end for start, end in nan_windows):
            continue
        loss_draw, jitter_draw = packet_uniforms(seed, n)
        if loss_draw < loss_probability:
            continue
        packets.append((send, send + delay_s + jitter_s * jitter_draw))
    ticks = [offset_s + m / receiver_rate_hz for m in range(int((t_end - offset_s) * receiver_rate_hz) + 2)]
    delivered_after_tick = []
    last = -math.inf
    for tick in ticks:
        arrived = [
            send
            for send, arrival in packets
            if arrival <= tick + TIME_TOLERANCE_S and send < tick - TIME_TOLERANCE_S and send > last
        ]
        if arrived:
            last = max(arrived)
        delivered_after_tick.append(last)
    result = []
    for t in times:
        passed = [i for i, tick in enumerate(ticks) if tick <= t]
        last = delivered_after_tick[passed[-1]] if passed else -math.inf
        result.append(math.nan if last == -math.inf else last)
    return np.array(result)


def _expected_output(send_times: np.ndarray) -> np.ndarray:
    """Ramp value (first component) for the reference send times, INITIAL for none."""
    return np.where(np.isnan(send_times), INITIAL, send_times)


def _link(size=1, **kwargs) -> RateMismatchDelay:
    kwargs.setdefault("initial_value", np.full(size, INITIAL))
    return RateMismatchDelay(size, **kwargs)


# --- pure functions -------------------------------------------------------------------


def test_splitmix64_matches_published_sequence():
    """splitmix64 reproduces the first outputs of SplitMix64 from state 0."""
    gamma = 0x9E3779B97F4A7C15
    expected = [0xE220A8397B1DCDAF, 0x6E789E6AA1B965F4, 0x06C45D188009454F]
    assert [splitmix64((k * gamma) % 2**64) for k in range(3)] == expected


def test_packet_uniforms_pure_bounded_and_uniform():
    """Draws are a pure function of (seed, index), lie in [0, 1) and are near-uniform."""
    draws = np.array([packet_uniforms(7, n) for n in range(20000)])
    assert np.all((draws >= 0.0) & (draws < 1.0))
    assert packet_uniforms(7, 123) == packet_uniforms(7, 123)
    assert packet_uniforms(7, 123) != packet_uniforms(8, 123)
    for column in draws.T:
        # 3 sigma bounds for 20000 uniforms (deterministic seed: no flakiness).
        assert abs(column.mean() - 0.5) < 3 * math.sqrt(1 / 12 / 20000)
        counts, _ = np.histogram(column, bins=10, range=(0, 1))
        assert np.all(np.abs(counts - 2000) < 4 * math.sqrt(2000 * 0.9))
    assert abs(np.corrcoef(draws.T)[0, 1]) < 0.03
    assert abs(np.mean(draws[:, 0] < 0.3) - 0.3) < 0.01


@given(delay=st.floats(0, 0.05), jitter=st.floats(0, 0.05), rate=st.sampled_from([50.0, 100.0, 333.0, 1000.0, 2000.0]))
def test_ring_capacity_covers_packets_in_flight(delay, jitter, rate):
    """The ring holds every sender tick within delay + jitter of a receiver tick, plus one."""
    capacity = ring_capacity(delay, jitter, rate)
    # Sender ticks in (r - delay - jitter - period, r), the window a delivery can need.
    in_window = math.floor((delay + jitter) * rate) + 1
    assert capacity >= in_window + 1


def test_select_delivery_rules():
    """select_delivery takes the newest arrived, strictly earlier, not-yet-delivered packet."""
    send = np.array([0.0, 0.1, 0.2, 0.3, -np.inf])
    arrival = np.array([0.05, 0.35, 0.25, 0.3, np.inf])
    assert select_delivery(send, arrival, -np.inf, 0.3) == 2  # 0.1 not arrived, 0.3 same tick
    assert select_delivery(send, arrival, 0.2, 0.3) == -1  # nothing newer than 0.2
    assert select_delivery(send, arrival, 0.2, 0.36) == 3
    assert select_delivery(send, arrival, -np.inf, 0.04) == -1
    assert select_delivery(send, arrival, -np.inf, 0.05 - TIME_TOLERANCE_S / 2) == 0


# --- declarations ---------------------------------------------------------------------


def test_ports_names_and_sizes():
    """Ports are named as documented with the documented sizes."""
    link = _link(3, sender_rate_hz=100.0, receiver_rate_hz=50.0)
    assert link.num_input_ports() == 1
    assert link.GetInputPort("input").size() == 3
    sizes = {"output": 3, "age": 1, "delivered_count": 1, "lost_count": 1, "rejected_count": 1}
    assert link.num_output_ports() == len(sizes)
    for name, size in sizes.items():
        assert link.GetOutputPort(name).size() == size


@pytest.mark.parametrize("rates", [(100.0, 100.0), (1000.0, 300.0)])
def test_no_direct_feedthrough(rates):
    """No output depends on the input directly (the link breaks algebraic loops)."""
    link = _link(2, sender_rate_hz=rates[0], receiver_rate_hz=rates[1], delay_s=0.01)
    assert not link.HasAnyDirectFeedthrough()
    for output in range(link.num_output_ports()):
        assert not link.HasDirectFeedthrough(0, output)


def test_equal_rates_send_before_and_deliver_after_the_nominal_tick():
    """Equal rates and zero offset: both schedules are the nominal ticks, but the send fires
    LINK_SHIFT_S before them and the delivery after, as two events."""
    link = _link(sender_rate_hz=200.0, receiver_rate_hz=200.0, delay_s=0.01)
    assert link.event_schedule() == ((0.005, 0.0), (0.005, 0.0))
    assert link.GetUniquePeriodicDiscreteUpdateAttribute() is None


def test_distinct_rates_fire_discrete_updates_at_both_rates():
    """Distinct clocks: discrete updates (only) at the union of both tick grids."""
    offset = 0.00025  # receiver ticks never coincide with sender ticks
    link = _link(sender_rate_hz=1000.0, receiver_rate_hz=300.0, offset_s=offset)
    assert link.GetUniquePeriodicDiscreteUpdateAttribute() is None
    builder = DiagramBuilder()
    source = builder.AddSystem(RampSource(1))
    builder.AddSystem(link)
    builder.Connect(source.get_output_port(0), link.get_input_port())
    simulator = Simulator(builder.Build())
    t_end = 0.0995
    simulator.AdvanceTo(t_end)
    sender_ticks = math.floor(t_end * 1000) + 1
    receiver_ticks = math.floor((t_end - offset) * 300) + 1
    assert simulator.get_num_discrete_updates() == sender_ticks + receiver_ticks
    assert simulator.get_num_unrestricted_updates() == 0
    assert simulator.get_num_publishes() == 0
    assert link.sender_period_s == pytest.approx(1e-3)
    assert link.receiver_period_s == pytest.approx(1 / 300)


# --- timing behaviour -----------------------------------------------------------------


@pytest.mark.parametrize("delay_periods", [0.0, 0.5, 1.0, 2.5, 3.0])
def test_equal_rates_pure_delay_rounds_up_to_receiver_grid(delay_periods):
    """Equal rates: the ramp comes out shifted by max(1, ceil(delay / T)) periods."""
    rate, count = 100.0, 12
    period = 1.0 / rate
    link = _link(sender_rate_hz=rate, receiver_rate_hz=rate, delay_s=delay_periods * period)
    times = _midpoints(rate, count)
    samples = _run(link, times)
    lag = max(1, math.ceil(delay_periods))
    tick_index = np.arange(count)
    expected = np.where(tick_index >= lag, (tick_index - lag) * period, INITIAL)
    np.testing.assert_allclose(samples["output"][:, 0], expected, atol=READ_EARLY)
    delivered = tick_index >= lag
    np.testing.assert_allclose(samples["age"][delivered, 0], (lag + 0.5) * period, atol=1e-12)
    np.testing.assert_array_equal(samples["delivered_count"][:, 0], np.maximum(tick_index - lag + 1, 0))


@pytest.mark.parametrize("lag", [1, 2, 4])
def test_equal_rates_match_drake_discrete_time_delay(lag):
    """Equal rates, delay lag T or (lag - 0.5) T: same output as DiscreteTimeDelay(T, lag), for a
    piecewise-constant input (a sine held at T / 4, as a diagram's discrete signals are)."""
    rate, count = 50.0, 15
    period = 1.0 / rate
    for delay in (lag * period, (lag - 0.5) * period):
        builder = DiagramBuilder()
        wave = builder.AddSystem(Sine(amplitudes=[1.0, 0.3], frequencies=[3.0, 7.0], phases=[0.2, 1.0]))
        sine = builder.AddSystem(ZeroOrderHold(period / 4, 2))
        builder.Connect(wave.get_output_port(0), sine.get_input_port())
        link = builder.AddSystem(RateMismatchDelay(2, sender_rate_hz=rate, receiver_rate_hz=rate, delay_s=delay))
        reference = builder.AddSystem(DiscreteTimeDelay(period, lag, 2))
        builder.Connect(sine.get_output_port(0), link.get_input_port())
        builder.Connect(sine.get_output_port(0), reference.get_input_port())
        simulator = Simulator(builder.Build())
        root = simulator.get_mutable_context()
        link_context = link.GetMyContextFromRoot(root)
        reference_context = reference.GetMyContextFromRoot(root)
        for t in _midpoints(rate, count):
            simulator.AdvanceTo(t)
            np.testing.assert_allclose(
                link.get_output_port(0).Eval(link_context),
                reference.get_output_port().Eval(reference_context),
                atol=1e-12,
            )


def test_trajectory_source_input_zero_delay_is_hold_plus_one_sample():
    """Zero delay, equal rates, TrajectorySource ramp: output on [t_k, t_k+1) is u(t_k-1)."""
    rate = 100.0
    ramp = TrajectorySource(PiecewisePolynomial.FirstOrderHold([0.0, 1.0], [[0.0, 2.0]]))
    link = _link(sender_rate_hz=rate, receiver_rate_hz=rate)
    times = _midpoints(rate, 8)
    samples = _run(link, times, source=ramp)
    k = np.arange(8)
    expected = np.where(k >= 1, 2.0 * (k - 1) / rate, INITIAL)
    np.testing.assert_allclose(samples["output"][:, 0], expected, atol=2.0 * READ_EARLY)  # slope 2


@pytest.mark.parametrize("delay, lag", [(0.0, 0.001), (0.0035, 0.004), (0.01, 0.01)])
def test_fast_sender_is_decimated_to_the_newest(delay, lag):
    """Sender 1 kHz, receiver 100 Hz: each receiver tick r delivers the sample from r - lag."""
    link = _link(sender_rate_hz=1000.0, receiver_rate_hz=100.0, delay_s=delay)
    times = _midpoints(100.0, 10)
    ticks = times - 0.005
    samples = _run(link, times)
    expected = np.where(ticks - lag >= -1e-12, ticks - lag, INITIAL)
    # Only the delivered sender ticks are scheduled, 1 us early (exact for the piecewise-constant
    # inputs of a diagram; this continuous ramp is read 1 us early).
    np.testing.assert_allclose(samples["output"][:, 0], expected, atol=READ_EARLY)


def test_slow_sender_is_held_between_packets():
    """Sender 50 Hz, receiver 200 Hz: each sample is held for four receiver periods."""
    link = _link(sender_rate_hz=50.0, receiver_rate_hz=200.0)
    count = 16
    times = _midpoints(200.0, count)
    samples = _run(link, times)
    m = np.arange(count)
    # The newest sender tick strictly before receiver tick m / 200.
    expected = np.where(m >= 1, 0.02 * (np.ceil(m / 4) - 1), INITIAL)
    np.testing.assert_allclose(samples["output"][:, 0], expected, atol=READ_EARLY)
    np.testing.assert_array_equal(samples["delivered_count"][:, 0], np.ceil(m / 4))


def test_receiver_offset_shifts_the_receiver_grid():
    """With offset_s the receiver ticks at offset + m / rate and takes the newest sent before."""
    offset = 0.004
    link = _link(sender_rate_hz=100.0, receiver_rate_hz=100.0, offset_s=offset)
    times = _midpoints(100.0, 6, offset)
    samples = _run(link, times)
    np.testing.assert_allclose(samples["output"][:, 0], times - 0.005 - offset, atol=READ_EARLY)


def test_jitter_keeps_age_within_bounds():
    """Jitter: age in [delay, delay + jitter + T_s] at delivery, + T_r more while held."""
    sender_rate, receiver_rate, delay, jitter = 1000.0, 250.0, 0.005, 0.004
    link = _link(sender_rate_hz=sender_rate, receiver_rate_hz=receiver_rate, delay_s=delay, jitter_s=jitter, seed=3)
    ticks = np.arange(5, 75) / receiver_rate
    just_after = ticks + 2 * LINK_SHIFT_S  # deliveries happen LINK_SHIFT_S after the tick
    just_before_next = ticks + 1 / receiver_rate - 1e-6
    times = np.sort(np.concatenate([just_after, just_before_next]))
    samples = _run(link, times)
    age = samples["age"][:, 0]
    # The ramp's value is its send time, so age is also now - value.
    np.testing.assert_allclose(age, times - samples["output"][:, 0], atol=READ_EARLY)
    at_delivery = age[::2] - 2 * LINK_SHIFT_S
    assert np.all(at_delivery >= delay - 1e-9)
    assert np.all(at_delivery <= delay + jitter + 1 / sender_rate + 1e-9)
    assert np.all(age <= delay + jitter + 1 / sender_rate + 1 / receiver_rate)
    assert len(np.unique(np.round(at_delivery, 9))) > 2  # the jitter does vary
    # Newest-wins: never goes back in time even though packets can be reordered.
    assert np.all(np.diff(samples["output"][:, 0]) >= 0.0)


def test_jitter_matches_brute_force_reference():
    """Jitter and reordering: the output matches an unbuffered brute-force replay."""
    params = dict(sender_rate_hz=2000.0, receiver_rate_hz=300.0, delay_s=0.002, jitter_s=0.006, seed=11)
    times = _midpoints(300.0, 40)
    samples = _run(_link(**params), times)
    expected = _expected_output(_reference_send_times(times=times, **params))
    np.testing.assert_allclose(samples["output"][:, 0], expected, atol=READ_EARLY)


# --- loss and bad samples -------------------------------------------------------------


def test_packet_loss_holds_and_is_deterministic():
    """Loss: lost packets hold the last value; a seed replays exactly, another seed differs."""
    params = dict(sender_rate_hz=200.0, receiver_rate_hz=200.0, loss_probability=0.4)
    times = _midpoints(200.0, 40)
    first = _run(_link(seed=5, **params), times)
    second = _run(_link(seed=5, **params), times)
    other = _run(_link(seed=6, **params), times)
    for name in first:
        np.testing.assert_array_equal(first[name], second[name])
    assert not np.array_equal(first["output"], other["output"])

    lost = [packet_uniforms(5, n)[0] < 0.4 for n in range(40)]
    assert first["lost_count"][-1, 0] == sum(lost)
    output = first["output"][:, 0]
    for k in range(1, 40):
        # Interval k shows packet k - 1 if it got through, else it holds interval k - 1.
        expected = (k - 1) / 200.0 if not lost[k - 1] else (output[k - 1] if k > 1 else INITIAL)
        assert output[k] == pytest.approx(expected, abs=READ_EARLY)
    assert first["delivered_count"][-1, 0] == 39 - sum(lost[:39])


def test_nan_samples_are_never_sent():
    """A non-finite sample is rejected: counted, not delivered, the last good value held."""
    windows = [(0.015, 0.045)]  # away from the ticks: sends read LINK_SHIFT_S early
    link = _link(2, sender_rate_hz=100.0, receiver_rate_hz=100.0)
    times = _midpoints(100.0, 10)
    samples = _run(link, times, source=RampSource(2, windows))
    assert np.all(np.isfinite(samples["output"]))
    assert np.all(np.isfinite(samples["age"]))
    assert samples["rejected_count"][-1, 0] == 3  # sender ticks 0.02, 0.03, 0.04
    expected = _expected_output(
        _reference_send_times(sender_rate_hz=100.0, receiver_rate_hz=100.0, times=times, nan_windows=windows)
    )
    np.testing.assert_allclose(samples["output"][:, 0], expected, atol=READ_EARLY)
    np.testing.assert_allclose(samples["output"][3:6, 0], 0.01, atol=READ_EARLY)  # held
    np.testing.assert_allclose(
        samples["output"][:, 1], np.where(expected == INITIAL, INITIAL, 2 * expected), atol=2 * READ_EARLY
    )


@settings(max_examples=20, deadline=None)
@given(
    sender_rate=st.sampled_from([50.0, 100.0, 250.0, 1000.0]),
    receiver_rate=st.sampled_from([40.0, 100.0, 300.0, 1000.0]),
    delay=st.floats(0.0, 0.03),
    jitter=st.floats(0.0, 0.03),
    loss=st.sampled_from([0.0, 0.2, 0.6]),
    seed=st.integers(0, 2**32),
    offset_fraction=st.floats(0.0, 0.99),
)
def test_matches_brute_force_reference(sender_rate, receiver_rate, delay, jitter, loss, seed, offset_fraction):
    """Any rates, delay, jitter, loss, seed and offset: output equals the brute-force replay."""
    params = dict(
        sender_rate_hz=sender_rate,
        receiver_rate_hz=receiver_rate,
        delay_s=delay,
        jitter_s=jitter,
        loss_probability=loss,
        seed=seed,
        offset_s=offset_fraction / receiver_rate,
    )
    times = _midpoints(receiver_rate, min(30, int(0.1 * receiver_rate)), params["offset_s"])
    samples = _run(_link(**params), times)
    expected = _expected_output(_reference_send_times(times=times, **params))
    # A thinned sender (no jitter or loss, whole rate ratio) reads this continuous ramp 1 us early.
    np.testing.assert_allclose(samples["output"][:, 0], expected, atol=READ_EARLY)
    assert np.all(np.diff(samples["delivered_count"][:, 0]) >= 0)


# --- bad parameters -------------------------------------------------------------------


_GOOD = dict(sender_rate_hz=100.0, receiver_rate_hz=100.0)


@pytest.mark.parametrize(
    "size, overrides, field",
    [
        (0, {}, "size"),
        (2.0, {}, "size"),
        (True, {}, "size"),
        (1, {"sender_rate_hz": 0.0}, "sender_rate_hz"),
        (1, {"sender_rate_hz": math.inf}, "sender_rate_hz"),
        (1, {"sender_rate_hz": math.nan}, "sender_rate_hz"),
        (1, {"receiver_rate_hz": -5.0}, "receiver_rate_hz"),
        (1, {"receiver_rate_hz": "100"}, "receiver_rate_hz"),
        (1, {"delay_s": -1e-3}, "delay_s"),
        (1, {"delay_s": math.nan}, "delay_s"),
        (1, {"jitter_s": -1e-3}, "jitter_s"),
        (1, {"jitter_s": math.inf}, "jitter_s"),
        (1, {"loss_probability": 1.0}, "loss_probability"),
        (1, {"loss_probability": -0.1}, "loss_probability"),
        (1, {"seed": -1}, "seed"),
        (1, {"seed": 1.5}, "seed"),
        (1, {"offset_s": -0.001}, "offset_s"),
        (2, {"initial_value": [1.0]}, "initial_value"),
        (2, {"initial_value": [1.0, math.nan]}, "initial_value"),
        (2, {"initial_value": ["a", "b"]}, "initial_value"),
    ],
)
def test_bad_parameters_raise_configuration_error(size, overrides, field):
    """Each invalid parameter raises ConfigurationError naming that field."""
    with pytest.raises(ConfigurationError, match=field):
        RateMismatchDelay(size, **{**_GOOD, **overrides})


def test_initial_value_is_the_output_before_first_delivery():
    """Before any delivery the output is initial_value and the age is the time since 0."""
    link = RateMismatchDelay(2, sender_rate_hz=10.0, receiver_rate_hz=10.0, delay_s=0.5, initial_value=(0.3, -0.7))
    samples = _run(link, [0.05, 0.25])
    np.testing.assert_array_equal(samples["output"], [[0.3, -0.7], [0.3, -0.7]])
    np.testing.assert_allclose(samples["age"][:, 0], [0.05, 0.25])
    np.testing.assert_array_equal(samples["delivered_count"][:, 0], [0, 0])


@pytest.mark.parametrize(
    "sender_hz, receiver_hz, delay_s, loss",
    [
        (1000.0, 100.0, 0.0, 0.0),
        (1000.0, 100.0, 0.0033, 0.0),
        (1000.0, 100.0, 0.01, 0.0),
        (100.0, 1000.0, 0.0, 0.0),
        (100.0, 1000.0, 0.0102, 0.0),
        (100.0, 1000.0, 0.01, 0.3),
        (1000.0, 100.0, 0.01, 0.3),  # loss: every tick stays scheduled
    ],
)
def test_skipped_ticks_change_nothing(sender_hz, receiver_hz, delay_s, loss):
    """Scheduling only the ticks that can change the output gives the same output, age and counts."""
    traces = []
    for every_tick in (True, False):
        builder = DiagramBuilder()
        source = builder.AddSystem(RampSource(2))
        link = builder.AddSystem(
            RateMismatchDelay(
                2,
                sender_rate_hz=sender_hz,
                receiver_rate_hz=receiver_hz,
                delay_s=delay_s,
                loss_probability=loss,
                seed=3,
                every_tick=every_tick,
            )
        )
        builder.Connect(source.get_output_port(0), link.get_input_port())
        simulator = Simulator(builder.Build())
        context = link.GetMyContextFromRoot(simulator.get_context())
        trace = []
        for k in range(1, 400):
            simulator.AdvanceTo(k * 0.00125 + 0.0003)  # off every tick grid
            trace.append(
                np.concatenate(
                    [
                        link.GetOutputPort("output").Eval(context),
                        link.GetOutputPort("age").Eval(context),
                        link.GetOutputPort("delivered_count").Eval(context),
                    ]
                )
            )
        traces.append(np.array(trace))
    # Thinned senders read this continuous ramp 1 us early (slope <= 2): values differ by 2e-6 at most.
    np.testing.assert_allclose(traces[0], traces[1], rtol=0, atol=2.01e-6)
