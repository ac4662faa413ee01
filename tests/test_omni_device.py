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
