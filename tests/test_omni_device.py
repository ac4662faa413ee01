"""omni.device_model: the rendered force moves the stylus (OmniDeviceSource). Held against a wall through
the project's link, the tip settles on the default wall and buzzes just past the study's boundary."""

import numpy as np
import pytest
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import VectorLogSink

from drake_baxter.analysis.force_feedback_stability import (
    LoopConfig,
    lifted_max_stiffness,
    measured_max_stiffness,
    remote_wall_lags,
)
from drake_baxter.devices.stylus import ScriptedStylus
from drake_baxter.errors import ConfigurationError
from drake_baxter.numerics.passivity import wall_force
from drake_baxter.scenario import load_scenario
from drake_baxter.stations.operator import styluses_of
from drake_baxter.systems.omni_device import HandSetpoint, OmniDeviceSource
from drake_baxter.systems.rate_mismatch_delay import RateMismatchDelay

DURATION_S = 4.0


class _Wall(LeafSystem):
    """The robot side of the study's loop: a spring wall at x = 0 along D's x (D = B here), free side x < 0."""

    def __init__(self, stiffness: float, max_force: float):
        super().__init__()
        self._k, self._max = stiffness, max_force
        self.DeclareVectorInputPort("p", 3)
        self.DeclareVectorOutputPort("force", 3, self._calc)

    def _calc(self, context, output):
        output.SetFromVector([wall_force(self.get_input_port().Eval(context)[0], 0.0, self._k, self._max), 0.0, 0.0])


def _contact(stiffness: float, force_rate_hz: float, delay_s: float):
    """The study's held-stylus contact built from the diagram's systems: the tip goes over the project's link
    to a wall computed at the force rate and back (the robot's link ends in its tick, as the study's robot).
    Returns (RMS tip speed over the settled middle and over the last third [m/s], final tip, ideal rest [m])."""
    config = LoopConfig(stiffness_N_per_m=stiffness, force_rate_hz=force_rate_hz, delay_s=delay_s)
    x0, x1 = -config.start_gap_m, config.setpoint_target_m
    keyframes = ((0.0, x0), (config.start_time_s, x0), (config.motion_end_s, x1), (DURATION_S + 1.0, x1))
    script = ScriptedStylus([(t, [x, 0.0, 0.0], [0.0, 0.0, 0.0]) for t, x in keyframes])  # the hand's set-point
    builder, device_hz = DiagramBuilder(), config.device_rate_hz
    omni = builder.AddSystem(
        OmniDeviceSource(
            HandSetpoint(script),
            rate_hz=device_hz,
            R_BD=np.eye(3),
            max_force_N=config.max_force_N,
            force_rate_hz=device_hz,
        )
    )
    forward = builder.AddSystem(
        RateMismatchDelay(
            3,
            sender_rate_hz=device_hz,
            receiver_rate_hz=force_rate_hz,
            delay_s=delay_s,
            initial_value=[x0, 0.0, 0.0],
            deliver_before_tick=True,
        )
    )
    wall = builder.AddSystem(_Wall(stiffness, config.max_force_N))
    back = builder.AddSystem(
        RateMismatchDelay(
            3,
            sender_rate_hz=force_rate_hz,
            receiver_rate_hz=device_hz,
            delay_s=delay_s,
            send_after_tick=True,
            deliver_before_tick=True,
        )
    )
    builder.Connect(omni.GetOutputPort("p_DS_D"), forward.GetInputPort("input"))
    builder.Connect(forward.GetOutputPort("output"), wall.get_input_port())
    builder.Connect(wall.get_output_port(), back.GetInputPort("input"))
    builder.Connect(back.GetOutputPort("output"), omni.GetInputPort("force_W"))
    sink = builder.AddSystem(VectorLogSink(3, 1.0 / config.device_rate_hz))
    builder.Connect(omni.GetOutputPort("p_DS_D"), sink.get_input_port())
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(DURATION_S)
    log = sink.FindLog(simulator.get_context())
    t, x = log.sample_times(), log.data()[0]
    v, t = np.diff(x) / np.diff(t), t[1:]
    late = t > 2.0 * DURATION_S / 3.0
    middle = (t > config.motion_end_s + 1.0) & ~late
    return np.sqrt(np.mean(v[middle] ** 2)), np.sqrt(np.mean(v[late] ** 2)), x[-1], config.rest_position_m


def test_a_held_stylus_settles_on_the_default_wall():
    """The default scenario's wall (100 N/m spring, force at the robot's 100 Hz, 10 ms each way): the tip
    comes to rest where the ideal wall holds it against the hand (0.5 N / K = 5 mm), far below a buzz."""
    scenario = load_scenario()
    stiffness = scenario.collision.stiffness_N_per_m
    _, late, final, rest = _contact(stiffness, scenario.robot.state_rate_hz, scenario.feedback_link.delay_s)
    assert late < 1e-5  # the study's buzz is 1 mm/s
    assert final == pytest.approx(rest, rel=1e-3)


def test_it_buzzes_past_the_studys_boundary_and_not_before_it():
    """The study's measured boundary (185 N/m at 100 Hz, 10 ms): at 0.9 of it the tip's oscillation dies
    out, at 1.1 of it the tip buzzes (over 1 mm/s late, not decaying)."""
    config = LoopConfig(force_rate_hz=100.0, delay_s=0.01)
    lags, _ = remote_wall_lags(config.device_rate_hz, 100.0, 0.01)
    boundary = measured_max_stiffness(config, lifted_max_stiffness(config.device, lags))
    assert 150.0 < boundary < 220.0
    middle, late, _, _ = _contact(0.9 * boundary, 100.0, 0.01)
    assert late < 0.5 * middle
    middle, late, _, _ = _contact(1.1 * boundary, 100.0, 0.01)
    assert late > 1e-3 and late > 0.9 * middle


def test_device_model_is_off_by_default_and_takes_only_the_scenarios_styluses():
    """Default: the scripts themselves (the batched path, runs unchanged); on: hand set-points; a set-point
    must be a script."""
    assert all(isinstance(s, ScriptedStylus) for s in styluses_of(load_scenario()).values())
    on = load_scenario(overlay="omni: {device_model: true}")
    assert all(isinstance(s, HandSetpoint) for s in styluses_of(on).values())
    with pytest.raises(ConfigurationError, match="device_model"):
        load_scenario(overlay="omni: {device_model: 1}")
    with pytest.raises(ConfigurationError, match="HandSetpoint"):
        OmniDeviceSource(ScriptedStylus([(0.0, [0.0] * 3, [0.0] * 3)]))


def _port_source(setpoints, force_W=(0.0, 0.0, 0.0)):
    """A PortDeviceSource at 1 kHz (D = B) whose stylus port steps through ``setpoints`` ((t, p) from t on,
    held), with a constant ``force_W``; returns (times, tip positions, rejected samples) at each tick."""
    from pydrake.systems.framework import BasicVector

    from drake_baxter.systems.omni_device import PortDeviceSource
    from drake_baxter.systems.stylus_port import STYLUS_PORT_SIZE, PortStylus, stylus_vector

    class _Steps(LeafSystem):
        def __init__(self):
            super().__init__()
            self.DeclareVectorOutputPort("stylus", BasicVector(STYLUS_PORT_SIZE), self._calc)

        def _calc(self, context, output):
            now = [p for t, p in setpoints if t <= context.get_time() + 1e-12]
            p = now[-1] if now else np.full(3, np.nan)
            output.SetFromVector(stylus_vector(p, np.eye(3), False, False))

    builder = DiagramBuilder()
    source = builder.AddSystem(
        PortDeviceSource(PortStylus(), rate_hz=1000.0, R_BD=np.eye(3), max_force_N=3.0, force_rate_hz=1000.0)
    )
    steps = builder.AddSystem(_Steps())
    builder.Connect(steps.get_output_port(), source.GetInputPort("stylus"))
    builder.ExportInput(source.GetInputPort("force_W"), "force_W")
    tip = builder.AddSystem(VectorLogSink(3, 1e-3))
    rejected = builder.AddSystem(VectorLogSink(1, 1e-3))
    builder.Connect(source.GetOutputPort("p_DS_D"), tip.get_input_port())
    builder.Connect(source.GetOutputPort("rejected_samples"), rejected.get_input_port())
    diagram = builder.Build()
    simulator = Simulator(diagram)
    diagram.GetInputPort("force_W").FixValue(simulator.get_mutable_context(), list(force_W))
    simulator.AdvanceTo(3.0)
    context = simulator.get_context()
    log = tip.FindLog(context)
    return log.sample_times(), log.data().T, rejected.FindLog(context).data()[0]


def test_a_port_set_point_drags_the_tip_as_the_held_stylus_model_says():
    """PortDeviceSource (omni.device_model for the simulated operator): before the port's first position the
    reading is rejected and the tip unknown; it starts at rest there; a 1 cm step of the set-point moves the
    tip as the closed-form step response of m x'' + b x' + k x = k x_h (the device + hand model's mass,
    damping and stiffness, to 1e-9 m at every tick); a steady force holds it F / k off the set-point."""
    from drake_baxter.numerics.haptic_device import held_stylus

    start, step = np.array([0.1, 0.0, 0.05]), np.array([0.01, 0.0, 0.0])
    t, tip, rejected = _port_source([(0.2, start), (1.0, start + step)])
    before = t < 0.2 - 1e-9
    assert np.all(np.isnan(tip[before])) and rejected[np.searchsorted(t, 0.2) - 1] > 0
    held = (t > 0.2 + 1e-9) & (t < 1.0 - 1e-9)
    assert np.allclose(tip[held], start, atol=1e-12)  # at rest where the hand put it
    device = held_stylus()
    m, b, k = (
        device.mass_kg,
        device.device_damping_Ns_per_m + device.hand_damping_Ns_per_m,
        device.hand_stiffness_N_per_m,
    )
    wn, zeta = np.sqrt(k / m), b / (2.0 * np.sqrt(k * m))
    wd = wn * np.sqrt(1.0 - zeta**2)
    # The tip moved at the tick after the step (the set-point is read at the tick, the tip moves after it).
    after = t >= 1.001 - 1e-9
    s = t[after] - 1.0
    expected = 1.0 - np.exp(-zeta * wn * s) * (np.cos(wd * s) + zeta / np.sqrt(1.0 - zeta**2) * np.sin(wd * s))
    assert np.max(np.abs(tip[after, 0] - (start[0] + step[0] * expected))) < 1e-9
    assert np.allclose(tip[after, 1:], start[1:], atol=1e-12)
    _, tip, _ = _port_source([(0.0, start)], force_W=(0.3, -0.15, 0.0))  # below the continuous force limit
    assert tip[-1] == pytest.approx(start + np.array([0.3, -0.15, 0.0]) / k, abs=1e-9)


def test_device_model_moves_a_simulated_operators_stylus_and_refuses_a_live_one():
    """The station takes omni.device_model for a port's stylus (PortDeviceSource) as for a script's; a live
    stylus (a person's) is refused by name."""
    from drake_baxter.devices.stylus import StylusSample
    from drake_baxter.stations.operator import haptic_source_class
    from drake_baxter.systems.omni_device import PortDeviceSource
    from drake_baxter.systems.stylus_port import PortStylus

    assert haptic_source_class(PortStylus(0.01), device_model=True) is PortDeviceSource
    assert haptic_source_class(PortStylus(), device_model=True) is PortDeviceSource

    class _Live:
        live = True

        def sample(self, t):
            return StylusSample(np.zeros(3), np.eye(3), False, False)

    from drake_baxter.stations.operator import make_operator_station
    from drake_baxter.stations.timing import plan_timing

    scenario = load_scenario(overlay="omni: {device_model: true}")
    with pytest.raises(ConfigurationError, match="a live one's cannot be moved"):
        make_operator_station(scenario, plan_timing(scenario, precomputed_stylus=False), {"right": _Live()})
    with pytest.raises(ConfigurationError, match="PortStylus"):
        PortDeviceSource(_Live())
