"""The signals log.npz recomputes after the run equal the diagram's own ports at the log times."""

import numpy as np
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder
from pydrake.systems.primitives import VectorLogSink

from drake_baxter.scenario import load_scenario, oriented_boxes, with_overrides
from drake_baxter.stations.arm_log import RECOMPUTED_SIGNALS, add_arm_logger, robot_side_signals
from drake_baxter.stations.teleop import add_stations, set_initial_state
from drake_baxter.stations.timing import plan_timing

#: Recomputed signal -> (station, port) that computes it in the diagram.
_PORTS = {
    "ee_pose": ("robot", "X_WTool"),
    "force_W": ("robot", "force_W"),
    "distance": ("robot", "distance"),
    "contact": ("robot", "contact"),
    "twist_command": ("operator", "twist_command"),
    "clutch": ("operator", "clutch"),
    "gripper": ("operator", "gripper"),
    "command_stamp": ("operator", "command_stamp"),
    "haptic_rejected": ("operator", "haptic_rejected"),
}


def test_recomputed_signals_equal_the_diagram_ports():
    """Default scenario (both arms, a table contact), 5 s: the tool pose, force, distance and
    contact recomputed from the logged joint angles, and the scripted stylus's command signals
    computed at the log times, against sinks on the ports themselves at the same times."""
    scenario = with_overrides(load_scenario(), duration_s=5.0)
    timing = plan_timing(scenario)
    builder = DiagramBuilder()
    stations, plant, instances = add_stations(builder, scenario, timing)
    sides = [arm.side for arm in scenario.arms]
    loggers, sinks = {}, {}
    for side in sides:
        haptic = stations["operator"].GetSubsystemByName(f"{side}.haptic")
        loggers[side] = add_arm_logger(builder, side, scenario.log_rate_hz, stations, haptic)
        assert set(loggers[side].computed) == set(_PORTS) - set(RECOMPUTED_SIGNALS)  # not logged: computed
        for signal, (station, port) in _PORTS.items():
            source = stations[station].GetOutputPort(f"{side}.{port}")
            sinks[side, signal] = builder.AddSystem(VectorLogSink(source.size(), 1.0 / scenario.log_rate_hz))
            builder.Connect(source, sinks[side, signal].get_input_port())
    simulator = Simulator(builder.Build())
    context = simulator.get_mutable_context()
    set_initial_state(stations, plant, instances, scenario, context)
    simulator.AdvanceTo(scenario.duration_s)
    boxes = oriented_boxes(scenario)
    for side in sides:
        t, signals = loggers[side].signals(context)
        signals.update(robot_side_signals(side, signals["state"][:, :7], scenario, boxes))
        assert signals["contact"].max() == 1.0  # the run touches the table: the force is exercised
        for signal in _PORTS:
            log = sinks[side, signal].FindLog(context)
            np.testing.assert_array_equal(log.sample_times(), t)
            np.testing.assert_allclose(signals[signal], log.data().T, rtol=0, atol=1e-12, err_msg=f"{side} {signal}")
        # What a drain reads: the samples after a time only, the same rows; then the sink is emptied.
        t_newer, newer = loggers[side].signals(context, after=t[99])
        np.testing.assert_array_equal(t_newer, t[100:])
        for signal, data in newer.items():
            np.testing.assert_array_equal(data, signals[signal][100:], err_msg=f"{side} {signal}")
        assert loggers[side].held_samples(context) == len(t)
        loggers[side].clear(context)
        assert loggers[side].held_samples(context) == 0
